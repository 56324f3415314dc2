"""Sequences over the wire (lockstep): tasks run in order with their delays, pause / resume / stop,
loops, the SequenceInfo and ConfigurationChange notifications, bad sequences refused without a trace,
delay actions, and preloading from the configuration."""
from __future__ import annotations

import numpy as np
import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.kortex.errors import KortexServerError
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

from emu_client import Client

HOME, ZERO = 2, 3  # stored actions
S = Base_pb2  # event names below: S.SEQUENCE_STARTED, ...


def stored(identifier: int) -> Base_pb2.Action:
    action = Base_pb2.Action()
    action.execute_action.identifier = identifier
    return action


def gripper(position: float) -> Base_pb2.Action:
    action = Base_pb2.Action(name="grip")
    cmd = action.send_gripper_command
    cmd.mode = Base_pb2.GRIPPER_POSITION
    cmd.gripper.finger.add(finger_identifier=1, value=position)
    return action


def delay(seconds: int) -> Base_pb2.Action:
    action = Base_pb2.Action(name="wait")
    action.delay.duration = seconds
    return action


def joints(angles) -> Base_pb2.Action:
    action = Base_pb2.Action(name="joints")
    for i, a in enumerate(angles):
        action.reach_joint_angles.joint_angles.joint_angles.add(joint_identifier=i, value=float(a))
    return action


def sequence(*actions, name="s", groups=None) -> Base_pb2.Sequence:
    seq = Base_pb2.Sequence(name=name)
    for i, a in enumerate(actions):
        task = seq.tasks.add(group_identifier=groups[i] if groups else i)
        task.action.CopyFrom(a)
    return seq


def events(notes) -> list[tuple[int, int]]:
    return [(n.event_identifier, n.task_index) for n in notes]


def play_until(emu, client, notes, event, index=None, max_s=60.0) -> None:
    """Advance 10 ms at a time until a new notification ``event`` (for task ``index``) arrives."""
    first, t = len(notes), 0.0
    while t < max_s:
        emu.core.clock.advance(0.01)
        t += 0.01
        client.settle(emu)
        if any(n.event_identifier == event and index in (None, n.task_index) for n in notes[first:]):
            return
    raise AssertionError(f"no event {event} in {max_s} s: {events(notes)}")


def test_tasks_run_in_order_with_their_delays(emu, client):
    notes = client.record("OnNotificationSequenceInfoTopic", Base_pb2.SequenceInfoNotification)
    seq = sequence(stored(HOME), gripper(0.5), delay(2), joints([10.0, 0, 0, 0, 0, 0]), groups=[5, 5, 6, 7])
    handle = client.call("Base.CreateSequence", seq, Base_pb2.SequenceHandle)
    client.call("Base.PlaySequence", handle)
    assert client.call("Base.GetArmState", None, Base_pb2.ArmStateInformation).active_state == \
        Common_pb2.ARMSTATE_SERVOING_PLAYING_SEQUENCE
    play_until(emu, client, notes, S.SEQUENCE_COMPLETED)
    times = [n.timestamp.sec + n.timestamp.usec * 1e-6 for n in notes]  # emulator time of each event
    assert events(notes) == [(S.SEQUENCE_STARTED, 0)] + [
        e for i in range(4) for e in ((S.SEQUENCE_TASK_STARTED, i), (S.SEQUENCE_TASK_COMPLETED, i))] + [
        (S.SEQUENCE_COMPLETED, 0)]
    assert [n.group_identifier for n in notes[1:-1:2]] == [5, 5, 6, 7]
    assert all(n.sequence_handle.identifier == handle.identifier for n in notes)
    delay_s = times[6] - times[5]  # task 2 started -> completed
    assert 2.0 <= delay_s <= 2.011, delay_s
    assert times[4] - times[3] == pytest.approx(abs(1.0 - 0.5) / 0.5714, abs=0.1)  # the gripper task
    assert emu.core.gripper.state().position == pytest.approx(0.5, abs=1e-3)
    assert np.abs(emu.core.arm.joint_positions_deg() - [10.0, 0, 0, 0, 0, 0]).max() < 0.05
    assert client.call("Base.GetArmState", None, Base_pb2.ArmStateInformation).active_state == \
        Common_pb2.ARMSTATE_SERVOING_READY


