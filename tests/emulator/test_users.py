"""User profiles over the wire: a user created over the API opens a session; read / update / delete;
duplicate and empty names refused without a trace; ConfigurationChange and User notifications;
preloading from the configuration."""
from __future__ import annotations

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.kortex.errors import KortexServerError, KortexSessionError
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2, Session_pb2

from emu_client import Client


def full(username: str, password: str = "pwd", **names) -> Base_pb2.FullUserProfile:
    out = Base_pb2.FullUserProfile(password=password)
    out.user_profile.username = username
    for k, v in names.items():
        setattr(out.user_profile, k, v)
    return out


def all_profiles(client: Client) -> Base_pb2.UserProfileList:
    return client.call("Base.ReadAllUserProfiles", None, Base_pb2.UserProfileList)


def test_a_user_created_over_the_api_can_open_a_session(emu, client):
    handle = client.call("Base.CreateUserProfile", full("jcash", "pwd", firstname="Johnny", lastname="Cash"),
                         Common_pb2.UserProfileHandle)
    assert handle.identifier == 2 and handle.permission == 7  # admin is 1
    jcash = Client(emu, user="jcash", password="pwd")
    try:
        state = jcash.call("Base.GetArmState", None, Base_pb2.ArmStateInformation)
        assert state.active_state == Common_pb2.ARMSTATE_SERVOING_READY
        connections = jcash.call("Session.GetConnections", None, Session_pb2.ConnectionList).connection
        assert {c.user_handle.identifier for c in connections} == {1, 2}
    finally:
        jcash.close()
    with pytest.raises(KortexSessionError) as info:
        Client(emu, user="jcash", password="wrong")
    assert info.value.sub_code == Errors_pb2.INVALID_PASSWORD


def test_read_update_delete(emu, client):
    handle = client.call("Base.CreateUserProfile", full("ada", firstname="Ada"), Common_pb2.UserProfileHandle)
    profile = client.call("Base.ReadUserProfile", handle, Base_pb2.UserProfile)
    assert (profile.username, profile.firstname, profile.handle.identifier) == ("ada", "Ada", handle.identifier)
    profile.lastname, profile.username = "Lovelace", "ada.l"
    client.call("Base.UpdateUserProfile", profile)
    again = client.call("Base.ReadUserProfile", handle, Base_pb2.UserProfile)
    assert (again.username, again.lastname) == ("ada.l", "Lovelace")
    Client(emu, user="ada.l", password="pwd").close()  # the password stays, the name changed
    users = client.call("Base.ReadAllUsers", None, Base_pb2.UserList).user_handles
    assert [u.identifier for u in users] == [1, handle.identifier]
    client.call("Base.DeleteUserProfile", handle)
    assert [p.username for p in all_profiles(client).user_profiles] == ["admin"]
    with pytest.raises(KortexSessionError) as info:
        Client(emu, user="ada.l", password="pwd")
    assert info.value.sub_code == Errors_pb2.USER_NOT_FOUND
    for rpc, request in (("Base.ReadUserProfile", handle), ("Base.DeleteUserProfile", handle)):
        with pytest.raises(KortexServerError) as info:
            client.call(rpc, request, Base_pb2.UserProfile if "Read" in rpc else None)
        assert info.value.sub_code == Errors_pb2.USER_NOT_FOUND
    admin = all_profiles(client).user_profiles[0].handle
    with pytest.raises(KortexServerError) as info:
        client.call("Base.DeleteUserProfile", admin)
    assert info.value.sub_code == Errors_pb2.DELETE_PERMISSION_DENIED


@pytest.mark.parametrize("bad, sub", [(full("admin"), Errors_pb2.USERNAME_ALREADY_EXISTS),
                                      (full("jcash", "other"), Errors_pb2.USERNAME_ALREADY_EXISTS),
                                      (full(""), Errors_pb2.USERNAME_EMPTY),
                                      (Base_pb2.FullUserProfile(), Errors_pb2.USERNAME_EMPTY)])
def test_duplicate_or_empty_names_are_refused_and_nothing_changes(emu, client, bad, sub):
    changes = client.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
    jcash = client.call("Base.CreateUserProfile", full("jcash"), Common_pb2.UserProfileHandle)
    before = all_profiles(client)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.CreateUserProfile", bad, Common_pb2.UserProfileHandle)
    assert info.value.sub_code == sub
    rename = client.call("Base.ReadUserProfile", jcash, Base_pb2.UserProfile)
    rename.username = bad.user_profile.username if bad.user_profile.username != "jcash" else "admin"
    with pytest.raises(KortexServerError) as info:
        client.call("Base.UpdateUserProfile", rename)
    assert info.value.sub_code in (Errors_pb2.USERNAME_ALREADY_EXISTS, Errors_pb2.USERNAME_EMPTY)
    assert all_profiles(client) == before
    client.settle(emu)
    assert [c.event for c in changes] == [Base_pb2.CONFIGURATION_CREATED]
    Client(emu, user="jcash", password="pwd").close()  # still the original password
    with pytest.raises(KortexSessionError):
        Client(emu, user="jcash", password="other")


def test_configuration_change_notifications_until_unsubscribed(emu, client):
    changes = client.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
    other = Client(emu)  # notifications go to every subscriber, whoever made the change
    try:
        seen = other.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
        handle = client.call("Base.CreateUserProfile", full("jcash"), Common_pb2.UserProfileHandle)
        profile = client.call("Base.ReadUserProfile", handle, Base_pb2.UserProfile)
        profile.firstname = "J."
        client.call("Base.UpdateUserProfile", profile)
        client.settle(emu)
        other.settle(emu)
        assert [(c.event, c.user_profile_handle.identifier) for c in changes] == [
            (Base_pb2.CONFIGURATION_CREATED, 2), (Base_pb2.CONFIGURATION_UPDATED, 2)]
        assert [c.event for c in seen] == [c.event for c in changes]
        assert changes[0].user_handle.identifier == 1  # admin made the change
        assert changes[0].connection.connection_identifier == client.router.session_id
        client.call("Base.Unsubscribe", changes.handle)
        client.call("Base.DeleteUserProfile", handle)
        client.settle(emu)
        other.settle(emu)
        assert len(changes) == 2 and seen[-1].event == Base_pb2.CONFIGURATION_DELETED
    finally:
        other.close()


def test_user_topic_reports_logins_and_logouts(emu, client):
    notes = client.record("OnNotificationUserTopic", Base_pb2.UserNotification)
    client.call("Base.CreateUserProfile", full("jcash"), Common_pb2.UserProfileHandle)
    Client(emu, user="jcash", password="pwd").close()
    client.wait_for(lambda: len(notes) >= 2)
    client.settle(emu)
    assert [(n.user_event, n.modified_user.identifier) for n in notes] == [
        (Base_pb2.LOGGED_IN, 2), (Base_pb2.LOGGED_OUT, 2)]


def test_config_preloads_users_and_refuses_bad_ones():
    user = {"userProfile": {"username": "lab", "firstname": "Lab"}, "password": "secret"}
    with Emulator(loopback_config(scene_port=None, users=[user])) as emu:
        c = Client(emu, user="lab", password="secret")
        try:
            names = [p.username for p in all_profiles(c).user_profiles]
            assert names == ["admin", "lab"]
        finally:
            c.close()
    with pytest.raises(ValueError, match=r"users\[1\].*USERNAME_ALREADY_EXISTS"):
        Emulator(loopback_config(scene_port=None, users=[user, user]))
