"""kortex_emulator through real loopback sockets with our own wire client, in lockstep.

The physics is advanced in-process (``core.clock.advance``), so the tests are fast and
deterministic while every request and notification still crosses a real socket.
"""
from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from neucf_hw.kortex.errors import KortexServerError, KortexSessionError
from neucf_hw.kortex.ids import BASE
from neucf_hw.pb import Base_pb2, BaseCyclic_pb2, Common_pb2, ControlConfig_pb2, Errors_pb2

from emu_client import Client, run_until_idle

HOME_DEG = np.array([0.0, 343.96, 75.00, 0.0, 300.01, 0.0])


def joint_angles(client: Client) -> np.ndarray:
    ja = client.call("Base.GetMeasuredJointAngles", response=Base_pb2.JointAngles)
    return np.array([a.value for a in ja.joint_angles])


def angle_error(a, b) -> np.ndarray:
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


def test_home_reaches_its_joint_angles_with_start_and_end_notifications(emu, client):
    client.subscribe_actions()
    client.call("Base.SetServoingMode", Base_pb2.ServoingModeInformation(servoing_mode=Base_pb2.SINGLE_LEVEL_SERVOING))
    actions = client.call("Base.ReadAllActions", Base_pb2.RequestedActionType(action_type=Base_pb2.REACH_JOINT_ANGLES),
                          Base_pb2.ActionList)
    names = [a.name for a in actions.action_list]
    assert {"Home", "Retract", "Zero"} <= set(names)
    home = next(a for a in actions.action_list if a.name == "Home")
    client.call("Base.ExecuteActionFromReference", home.handle)
    assert client.wait_event({Base_pb2.ACTION_START}).handle.identifier == home.handle.identifier
    peak = run_until_idle(emu)
    end = client.wait_event({Base_pb2.ACTION_END, Base_pb2.ACTION_ABORT})
    assert end.action_event == Base_pb2.ACTION_END
    q = joint_angles(client)
    assert np.all((q >= 0) & (q < 360))
    assert angle_error(q, HOME_DEG).max() < 0.1
    assert peak <= 0.25 + 1e-6


def test_reach_pose_ends_within_1mm(emu, client):
    client.subscribe_actions()
    pose = client.call("Base.GetMeasuredCartesianPose", response=Base_pb2.Pose)
    action = Base_pb2.Action(name="reach")
    t = action.reach_pose.target_pose
    t.x, t.y, t.z = pose.x + 0.15, pose.y + 0.05, pose.z
    t.theta_x, t.theta_y, t.theta_z = pose.theta_x, pose.theta_y, pose.theta_z
    action.reach_pose.constraint.speed.translation = 0.2
    client.call("Base.ExecuteAction", action)
    peak = run_until_idle(emu)
    assert client.wait_event({Base_pb2.ACTION_END, Base_pb2.ACTION_ABORT}).action_event == Base_pb2.ACTION_END
    got = client.call("Base.GetMeasuredCartesianPose", response=Base_pb2.Pose)
    err = math.dist((got.x, got.y, got.z), (t.x, t.y, t.z))
    assert err < 0.001
    assert peak <= 0.25 + 1e-6


def test_twist_at_1m_s_is_held_to_25cm_s_and_stop_brings_rest(emu, client):
    cmd = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    cmd.twist.linear_x = 1.0
    client.call("Base.SendTwistCommand", cmd)
    speeds = []
    for _ in range(120):  # near the start pose (a wrist singularity) the arm first speeds up slowly
        emu.core.clock.advance(0.01)
        speeds.append(float(np.linalg.norm(emu.core.arm.tool_twist()[:3])))
    assert max(speeds) <= 0.25 + 1e-6
    assert max(speeds) > 0.2  # it does move at the limit
    fb = client.call("BaseCyclic.RefreshFeedback", response=BaseCyclic_pb2.Feedback)
    assert math.hypot(fb.base.tool_twist_linear_x, fb.base.tool_twist_linear_y) <= 0.25 + 1e-6
    client.call("Base.Stop")
    run_until_idle(emu)
    assert np.linalg.norm(emu.core.arm.tool_twist()[:3]) < 1e-3