def test_pause_resume_and_stop(emu, client):
    notes = client.record("OnNotificationSequenceInfoTopic", Base_pb2.SequenceInfoNotification)
    handle = client.call("Base.CreateSequence", sequence(stored(ZERO), delay(3), stored(HOME)), Base_pb2.SequenceHandle)
    client.call("Base.PlaySequence", handle)
    emu.core.clock.advance(1.0)
    client.call("Base.PauseSequence")
    emu.core.clock.advance(2.0)
    assert not emu.core.arm.busy  # braked and holding
    held = emu.core.arm.joint_positions_deg()
    emu.core.clock.advance(1.0)
    assert np.abs(emu.core.arm.joint_positions_deg() - held).max() < 1e-6
    with pytest.raises(KortexServerError) as info:
        client.call("Base.PauseSequence")
    assert info.value.sub_code == Errors_pb2.ROBOT_NOT_MOVING
    client.call("Base.ResumeSequence")  # task 0 again, from where the arm stopped
    play_until(emu, client, notes, S.SEQUENCE_TASK_STARTED, 1)  # then task 1, the delay
    assert np.abs(emu.core.arm.joint_positions_deg()).max() < 0.05  # task 0 finished at Zero
    emu.core.clock.advance(1.0)
    client.call("Base.PauseSequence")  # pause the delay after 1 of its 3 s
    emu.core.clock.advance(5.0)
    client.call("Base.ResumeSequence")
    play_until(emu, client, notes, S.SEQUENCE_TASK_COMPLETED, 1)

    def at(event):
        return [n.timestamp.sec + n.timestamp.usec * 1e-6 for n in notes if (n.event_identifier, n.task_index) == event]

    (started, resumed), (paused,), (done,) = at((S.SEQUENCE_TASK_STARTED, 1)), at((S.SEQUENCE_PAUSED, 1)), \
        at((S.SEQUENCE_TASK_COMPLETED, 1))
    assert resumed - paused == pytest.approx(5.0, abs=1e-6)
    assert (paused - started) + (done - resumed) == pytest.approx(3.0, abs=0.011)  # 3 s of delay, paused or not
    assert events(notes)[-1] == (S.SEQUENCE_TASK_STARTED, 2)
    client.call("Base.StopSequence")
    client.settle(emu)
    client.wait_for(lambda: notes[-1].event_identifier == S.SEQUENCE_ABORTED)
    assert notes[-1].abort_details == Errors_pb2.CONTROL_MANUAL_STOP
    assert events(notes).count((S.SEQUENCE_PAUSED, 0)) == 1 and (S.SEQUENCE_PAUSED, 1) in events(notes)
    client.call("Base.StopSequence")  # nothing playing: harmless
    with pytest.raises(KortexServerError) as info:
        client.call("Base.ResumeSequence")
    assert info.value.sub_code == Errors_pb2.ROBOT_NOT_MOVING


def test_a_task_aborted_by_stop_aborts_the_sequence_and_loops_repeat(emu, client):
    notes = client.record("OnNotificationSequenceInfoTopic", Base_pb2.SequenceInfoNotification)
    handle = client.call("Base.CreateSequence", sequence(stored(ZERO), stored(HOME)), Base_pb2.SequenceHandle)
    client.call("Base.PlaySequence", handle)
    emu.core.clock.advance(0.5)
    client.call("Base.Stop")
    emu.core.clock.advance(0.1)
    client.settle(emu)
    client.wait_for(lambda: notes[-1].event_identifier == S.SEQUENCE_ABORTED)
    assert (notes[-1].event_identifier, notes[-1].task_index, notes[-1].abort_details) == \
        (S.SEQUENCE_ABORTED, 0, Errors_pb2.CONTROL_MANUAL_STOP)
    notes.clear()
    loop = Base_pb2.AdvancedSequenceHandle(in_loop=True)
    loop.handle.CopyFrom(client.call("Base.CreateSequence", sequence(delay(1), gripper(0.2), gripper(0.8)),
                                     Base_pb2.SequenceHandle))
    client.call("Base.PlayAdvancedSequence", loop)
    emu.core.clock.advance(8.0)
    client.settle(emu)
    client.wait_for(lambda: len([n for n in notes if n.event_identifier == S.SEQUENCE_TASK_COMPLETED]) >= 5)
    completed = [i for e, i in events(notes) if e == S.SEQUENCE_TASK_COMPLETED]
    assert completed[:5] == [0, 1, 2, 0, 1] and S.SEQUENCE_COMPLETED not in [e for e, _ in events(notes)]
    client.call("Base.StopSequence")
    client.settle(emu)
    client.wait_for(lambda: notes[-1].event_identifier == S.SEQUENCE_ABORTED)


