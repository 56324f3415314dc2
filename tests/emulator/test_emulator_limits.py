"""What one client cannot take from the others (found by an audit): every notification handle, every
session id, or a reply too long for a datagram."""
from __future__ import annotations

import pytest

from kortex_emulator import notifications, sessions
from neucf_hw.kortex.errors import KortexServerError, KortexSessionError
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

from emu_client import Client


def subscribe(client: Client) -> int:
    return client.call("Base.OnNotificationArmStateTopic", Common_pb2.NotificationOptions(),
                       Common_pb2.NotificationHandle).identifier


def test_subscriptions_past_the_cap_are_refused_and_the_arm_still_answers(emu, monkeypatch) -> None:
    """At 65,536 subscriptions the search for a free handle never ended, under the lock every publish
    needs: CreateSession and Stop from anyone went unanswered for good."""
    monkeypatch.setattr(notifications, "MAX_PER_CONNECTION", 3)
    greedy, other = Client(emu), Client(emu)
    try:
        assert len({subscribe(greedy) for _ in range(3)}) == 3
        with pytest.raises(KortexServerError) as refused:
            subscribe(greedy)
        assert refused.value.sub_code == Errors_pb2.VALUE_IS_ABOVE_MAXIMUM and "unsubscribe first" in str(refused.value)
        assert subscribe(other) > 0
        other.call("Base.Stop")
    finally:
        greedy.close()
        other.close()


def test_sessions_past_the_cap_are_refused(emu, monkeypatch) -> None:
    monkeypatch.setattr(sessions, "MAX_SESSIONS", len(emu.core.sessions.sessions()) + 1)
    first = Client(emu)
    try:
        with pytest.raises(KortexSessionError) as refused:
            Client(emu)
        assert refused.value.sub_code == Errors_pb2.VALUE_IS_ABOVE_MAXIMUM and "close one first" in str(refused.value)
    finally:
        first.close()


def test_a_long_user_name_is_not_echoed_whole_so_a_udp_peer_keeps_its_answers(emu) -> None:
    """A 17,000-character name made a 68 KB error reply: too long for UDP, which then marked the
    peer closed, and its cyclic feedback went unanswered for the emulator's life."""
    with pytest.raises(KortexSessionError) as refused:
        Client(emu, user="\x01" * 17000, udp=True)
    assert refused.value.sub_code == Errors_pb2.USER_NOT_FOUND and len(str(refused.value)) < 1000  # was 68,381
    Client(emu, udp=True).close()  # the same kind of peer, served


def test_a_client_that_never_reads_is_dropped_and_the_others_get_their_notifications(emu) -> None:
    """Notifications go out on one thread for all clients: a peer that stopped reading blocked it in
    a send, and nobody got a notification until that peer closed its socket."""
    import socket
    import time

    from neucf_hw.kortex import codec
    from neucf_hw.kortex.framing import encode_tcp
    from neucf_hw.kortex.ids import uid
    from neucf_hw.pb import Session_pb2

    hung = socket.socket()
    hung.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connecting: a small window
    hung.connect(("127.0.0.1", emu.port))
    login = Session_pb2.CreateSessionInfo(username="admin", password="admin", session_inactivity_timeout=60000,
                                          connection_inactivity_timeout=60000)
    hung.sendall(encode_tcp(codec.request(uid("Session.CreateSession"), 0, 1, login.SerializeToString())))
    options = Common_pb2.NotificationOptions().SerializeToString()
    for mid in range(2, 1000):  # many subscriptions, then it reads nothing more
        hung.sendall(encode_tcp(codec.request(uid("Base.OnNotificationActionTopic"), 0, mid, options)))
    watcher = Client(emu)
    try:
        watcher.subscribe_actions()
        for k in range(150):  # each publishes action notifications to the hung peer's 998 subscriptions too
            angles = Base_pb2.ConstrainedJointAngles()
            for i, v in enumerate([0, 10 + (k % 2) * 5, 80, 0, 300, 0]):
                angles.joint_angles.joint_angles.add(joint_identifier=i, value=v)
            watcher.call("Base.PlayJointTrajectory", angles)
        deadline = time.monotonic() + 10.0
        while len(watcher.events) < 150 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(watcher.events) >= 150, len(watcher.events)
    finally:
        watcher.close()
        hung.close()


def test_a_waypoint_list_past_the_cap_is_refused_before_it_is_checked(client) -> None:
    """The list is checked under the robot's lock: 40,000 waypoints held another client's calls up
    1.8 s (a Stop among them)."""
    from kortex_emulator.services.base_service import MAX_WAYPOINTS

    wl = Base_pb2.WaypointList()
    for _ in range(MAX_WAYPOINTS + 1):
        w = wl.waypoints.add().angular_waypoint
        w.angles.extend([0.0, 343.96, 75.0, 0.0, 300.0, 0.0])
        w.duration = 1.0
    report = client.call("Base.ValidateWaypointList", wl, Base_pb2.WaypointValidationReport)
    problems = report.trajectory_error_report.trajectory_error_elements
    assert len(problems) == 1 and f"at most {MAX_WAYPOINTS} in one list" in problems[0].message
    play = Base_pb2.Action(name="too long")
    play.execute_waypoint_list.CopyFrom(wl)
    with pytest.raises(KortexServerError) as refused:
        client.call("Base.ExecuteAction", play)
    assert refused.value.sub_code == Errors_pb2.VALUE_IS_ABOVE_MAXIMUM