@pytest.mark.parametrize("field,value", [("linear_x", math.nan), ("linear_y", math.inf), ("angular_z", -math.inf)])
def test_a_twist_that_is_not_finite_is_refused_and_moves_nothing(emu, client, field, value):
    """What a raw client sends (the driver would refuse it first): INVALID_PARAM, the arm still."""
    cmd = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    cmd.twist.linear_z = 0.05  # a valid part beside the bad one
    setattr(cmd.twist, field, value)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.SendTwistCommand", cmd)
    assert info.value.error_code == Errors_pb2.ERROR_DEVICE and info.value.sub_code == Errors_pb2.INVALID_PARAM
    assert "not a finite number" in str(info.value)
    emu.core.clock.advance(0.2)
    assert np.linalg.norm(emu.core.arm.tool_twist()) < 1e-9


def test_estop_faults_until_clear_faults(emu, client):
    client.call("Base.ApplyEmergencyStop")
    state = client.call("Base.GetArmState", response=Base_pb2.ArmStateInformation)
    assert state.active_state == Common_pb2.ARMSTATE_IN_FAULT
    cmd = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    cmd.twist.linear_x = 0.05
    with pytest.raises(KortexServerError) as info:
        client.call("Base.SendTwistCommand", cmd)
    assert info.value.sub_code == Errors_pb2.ROBOT_IN_FAULT
    client.call("Base.ClearFaults")
    assert client.call("Base.GetArmState", response=Base_pb2.ArmStateInformation).active_state == \
        Common_pb2.ARMSTATE_SERVOING_READY
    client.call("Base.SendTwistCommand", cmd)
    emu.core.clock.advance(0.3)
    assert np.linalg.norm(emu.core.arm.tool_twist()[:3]) > 0.01
    client.call("Base.Stop")


def test_stop_aborts_the_running_action_with_details(emu, client):
    client.subscribe_actions()
    home = client.call("Base.ReadAction", Base_pb2.ActionHandle(identifier=2), Base_pb2.Action)
    client.call("Base.ExecuteAction", home)
    emu.core.clock.advance(0.3)
    client.call("Base.Stop")
    run_until_idle(emu)
    note = client.wait_event({Base_pb2.ACTION_ABORT, Base_pb2.ACTION_END})
    assert note.action_event == Base_pb2.ACTION_ABORT
    assert note.abort_details == Errors_pb2.CONTROL_MANUAL_STOP


def test_client_vanishing_mid_twist_leaves_the_arm_at_rest(emu):
    c = Client(emu)
    cmd = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    cmd.twist.linear_x = 0.1
    c.call("Base.SendTwistCommand", cmd)
    emu.core.clock.advance(0.3)
    assert emu.core.arm.busy
    c.session._stop.set()  # the process dies: no CloseSession, the socket just goes away
    c.router.transport._sock.shutdown(socket.SHUT_RDWR)
    deadline = time.monotonic() + 3.0
    while emu.core.sessions.sessions() and time.monotonic() < deadline:
        time.sleep(0.01)
    run_until_idle(emu, max_s=5.0)
    assert np.linalg.norm(emu.core.arm.tool_twist()[:3]) < 1e-3
    c.router.close()


def test_silent_connection_stops_motion_after_connection_timeout(emu):
    c = Client(emu, connection_timeout_ms=200)
    cmd = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    cmd.twist.linear_x = 0.1
    c.call("Base.SendTwistCommand", cmd)
    emu.core.clock.advance(0.3)
    c.session._stop.set()  # keep the socket, stop all traffic (a hung client)
    time.sleep(0.5)
    emu.core.sessions.check()
    run_until_idle(emu, max_s=5.0)
    assert np.linalg.norm(emu.core.arm.tool_twist()[:3]) < 1e-3
    assert emu.core.sessions.sessions(), "the session itself stays open (only motion is stopped)"
    c.router.close()