def test_sequence_crud_and_configuration_changes(emu, client):
    changes = client.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
    a = client.call("Base.CreateSequence", sequence(stored(HOME), name="a"), Base_pb2.SequenceHandle)
    b = client.call("Base.CreateSequence", sequence(delay(1), name="b"), Base_pb2.SequenceHandle)
    assert (a.identifier, b.identifier, a.permission) == (1, 2, 7)
    read = client.call("Base.ReadSequence", a, Base_pb2.Sequence)
    assert read.name == "a" and read.tasks[0].action.execute_action.identifier == HOME
    read.name = "a2"
    read.tasks.add().action.CopyFrom(delay(2))
    client.call("Base.UpdateSequence", read)
    assert len(client.call("Base.ReadSequence", a, Base_pb2.Sequence).tasks) == 2
    client.call("Base.PlaySequence", b)
    for rpc, request in (("Base.DeleteSequence", b), ("Base.UpdateSequence", sequence(delay(3)))):
        if rpc == "Base.UpdateSequence":
            request.handle.CopyFrom(b)
        with pytest.raises(KortexServerError) as info:
            client.call(rpc, request)
        assert info.value.sub_code == Errors_pb2.ROBOT_MOVEMENT_IN_PROGRESS
    emu.core.clock.advance(1.5)
    client.call("Base.DeleteSequence", b)
    assert [s.name for s in client.call("Base.ReadAllSequences", None, Base_pb2.SequenceList).sequence_list] == ["a2"]
    for rpc in ("Base.ReadSequence", "Base.PlaySequence", "Base.DeleteSequence"):
        with pytest.raises(KortexServerError) as info:
            client.call(rpc, b, Base_pb2.Sequence if rpc == "Base.ReadSequence" else None)
        assert info.value.sub_code == Errors_pb2.ENTITY_NOT_FOUND
    client.settle(emu)
    assert [(c.event, c.sequence_handle.identifier) for c in changes] == [
        (Base_pb2.CONFIGURATION_CREATED, 1), (Base_pb2.CONFIGURATION_CREATED, 2),
        (Base_pb2.CONFIGURATION_UPDATED, 1), (Base_pb2.CONFIGURATION_DELETED, 2)]


def _twist() -> Base_pb2.Action:
    action = Base_pb2.Action()
    action.send_twist_command.twist.linear_x = 0.01
    return action


@pytest.mark.parametrize("bad, sub", [
    (stored(99), Errors_pb2.ENTITY_NOT_FOUND),  # a stored action that does not exist
    (Base_pb2.Action(name="empty"), Errors_pb2.CONTROL_NO_ACTION),
    (_twist(), Errors_pb2.UNSUPPORTED_ACTION),
    (joints([0.0] * 5), Errors_pb2.CONTROL_ACTUATOR_COUNT_MISMATCH),
    (gripper(1.5), Errors_pb2.VALUE_IS_ABOVE_MAXIMUM),
])
def test_bad_sequences_are_refused_and_nothing_changes(emu, client, bad, sub):
    changes = client.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
    good = client.call("Base.CreateSequence", sequence(stored(HOME)), Base_pb2.SequenceHandle)
    before = client.call("Base.ReadAllSequences", None, Base_pb2.SequenceList)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.CreateSequence", sequence(stored(HOME), bad), Base_pb2.SequenceHandle)
    assert info.value.sub_code == sub and "task 1" in info.value.message
    update = sequence(bad)
    update.handle.CopyFrom(good)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.UpdateSequence", update)
    assert info.value.sub_code == sub
    assert client.call("Base.ReadAllSequences", None, Base_pb2.SequenceList) == before
    client.settle(emu)
    assert [c.event for c in changes] == [Base_pb2.CONFIGURATION_CREATED]
    # the next sequence still gets the next identifier: the refused one used none
    assert client.call("Base.CreateSequence", sequence(delay(1)), Base_pb2.SequenceHandle).identifier == 2


