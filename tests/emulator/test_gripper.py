"""The emulated Gen3-lite gripper over the wire (lockstep): high-level commands and measurements,
gripper actions, the interconnect part of BaseCyclic, low-level commands, bad input, the device
list and product configuration, and the fingers in the virtual camera."""
from __future__ import annotations

import math

import numpy as np
import pytest

from kortex_emulator.robot.gripper import RATED_SPEED, finger_gap_cm
from neucf_hw.kortex.errors import KortexServerError
from neucf_hw.kortex.ids import uid
from neucf_hw.pb import Base_pb2, BaseCyclic_pb2, Common_pb2, DeviceConfig_pb2, DeviceManager_pb2, Errors_pb2
from neucf_hw.pb import ProductConfiguration_pb2

from emu_client import Client


def command(mode: int, value: float, duration: int = 0) -> Base_pb2.GripperCommand:
    cmd = Base_pb2.GripperCommand(mode=mode, duration=duration)
    cmd.gripper.finger.add(finger_identifier=1, value=value)
    return cmd


def measured(client: Client, mode: int = Base_pb2.GRIPPER_POSITION) -> float:
    out = client.call("Base.GetMeasuredGripperMovement", Base_pb2.GripperRequest(mode=mode), Base_pb2.Gripper)
    assert len(out.finger) == 1
    return out.finger[0].value


def test_position_command_reaches_target_at_rated_speed(emu, client):
    assert measured(client) == pytest.approx(1.0)  # the emulator starts with the gripper closed
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.2))
    t, speeds = 0.0, []
    while abs(measured(client) - 0.2) > 0.01:  # within 1 % of the stroke
        emu.core.clock.advance(0.01)
        t += 0.01
        speeds.append(measured(client, Base_pb2.GRIPPER_SPEED))
        assert t < 5.0
    stroke = 0.8 / RATED_SPEED  # 1.4 s at the rated 0.6 rad/s over 1.05 rad
    assert stroke - 0.02 <= t <= stroke + 0.1, t
    assert max(speeds) == pytest.approx(1.0, abs=1e-6)  # opening (positive) at the rated speed, not faster
    emu.core.clock.advance(0.2)
    assert measured(client) == pytest.approx(0.2, abs=1e-3)
    assert measured(client, Base_pb2.GRIPPER_SPEED) == 0.0


def test_speed_command_runs_to_the_end_of_the_stroke(emu, client):
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.0))
    emu.core.clock.advance(2.0)
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_SPEED, -0.5))  # negative closes
    emu.core.clock.advance(0.5)
    assert measured(client, Base_pb2.GRIPPER_SPEED) == pytest.approx(-0.5, abs=1e-6)
    assert measured(client) == pytest.approx(0.5 * RATED_SPEED * (0.5 - 0.025), abs=0.01)
    emu.core.clock.advance(4.0)
    assert measured(client) == pytest.approx(1.0)
    assert measured(client, Base_pb2.GRIPPER_SPEED) == 0.0
    # with a duration, the speed command stops by itself
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_SPEED, 1.0, duration=1))
    emu.core.clock.advance(3.0)
    assert measured(client) == pytest.approx(1.0 - RATED_SPEED * 1.0, abs=0.03)


@pytest.mark.parametrize("cmd, sub", [
    (command(Base_pb2.GRIPPER_POSITION, 1.5), Errors_pb2.VALUE_IS_ABOVE_MAXIMUM),
    (command(Base_pb2.GRIPPER_POSITION, -0.1), Errors_pb2.VALUE_IS_BELOW_MINIMUM),
    (command(Base_pb2.GRIPPER_POSITION, math.nan), Errors_pb2.INVALID_PARAM),
    (command(Base_pb2.GRIPPER_SPEED, 1.2), Errors_pb2.VALUE_IS_ABOVE_MAXIMUM),
    (command(Base_pb2.GRIPPER_FORCE, 0.5), Errors_pb2.UNSUPPORTED_OPTION),
    (Base_pb2.GripperCommand(mode=Base_pb2.GRIPPER_POSITION), Errors_pb2.INVALID_PARAM),  # no finger
])
def test_bad_gripper_commands_answer_the_error_and_change_nothing(emu, client, cmd, sub):
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.4))
    emu.core.clock.advance(2.0)
    before = emu.core.gripper.state()
    with pytest.raises(KortexServerError) as info:
        client.call("Base.SendGripperCommand", cmd)
    assert info.value.sub_code == sub
    emu.core.clock.advance(0.5)
    after = emu.core.gripper.state()
    assert after == before and not after.moving and after.target == pytest.approx(0.4)


