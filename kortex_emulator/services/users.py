"""User profiles: Create / Read / Update / Delete / ReadAll, ReadAllUsers, the User topic, and their
ConfigurationChange notifications.

- A user created with CreateUserProfile (FullUserProfile: profile and password) can open a
  session at once with that name and password. Its handle is the next identifier, with read,
  update and delete permission; the configured ``credentials`` users (admin) cannot be deleted
  (DELETE_PERMISSION_DENIED).
- An empty user name answers USERNAME_EMPTY, a name already in use USERNAME_ALREADY_EXISTS, an
  unknown handle USER_NOT_FOUND; nothing is stored then. UpdateUserProfile changes the profile
  fields, not the password (the API's ChangePassword is not emulated). The emulator does not model
  user levels: any session may manage users. Deleting a user leaves its open sessions open.
- ConfigurationChange (CONFIGURATION_CREATED / UPDATED / DELETED with ``user_profile_handle``)
  goes to every subscriber; ``OnNotificationUserTopic`` reports LOGGED_IN / LOGGED_OUT as sessions
  open and close.
- Users live as long as the emulator; ``EmulatorConfig.users`` preloads them (FullUserProfile).
"""
from __future__ import annotations

from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import ServiceTable
from neucf_hw.pb import Base_pb2, Common_pb2

from ..core import EmulatorCore
from ..sessions import Session
from .configuration import CREATED, DELETED, UPDATED, fill_origin, preload, publish_change, subscribe_handler

USER_TOPIC = uid("Base.OnNotificationUserTopic")


class UserProfiles:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.users = core.users

    def add(self, full: Base_pb2.FullUserProfile, session=None) -> Common_pb2.UserProfileHandle:
        profile = self.users.create(full)
        publish_change(self.core, session, CREATED, user_profile_handle=profile.handle)
        return Common_pb2.UserProfileHandle(identifier=profile.handle.identifier, permission=profile.handle.permission)

    def create(self, conn, msg):
        return self.add(msg.parse(Base_pb2.FullUserProfile), self.core.sessions.require(conn))

    def update(self, conn, msg):
        session = self.core.sessions.require(conn)
        profile = self.users.update(msg.parse(Base_pb2.UserProfile))
        publish_change(self.core, session, UPDATED, user_profile_handle=profile.handle)

    def read(self, conn, msg):
        return self.users.get(msg.parse(Common_pb2.UserProfileHandle).identifier)

    def delete(self, conn, msg):
        session = self.core.sessions.require(conn)
        profile = self.users.delete(msg.parse(Common_pb2.UserProfileHandle).identifier)
        publish_change(self.core, session, DELETED, user_profile_handle=profile.handle)

    def read_all(self, conn, msg):
        return Base_pb2.UserProfileList(user_profiles=self.users.profiles())

    def read_all_users(self, conn, msg):
        return Base_pb2.UserList(user_handles=[p.handle for p in self.users.profiles()])

    def on_session(self, event: str, session: Session) -> None:
        """LOGGED_IN / LOGGED_OUT on the User topic (core.session_hooks; a silent session is still in)."""
        if event not in ("login", "logout"):
            return
        kind = Base_pb2.LOGGED_IN if event == "login" else Base_pb2.LOGGED_OUT
        note = Base_pb2.UserNotification(user_event=kind)
        note.modified_user.CopyFrom(self.users.handle_of(session.username))
        fill_origin(note, self.core, session)
        self.core.notifier.publish(USER_TOPIC, note)


def register(table: ServiceTable, core: EmulatorCore) -> UserProfiles:
    s = UserProfiles(core)
    core.session_hooks.append(s.on_session)
    routes = {"CreateUserProfile": s.create, "UpdateUserProfile": s.update, "ReadUserProfile": s.read,
              "DeleteUserProfile": s.delete, "ReadAllUserProfiles": s.read_all, "ReadAllUsers": s.read_all_users,
              "OnNotificationUserTopic": subscribe_handler(core, USER_TOPIC)}
    for name, handler in routes.items():
        table.register(uid(f"Base.{name}"), handler)
    preload(core.config.users, "users", Base_pb2.FullUserProfile, s.add)
    return s