def test_delay_action_ends_after_its_duration(emu, client):
    client.subscribe_actions()
    action = delay(2)
    action.handle.identifier = 555
    client.call("Base.ExecuteAction", action)
    emu.core.clock.advance(1.98)
    client.settle(emu)
    assert [e.action_event for e in client.events] == [Base_pb2.ACTION_START]
    emu.core.clock.advance(0.04)
    end = client.wait_event({Base_pb2.ACTION_END})
    assert end.handle.identifier == 555


def test_config_preloads_sequences_and_refuses_bad_ones():
    seq = {"name": "wave", "tasks": [{"action": {"executeAction": {"identifier": HOME}}},
                                     {"groupIdentifier": 2, "action": {"delay": {"duration": 1}}}]}
    with Emulator(loopback_config(scene_port=None, sequences=[seq])) as emu:
        c = Client(emu)
        try:
            got = c.call("Base.ReadAllSequences", None, Base_pb2.SequenceList).sequence_list
            assert [(s.name, s.handle.identifier, len(s.tasks)) for s in got] == [("wave", 1, 2)]
        finally:
            c.close()
    bad = {"name": "bad", "tasks": [{"action": {"executeAction": {"identifier": 42}}}]}
    with pytest.raises(ValueError, match=r"sequences\[0\].*ENTITY_NOT_FOUND"):
        Emulator(loopback_config(scene_port=None, sequences=[bad]))


def test_a_sequence_stops_with_the_session_that_played_it(emu, client):
    notes = client.record("OnNotificationSequenceInfoTopic", Base_pb2.SequenceInfoNotification)
    handle = client.call("Base.CreateSequence", sequence(delay(5), stored(HOME)), Base_pb2.SequenceHandle)
    player = Client(emu)
    player.call("Base.PlaySequence", handle)
    emu.core.clock.advance(1.0)
    player.close()
    emu.core.clock.advance(5.0)
    client.settle(emu)
    assert [e for e, _ in events(notes)] == [S.SEQUENCE_STARTED, S.SEQUENCE_TASK_STARTED, S.SEQUENCE_ABORTED]
    assert not emu.core.arm.busy and not emu.core.sequence_playing


def test_a_sequence_stops_when_the_session_that_played_it_goes_silent(emu, client):
    """Kortex: after the connection timeout the robot stops any movement the session started. A
    looping sequence went on (its next task started freely) until the socket closed."""
    import time

    notes = client.record("OnNotificationSequenceInfoTopic", Base_pb2.SequenceInfoNotification)
    handle = client.call("Base.CreateSequence", sequence(delay(2), joints([0, 30, 100, 0, 300, 0])),
                         Base_pb2.SequenceHandle)
    player = Client(emu, connection_timeout_ms=200)
    played = Base_pb2.AdvancedSequenceHandle(in_loop=True)
    played.handle.CopyFrom(handle)
    player.call("Base.PlayAdvancedSequence", played)
    emu.core.clock.advance(0.5)
    player.session._stop.set()  # keep the socket, stop all traffic (a hung client)
    time.sleep(0.5)
    emu.core.sessions.check()
    emu.core.clock.advance(5.0)
    client.settle(emu)
    assert not emu.core.sequence_playing and not emu.core.arm.busy, events(notes)
    assert S.SEQUENCE_ABORTED in [e for e, _ in events(notes)]
    assert np.abs(emu.core.robot_snapshot().qd).max() < 1e-6
    player.router.close()