def test_two_fingers_and_force_measurement_are_refused(emu, client):
    cmd = command(Base_pb2.GRIPPER_POSITION, 0.5)
    cmd.gripper.finger.add(finger_identifier=2, value=0.5)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.SendGripperCommand", cmd)
    assert info.value.sub_code == Errors_pb2.INVALID_PARAM
    with pytest.raises(KortexServerError) as info:
        measured(client, Base_pb2.GRIPPER_FORCE)
    assert info.value.sub_code == Errors_pb2.UNSUPPORTED_OPTION


def test_gripper_action_reports_start_and_end(emu, client):
    client.subscribe_actions()
    action = Base_pb2.Action(name="grip")
    action.handle.identifier = 4321
    action.handle.action_type = Base_pb2.SEND_GRIPPER_COMMAND
    action.send_gripper_command.CopyFrom(command(Base_pb2.GRIPPER_POSITION, 0.5))
    client.call("Base.ExecuteAction", action)
    client.settle(emu)
    assert client.wait_event({Base_pb2.ACTION_START}).handle.identifier == 4321
    emu.core.clock.advance(0.5)
    client.settle(emu)
    assert not [e for e in client.events if e.action_event == Base_pb2.ACTION_END]
    emu.core.clock.advance(0.6)
    end = client.wait_event({Base_pb2.ACTION_END, Base_pb2.ACTION_ABORT})
    assert end.action_event == Base_pb2.ACTION_END and end.handle.identifier == 4321
    assert measured(client) == pytest.approx(0.5, abs=1e-3)


def test_stop_and_estop_stop_the_gripper(emu, client):
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.0))
    emu.core.clock.advance(0.3)
    client.call("Base.Stop")
    emu.core.clock.advance(1.0)
    stopped = measured(client)
    assert 0.7 < stopped < 0.95 and measured(client, Base_pb2.GRIPPER_SPEED) == 0.0
    client.call("Base.ApplyEmergencyStop")
    with pytest.raises(KortexServerError) as info:
        client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.0))
    assert info.value.sub_code == Errors_pb2.ROBOT_IN_FAULT
    client.call("Base.ClearFaults")


def test_cyclic_feedback_carries_the_gripper_in_percent(emu, client):
    client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.25))
    emu.core.clock.advance(0.5)
    fb = client.call("BaseCyclic.RefreshFeedback", None, BaseCyclic_pb2.Feedback)
    motor = fb.interconnect.gripper_feedback.motor[0]
    assert motor.position == pytest.approx(100.0 * measured(client), abs=1e-3)
    assert motor.velocity == pytest.approx(100.0, abs=1e-3)  # moving at the rated speed
    emu.core.clock.advance(2.0)
    fb = client.call("BaseCyclic.RefreshFeedback", None, BaseCyclic_pb2.Feedback)
    assert fb.interconnect.gripper_feedback.motor[0].position == pytest.approx(25.0, abs=0.01)
    assert fb.interconnect.gripper_feedback.motor[0].velocity == 0.0


def _low_level(client: Client, position: float, velocity: float, force: float = 100.0) -> BaseCyclic_pb2.Feedback:
    fb = client.call("BaseCyclic.RefreshFeedback", None, BaseCyclic_pb2.Feedback)
    cmd = BaseCyclic_pb2.Command()
    for a in fb.actuators:
        cmd.actuators.add(position=a.position)
    motor = cmd.interconnect.gripper_command.motor_cmd.add()
    motor.position, motor.velocity, motor.force = position, velocity, force
    return client.call("BaseCyclic.Refresh", cmd, BaseCyclic_pb2.Feedback)