def test_wrong_credentials_are_refused(emu):
    with pytest.raises(KortexSessionError) as info:
        Client(emu, password="wrong")
    assert info.value.sub_code == Errors_pb2.INVALID_PASSWORD
    with pytest.raises(KortexSessionError) as info:
        Client(emu, user="nobody")
    assert info.value.sub_code == Errors_pb2.USER_NOT_FOUND


@pytest.mark.parametrize("name,sub", [("Base.AddSequenceTasks", Errors_pb2.UNIMPLEMENTED),
                                      ("Base.GetWifiInformation", Errors_pb2.UNIMPLEMENTED)])
def test_rpcs_not_emulated_answer_an_error(client, name, sub):
    with pytest.raises(KortexServerError) as info:
        client.call(name)
    assert info.value.sub_code == sub


def test_unknown_method_and_service(client):
    with pytest.raises(KortexServerError) as info:
        client.router.call((BASE << 16) | 999)
    assert info.value.sub_code == Errors_pb2.UNSUPPORTED_METHOD
    with pytest.raises(KortexServerError) as info:
        client.router.call((77 << 16) | 1)
    assert info.value.sub_code == Errors_pb2.UNSUPPORTED_SERVICE


def test_limits_refused_with_reasons(client):
    far = Base_pb2.Action(name="far")
    p = far.reach_pose.target_pose
    p.x, p.y, p.z, p.theta_x, p.theta_y, p.theta_z = 1.5, 0.0, 0.2, 180, 0, 90
    with pytest.raises(KortexServerError) as info:
        client.call("Base.ExecuteAction", far)
    assert info.value.sub_code == Errors_pb2.CONTROL_OUTSIDE_WORKSPACE
    fast = Base_pb2.Action(name="fast")
    pose = client.call("Base.GetMeasuredCartesianPose", response=Base_pb2.Pose)
    fast.reach_pose.target_pose.CopyFrom(pose)
    fast.reach_pose.target_pose.x += 0.1
    fast.reach_pose.constraint.speed.translation = 0.5
    with pytest.raises(KortexServerError) as info:
        client.call("Base.ExecuteAction", fast)
    assert info.value.sub_code == Errors_pb2.CONTROL_LARGE_SPEED
    beyond = Base_pb2.Action(name="beyond")
    for i, a in enumerate([0, 200, 0, 0, 0, 0]):  # joint 2 to 200 deg: beyond +-149.5
        beyond.reach_joint_angles.joint_angles.joint_angles.add(joint_identifier=i, value=a)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.ExecuteAction", beyond)
    assert info.value.sub_code == Errors_pb2.CONTROL_JOINT_POSITION_LIMIT


def test_inverse_kinematics_round_trip_and_unreachable(client):
    q = joint_angles(client)
    pose = client.call("Base.ComputeForwardKinematics", Base_pb2.JointAngles(
        joint_angles=[Base_pb2.JointAngle(joint_identifier=i, value=v) for i, v in enumerate(q)]), Base_pb2.Pose)
    data = Base_pb2.IKData()
    data.cartesian_pose.CopyFrom(pose)
    for i, v in enumerate(q):
        data.guess.joint_angles.add(joint_identifier=i, value=v)
    sol = client.call("Base.ComputeInverseKinematics", data, Base_pb2.JointAngles)
    assert angle_error([a.value for a in sol.joint_angles], q).max() < 0.5
    data.cartesian_pose.x = 2.0
    with pytest.raises(KortexServerError) as info:
        client.call("Base.ComputeInverseKinematics", data, Base_pb2.JointAngles)
    assert info.value.sub_code == Errors_pb2.CONTROL_OUTSIDE_WORKSPACE
    assert "reach" in info.value.message or "workspace" in info.value.message.lower()


