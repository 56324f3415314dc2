"""The arm's user profiles: who may open a session, with which password, and their profile fields.

A ``UserStore`` is the session registry's credentials (a read-only mapping user name -> password)
and the store behind the Base user-profile RPCs. The users given by the configuration's
``credentials`` (admin/admin by default) come first; they can be read and updated but not deleted
(DELETE_PERMISSION_DENIED). Users created over the API can be deleted. Handles count from 1.
"""
from __future__ import annotations

import itertools
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Iterator

from neucf_hw.kortex.errors import KortexError
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

BUILT_IN_PERMISSION = Common_pb2.READ_PERMISSION | Common_pb2.UPDATE_PERMISSION
CREATED_PERMISSION = BUILT_IN_PERMISSION | Common_pb2.DELETE_PERMISSION


def _error(message: str, sub: int) -> KortexError:
    return KortexError(message, Errors_pb2.ERROR_DEVICE, sub)


@dataclass
class User:
    profile: Base_pb2.UserProfile  # with its handle
    password: str


class UserStore(Mapping):
    def __init__(self, credentials: dict[str, str]) -> None:
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._users: dict[int, User] = {}
        for name, password in credentials.items():
            self._add(Base_pb2.UserProfile(username=name), password, BUILT_IN_PERMISSION)

    # --------------------------------------------------- Mapping (credentials)
    def __getitem__(self, username: str) -> str:
        user = self._by_name(username)
        if user is None:
            raise KeyError(username)
        return user.password

    def __iter__(self) -> Iterator[str]:
        with self._lock:
            return iter([u.profile.username for u in self._users.values()])

    def __len__(self) -> int:
        return len(self._users)

    # ------------------------------------------------------------- profiles
    def _by_name(self, username: str):
        with self._lock:
            return next((u for u in self._users.values() if u.profile.username == username), None)

    def _add(self, profile: Base_pb2.UserProfile, password: str, permission: int) -> Base_pb2.UserProfile:
        stored = Base_pb2.UserProfile()
        stored.CopyFrom(profile)
        stored.handle.identifier, stored.handle.permission = next(self._ids), permission
        self._users[stored.handle.identifier] = User(stored, password)
        return stored

    def _check_name(self, username: str, identifier: int = 0) -> None:
        if not username:
            raise _error("the user name is empty", Errors_pb2.USERNAME_EMPTY)
        other = self._by_name(username)
        if other is not None and other.profile.handle.identifier != identifier:
            raise _error(f"a user named {username!r} already exists", Errors_pb2.USERNAME_ALREADY_EXISTS)

    def create(self, full: Base_pb2.FullUserProfile) -> Base_pb2.UserProfile:
        self._check_name(full.user_profile.username)
        with self._lock:
            return self._add(full.user_profile, full.password, CREATED_PERMISSION)

    def get(self, identifier: int) -> Base_pb2.UserProfile:
        with self._lock:
            user = self._users.get(identifier)
        if user is None:
            raise _error(f"no user profile with identifier {identifier}", Errors_pb2.USER_NOT_FOUND)
        out = Base_pb2.UserProfile()
        out.CopyFrom(user.profile)
        return out

    def update(self, profile: Base_pb2.UserProfile) -> Base_pb2.UserProfile:
        """Replace the profile fields (not the password) of the user ``profile.handle`` names."""
        old = self.get(profile.handle.identifier)
        self._check_name(profile.username, old.handle.identifier)
        with self._lock:
            user = self._users[old.handle.identifier]
            user.profile.CopyFrom(profile)
            user.profile.handle.CopyFrom(old.handle)
            return user.profile

    def delete(self, identifier: int) -> Base_pb2.UserProfile:
        profile = self.get(identifier)
        if not profile.handle.permission & Common_pb2.DELETE_PERMISSION:
            raise _error(f"user {profile.username!r} is built in and cannot be deleted",
                         Errors_pb2.DELETE_PERMISSION_DENIED)
        with self._lock:
            del self._users[identifier]
        return profile

    def profiles(self) -> list[Base_pb2.UserProfile]:
        with self._lock:
            return [u.profile for u in self._users.values()]

    def handle_of(self, username: str) -> Common_pb2.UserProfileHandle:
        user = self._by_name(username)
        return Common_pb2.UserProfileHandle() if user is None else user.profile.handle