def test_low_level_gripper_commands(emu, client):
    with pytest.raises(KortexServerError) as info:  # single-level servoing: BaseCyclic commands refused
        _low_level(client, 40.0, 50.0)
    assert info.value.sub_code == Errors_pb2.WRONG_SERVOING_MODE
    client.call("Base.SetServoingMode", Base_pb2.ServoingModeInformation(servoing_mode=Base_pb2.LOW_LEVEL_SERVOING))
    with pytest.raises(KortexServerError) as info:  # high-level gripper commands refused in low level
        client.call("Base.SendGripperCommand", command(Base_pb2.GRIPPER_POSITION, 0.5))
    assert info.value.sub_code == Errors_pb2.WRONG_SERVOING_MODE
    _low_level(client, 40.0, 50.0)  # to 40 % at half the rated speed
    emu.core.clock.advance(0.5)
    assert emu.core.gripper.state().position == pytest.approx(1.0 - 0.5 * RATED_SPEED * (0.5 - 0.0125), abs=0.01)
    emu.core.clock.advance(2.0)
    fb = _low_level(client, 40.0, 0.0)
    assert fb.interconnect.gripper_feedback.motor[0].position == pytest.approx(40.0, abs=0.05)
    joints = emu.core.arm.joint_positions_deg()
    for bad, sub in (((120.0, 50.0), Errors_pb2.VALUE_IS_ABOVE_MAXIMUM), ((50.0, -1.0), Errors_pb2.VALUE_IS_BELOW_MINIMUM),
                     ((math.inf, 10.0), Errors_pb2.INVALID_PARAM)):
        with pytest.raises(KortexServerError) as info:
            _low_level(client, *bad)
        assert info.value.sub_code == sub
    emu.core.clock.advance(0.5)
    assert emu.core.gripper.state().position == pytest.approx(0.4, abs=5e-4)
    assert np.abs(emu.core.arm.joint_positions_deg() - joints).max() < 0.01
    client.call("Base.SetServoingMode", Base_pb2.ServoingModeInformation(servoing_mode=Base_pb2.SINGLE_LEVEL_SERVOING))


def test_product_configuration_and_device_list_show_the_gripper(emu, client):
    pc = client.call("Base.GetProductConfiguration", None, ProductConfiguration_pb2.CompleteProductConfiguration)
    assert pc.end_effector_type == ProductConfiguration_pb2.END_EFFECTOR_TYPE_L31_GRIPPER_2F
    assert pc.interface_module_type == ProductConfiguration_pb2.INTERFACE_MODULE_TYPE_L31
    devices = client.call("DeviceManager.ReadAllDevices", None, DeviceManager_pb2.DeviceHandles).device_handle
    kinds = [(d.device_type, d.device_identifier) for d in devices]
    assert kinds[0] == (Common_pb2.BASE, 1) and kinds[-1] == (Common_pb2.INTERCONNECT, 8)
    assert [k for k, _ in kinds].count(Common_pb2.SMALL_ACTUATOR) == 6
    kind = client.router.call(uid("DeviceConfig.GetDeviceType"), None, DeviceConfig_pb2.DeviceType, device_id=8)
    assert kind.device_type == Common_pb2.INTERCONNECT


def test_virtual_camera_draws_the_fingers_as_wide_as_they_open(emu):
    scene = emu.core.make_scene()
    closed = scene.render().astype(float)
    emu.core.gripper.move_to(0.0, now=emu.core.arm.time)
    emu.core.clock.advance(2.0)
    opened = scene.render().astype(float)
    with emu.core.lock:
        (ex, ey), (gap, axis_deg) = emu.core.end_effector_cm(), emu.core.gripper_in_table()
    assert gap == pytest.approx(finger_gap_cm(0.0)) and gap > 8.0
    H = scene._renderer.H
    a = math.radians(axis_deg)
    # the pad on the far side from the arm's base (the other may lie on the arm's silhouette)
    bx, by = scene.arm_base_cm
    side = 1.0 if math.cos(a) * (ex - bx) + math.sin(a) * (ey - by) > 0 else -1.0
    for offset, inside in ((gap / 2 + 0.5, True), (gap / 2 + 1.6, False)):  # pad centre; just beyond the pad
        x, y = ex + side * offset * math.cos(a), ey + side * offset * math.sin(a)
        u, v, w = H @ np.array([x, y, 1.0])
        u, v = int(round(u / w)), int(round(v / w))
        change = np.abs(opened[v - 2:v + 3, u - 2:u + 3] - closed[v - 2:v + 3, u - 2:u + 3]).mean()
        assert (change > 60) == inside, (offset, change)


def test_closed_fingers_stay_inside_the_drawn_gripper_body(emu):
    """Closed (the default), the fingers add nothing to the image: experiment frames are unchanged."""
    from kortex_emulator.scene.render import Renderer, Scene

    scene = emu.core.make_scene()
    renderer = Renderer(scene.camera, scene.table_size_cm)
    with emu.core.lock:
        ee, (gap, axis) = emu.core.end_effector_cm(), emu.core.gripper_in_table()
    assert gap == pytest.approx(0.0, abs=1e-9)
    plain = renderer.render(Scene(end_effector_cm=ee, arm_base_cm=scene.arm_base_cm)).image
    with_fingers = renderer.render(Scene(end_effector_cm=ee, arm_base_cm=scene.arm_base_cm, gripper_gap_cm=gap,
                                         gripper_axis_deg=axis)).image
    assert np.array_equal(plain, with_fingers)