def test_servoing_modes_and_low_level_ownership(emu, client):
    cmd = BaseCyclic_pb2.Command()
    q = joint_angles(client)
    for v in q:
        cmd.actuators.add(position=float(v))
    with pytest.raises(KortexServerError) as info:
        client.call("BaseCyclic.Refresh", cmd, BaseCyclic_pb2.Feedback)
    assert info.value.sub_code == Errors_pb2.WRONG_SERVOING_MODE
    client.call("Base.SetServoingMode", Base_pb2.ServoingModeInformation(servoing_mode=Base_pb2.LOW_LEVEL_SERVOING))
    fb = client.call("BaseCyclic.Refresh", cmd, BaseCyclic_pb2.Feedback)
    assert len(fb.actuators) == 6
    other = Client(emu)
    try:
        with pytest.raises(KortexServerError) as info:
            other.call("BaseCyclic.RefreshCommand", cmd)
        assert info.value.sub_code == Errors_pb2.SESSION_NOT_IN_CONTROL
        twist = Base_pb2.TwistCommand()
        twist.twist.linear_x = 0.01
        with pytest.raises(KortexServerError) as info:
            other.call("Base.SendTwistCommand", twist)
        assert info.value.sub_code == Errors_pb2.WRONG_SERVOING_MODE
    finally:
        other.close()
    client.call("Base.SetServoingMode", Base_pb2.ServoingModeInformation(servoing_mode=Base_pb2.SINGLE_LEVEL_SERVOING))


def test_second_session_command_replaces_the_first(emu, client):
    client.subscribe_actions()
    home = client.call("Base.ReadAction", Base_pb2.ActionHandle(identifier=2), Base_pb2.Action)
    client.call("Base.ExecuteAction", home)
    emu.core.clock.advance(0.2)
    other = Client(emu)
    try:
        zero = other.call("Base.ReadAction", Base_pb2.ActionHandle(identifier=3), Base_pb2.Action)
        other.call("Base.ExecuteAction", zero)
        emu.core.publish_pending()
        emu.core.notifier.flush()
        aborted = client.wait_event({Base_pb2.ACTION_ABORT, Base_pb2.ACTION_END})
        assert aborted.action_event == Base_pb2.ACTION_ABORT and aborted.handle.identifier == 2
    finally:
        other.close()


def test_udp_session_and_cyclic_feedback(emu):
    c = Client(emu, udp=True)
    try:
        fb = c.call("BaseCyclic.RefreshFeedback", response=BaseCyclic_pb2.Feedback)
        assert len(fb.actuators) == 6 and fb.frame_id > 0
        assert all(0 <= a.position < 360 for a in fb.actuators)
        assert fb.base.active_state == Common_pb2.ARMSTATE_SERVOING_READY
    finally:
        c.close()


def test_limits_read_back_and_soft_limit(client):
    hard = client.call("ControlConfig.GetKinematicHardLimits", response=ControlConfig_pb2.KinematicLimits)
    assert hard.twist_linear == pytest.approx(0.25)
    assert len(hard.joint_speed_limits) == 6
    with pytest.raises(KortexServerError) as info:
        client.call("ControlConfig.SetTwistLinearSoftLimit",
                    ControlConfig_pb2.TwistLinearSoftLimit(twist_linear_soft_limit=0.5))
    assert info.value.sub_code == Errors_pb2.VALUE_IS_ABOVE_MAXIMUM
    client.call("ControlConfig.SetTwistLinearSoftLimit",
                ControlConfig_pb2.TwistLinearSoftLimit(twist_linear_soft_limit=0.1))
    twist = client.call("Base.GetTwistSoftLimitation", response=Base_pb2.TwistLimitation)
    assert twist.linear == pytest.approx(0.1)
