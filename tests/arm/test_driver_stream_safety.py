"""Velocity streaming on the driver's safety path (found by an audit, measured by the emulator's
ground truth): a stop is sent as a stop, the table edge holds at full speed, a twist answered late
is still watched, and a stream the connection was lost under does not pick up again in silence."""
from __future__ import annotations

import math
import socket
import time

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.arm import ArmConnectionError, ArmTimeoutError, TableFrame, open_arm
from neucf_hw.arm.monitor import CommandMonitor, slows_down
from neucf_hw.arm.url import parse_arm_url
from neucf_hw.arm.kortex_arm import KortexArm


def test_a_stop_or_a_slower_command_along_the_stream_is_never_held_back() -> None:
    monitor = CommandMonitor(50.0)
    v = (0.0, 0.0)
    while v != (0.0, 25.0):
        v = monitor.apply((0.0, 25.0))
    assert monitor.apply((0.0, 0.0)) == (0.0, 0.0)  # was sent as (0, 23.75): the arm ran on 10 cm
    monitor.reset((0.0, 20.0))
    assert monitor.apply((0.0, 5.0)) == (0.0, 5.0)
    assert monitor.apply((5.0, 5.0)) == pytest.approx((1.25, 5.0))  # a turn is a change like any other
    assert not slows_down((0.0, -5.0), (0.0, 20.0)) and slows_down((0.0, 0.0), (3.0, 4.0))
    assert not slows_down((0.0, 10.0), (0.0, 0.0))  # from rest is a start, not a slowing


def test_the_speed_cap_holds_in_the_base_frame_of_a_stretched_table() -> None:
    stretched = TableFrame(matrix=[[0.0, 0.0104, 0.085], [0.0104, 0.0, -0.26]])  # 4 %: a calibration accepts it
    arm = KortexArm(parse_arm_url("kortex://127.0.0.1"), stretched, connect=False)
    vx, vy = arm._base_velocity(25.0, 0.0)
    assert math.hypot(vx, vy) == pytest.approx(0.25)  # was 0.26 m/s


@pytest.fixture
def emu():
    e = Emulator(loopback_config(lockstep=False, scene_port=None)).start()
    yield e
    e.stop()


def ground_truth_w(emu, arm) -> tuple[float, float]:
    x, y = emu.core.arm.tool_pose()[:2]
    return arm.table.to_table(x, y)


def stream(arm, v: tuple[float, float], seconds: float, emu=None) -> list[tuple[float, float]]:
    """The runner's pattern: feedback, then a command, every 20 ms; the ground truth on the way."""
    seen, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        arm.feedback()
        arm.set_velocity(*v)
        if emu is not None:
            seen.append(ground_truth_w(emu, arm))
        time.sleep(0.02)
    return seen


def test_full_speed_toward_the_edge_stays_on_the_table(emu) -> None:
    arm = open_arm(emu.url, calib=TableFrame(table_size_cm=(52.0, 30.0)))
    try:
        arm.move_to(26.0, 12.0)
        seen = stream(arm, (0.0, 25.0), 2.5, emu)
        time.sleep(0.5)
        seen.append(ground_truth_w(emu, arm))
    finally:
        arm.close()
    y_max = max(y for _, y in seen)
    print(f"\ntoward the 30 cm edge at 25 cm/s: the tool got to y = {y_max:.2f} cm (margin at 29, edge at 30)")
    # on the table: the look-ahead ignored braking and the tool got to 33.0 cm, 3 cm off it. Alone
    # it stops at 26.4-26.8 cm, inside the 1 cm margin; under a full CI run's load it got to 29.1
    assert y_max <= 30.0


def test_a_twist_answered_late_is_still_watched(monkeypatch) -> None:
    from kortex_emulator.services.base_service import BaseService

    real, slow = BaseService.send_twist, {}

    def late(self, conn, msg):
        answer = real(self, conn, msg)
        if slow.pop("once", False):
            time.sleep(0.5)  # the arm took the twist; its answer comes after the driver gave up
        return answer

    monkeypatch.setattr(BaseService, "send_twist", late)  # before the emulator binds its handlers
    emu = Emulator(loopback_config(lockstep=False, scene_port=None)).start()
    arm = open_arm(emu.url + "&rpc_timeout_s=0.3")
    try:
        arm.move_to(15.0, 15.0)
        slow["once"] = True
        with pytest.raises(ArmTimeoutError):
            arm.set_velocity(1.25, 0.0)
        start = ground_truth_w(emu, arm)
        time.sleep(2.0)
        moved = math.dist(start, ground_truth_w(emu, arm))
    finally:
        arm.close()
        emu.stop()
    print(f"\na twist answered late: the tool went {moved:.2f} cm more")
    assert moved < 0.6  # the watchdog stops it (300 ms); it ran on: 4.1 cm in 3 s, 7.8 in 6


def test_a_stream_the_connection_was_lost_under_starts_again_from_rest_and_says_so(emu) -> None:
    arm = open_arm(emu.url)
    try:
        arm.move_to(20.0, 15.0)
        stream(arm, (0.0, 10.0), 1.0)
        arm._router.transport._sock.shutdown(socket.SHUT_RDWR)  # the cable, pulled and put back
        time.sleep(0.1)
        with pytest.raises(ArmConnectionError, match="lost while velocities streamed"):
            arm.set_velocity(0.0, 10.0)
        assert arm.set_velocity(0.0, 10.0) == pytest.approx((0.0, 1.25))  # from rest, as the arm now is
        stream(arm, (0.0, 5.0), 0.3)
        arm._router.transport._sock.shutdown(socket.SHUT_RDWR)
        time.sleep(0.1)
        arm.stop()  # the caller stops the arm itself: its next stream is not blamed for the loss
        assert arm.set_velocity(0.0, 1.0) == pytest.approx((0.0, 1.0))
    finally:
        arm.close()


def test_bad_path_and_wait_arguments_are_refused_before_anything_is_sent(emu) -> None:
    from neucf_hw.arm import ArmCommandError

    arm = open_arm(emu.url)
    try:
        for radius in (float("nan"), -1.0, 1e9):  # NaN went to the arm and crashed the emulator (SIGSEGV)
            with pytest.raises(ArmCommandError, match="blending_radius_cm"):
                arm.follow_path([(20, 10), (22, 12), (24, 10)], blending_radius_cm=radius, wait=False)
        for timeout in (float("nan"), -1.0, float("inf")):
            with pytest.raises(ArmCommandError, match="timeout_s"):
                arm.move_to(20.0, 12.0, timeout_s=timeout)
            with pytest.raises(ArmCommandError, match="timeout_s"):
                arm.gripper(1.0, timeout_s=timeout)
        assert emu.core.arm.busy is False and not emu.core.arm.active_motion_id
        with pytest.raises(ArmCommandError):  # refused by the arm (too fast): no motion to wait for
            arm.move_joints([0, 343.96, 75, 0, 300, 0], speed_deg_s=1e9, wait=False)
        t0 = time.monotonic()
        with pytest.raises(ArmCommandError, match="no motion has been started"):
            arm.wait_motion(3.0)
        assert time.monotonic() - t0 < 0.5  # it waited out the 3 s, then blamed the motion
    finally:
        arm.close()


def test_the_emulator_refuses_a_nan_blending_radius_from_any_client(emu) -> None:
    """Safety limits hold whatever a client sends: the waypoint check, not the planner, meets it."""
    from kortex_emulator.robot.validation import CartesianWaypoint

    pose = emu.core.arm.tool_pose()
    wps = [CartesianWaypoint(pose=list(pose), blending_radius=float("nan")) for _ in range(3)]
    problems = emu.core.arm.validate_waypoints(wps, "cartesian")
    assert problems and problems[0][1] == "INVALID_PARAM" and "blending radius nan" in problems[0][2], problems


def test_joint_targets_are_checked_where_they_put_the_tool(emu) -> None:
    from neucf_hw.arm import ArmCommandError

    arm = open_arm(emu.url)
    try:
        with pytest.raises(ArmCommandError, match="cm below the table's plane"):  # it went 32.5 cm below
            arm.move_joints([4.8, -114.5, 36.8, 82.5, 32.5, 123.5], speed_deg_s=40)
        assert not emu.core.arm.busy
        arm.move_to(26.0, 4.0)
        joints = arm.joint_angles()
        assert arm.move_joints(joints, speed_deg_s=30).ok  # the runner's way back to the start
        assert arm.move_joints([90, 343.96, 75, 0, 300, 0], speed_deg_s=30).ok  # off the table, 45 cm above it
    finally:
        arm.close()


def test_arguments_of_the_wrong_type_are_named_not_raised_as_a_bare_type_error() -> None:
    import numpy as np

    from neucf_hw.arm import ArmCommandError

    arm = KortexArm(parse_arm_url("kortex://127.0.0.1"), connect=False)  # refused before anything is sent
    for call in (lambda: arm.set_velocity("1", 0.0), lambda: arm.set_velocity(True, 0.0),
                 lambda: arm.move_to("10", 10.0), lambda: arm.move_to(10.0, 10.0, speed_cm_s="fast"),
                 lambda: arm.move_joints("123456"), lambda: arm.move_joints([0, 0, 0, 0, 0, "0"])):
        with pytest.raises(ArmCommandError):
            call()
    with pytest.raises(ArmCommandError, match="outside the table"):  # numpy numbers are numbers
        arm.move_to(np.float32(100.0), np.float64(10.0))


def test_a_pose_with_nan_is_not_sent() -> None:
    from neucf_hw.arm import ArmCommandError

    arm = KortexArm(parse_arm_url("kortex://127.0.0.1"), connect=False)
    with pytest.raises(ArmCommandError, match="must be 6 finite numbers"):
        arm.move_to_pose([0.4, 0.0, float("nan"), 180.0, 0.0, 90.0])
