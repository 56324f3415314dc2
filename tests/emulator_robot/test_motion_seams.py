"""The seams ArmSim is built on: generators behind their protocols, the MotionKind state machine,
Kortex sub-codes on every refusal, and the one lock the arm shares with the emulator core."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from arm_helpers import DEFAULT_ACTIONS_DEG, table_pose
from kortex_emulator.core import EmulatorCore
from kortex_emulator.emulator import loopback_config
from kortex_emulator.robot import ArmSim, CartesianWaypoint, MotionError, MotionKind
from kortex_emulator.robot.motion_types import MotionGenerator, OnlineGenerator, PlannedMotion
from kortex_emulator.robot.online import JointVelocityGenerator, LowLevelGenerator, TwistGenerator
from kortex_emulator.robot.validation import (
    checked_speed,
    clamped_joint_speeds,
    joint_target,
    optional_duration,
    parse_waypoints,
    vector,
)
from neucf_hw.pb import Errors_pb2


@pytest.fixture(scope="module")
def arm_at_rest():
    return ArmSim()


def test_every_generator_implements_its_protocol(arm_at_rest):
    arm = arm_at_rest
    lim = arm.lim
    online = [TwistGenerator(arm.kin, lim, arm.q_ref, arm.qd_ref), JointVelocityGenerator(lim, arm.qd_ref, np.zeros(6)),
              LowLevelGenerator(lim, arm.q_ref, arm.qd_ref)]
    for gen in online:
        assert isinstance(gen, OnlineGenerator), type(gen).__name__
        qd = gen.qd_next(arm.q_ref.copy())
        assert qd.shape == (6,) and isinstance(gen.at_rest, bool) and isinstance(gen.cartesian, bool)
    plan = PlannedMotion(arm.q_ref[None, :].copy(), np.zeros((1, 6)), np.zeros((1, 6)), False, arm.q_ref, arm.qd_ref)
    assert isinstance(plan, MotionGenerator) and not isinstance(plan, OnlineGenerator)


def _step_until_idle(arm: ArmSim, max_steps: int = 20000) -> None:
    for _ in range(max_steps // 10):
        arm.step(10)
        if not arm.busy:
            return
    raise AssertionError("motion did not finish")


def test_motion_kind_follows_the_commands():
    arm = ArmSim()
    assert arm.motion_kind is None
    arm.reach_pose(table_pose(arm, 26, 12))
    assert arm.motion_kind is MotionKind.CARTESIAN_REACH and arm.motion_kind.planned
    _step_until_idle(arm)
    assert arm.motion_kind is None
    mid = arm.set_twist([0.05, 0.0, 0.0], [0, 0, 0])
    assert arm.motion_kind is MotionKind.TWIST and arm.motion_kind.guarded
    arm.step(200)
    arm.stop()
    assert arm.motion_kind is MotionKind.STOPPING and arm.busy and arm.active_motion_id is None
    assert not arm.motion_kind.guarded
    _step_until_idle(arm)
    arm.set_joint_speeds([5, 0, 0, 0, 0, 0])
    assert arm.motion_kind is MotionKind.JOINT_SPEEDS and arm.active_motion_id == mid + 1
    arm.reach_joint_angles(DEFAULT_ACTIONS_DEG["Home"])  # replaces the joint speeds
    assert arm.motion_kind is MotionKind.JOINT_REACH
    arm.set_low_level(True)
    assert arm.motion_kind is MotionKind.LOW_LEVEL and not arm.busy and not arm.motion_kind.planned
    arm.set_low_level(False)
    assert arm.motion_kind is MotionKind.STOPPING
    _step_until_idle(arm)
    arm.play_waypoints([CartesianWaypoint(table_pose(arm, 26, 14))], "cartesian")
    assert arm.motion_kind is MotionKind.WAYPOINTS
    arm.estop()
    assert arm.motion_kind is None and arm.in_fault


@pytest.mark.parametrize("call, sub_code", [
    (lambda lim: vector([0, 0, 0], 6, "joint angles"), "CONTROL_ACTUATOR_COUNT_MISMATCH"),
    (lambda lim: vector([0, 0], 3, "linear velocity"), "INVALID_PARAM"),
    (lambda lim: vector([0, 0, np.inf], 3, "linear velocity"), "INVALID_PARAM"),
    (lambda lim: joint_target(lim, [0, 170, 0, 0, 0, 0]), "CONTROL_JOINT_POSITION_LIMIT"),
    (lambda lim: checked_speed(-1.0, 0.25, "speed"), "CONTROL_INVALID_SPEED"),
    (lambda lim: checked_speed(0.3, 0.25, "speed"), "CONTROL_LARGE_SPEED"),
    (lambda lim: optional_duration(-2.0), "CONTROL_INVALID_DURATION"),
    (lambda lim: parse_waypoints([], "angular"), "INVALID_PARAM"),
    (lambda lim: clamped_joint_speeds(lim, [1, 2]), "CONTROL_ACTUATOR_COUNT_MISMATCH"),
])
def test_validation_errors_carry_kortex_sub_codes(arm_at_rest, call, sub_code):
    with pytest.raises(MotionError) as err:
        call(arm_at_rest.lim)
    assert err.value.sub_code == sub_code
    Errors_pb2.SubErrorCodes.Value(sub_code)  # a real Kortex name: the services send it as is


def test_wrapped_joint_angles_map_into_the_limits(arm_at_rest):
    q = joint_target(arm_at_rest.lim, [350.0, 0.0, 10.0, 270.0, 0.0, 220.0])
    assert np.allclose(np.degrees(q), [-10.0, 0.0, 10.0, -90.0, 0.0, -140.0])


def test_arm_and_core_share_one_lock():
    """A thread holding the core's lock holds the arm: another thread's arm call waits for it."""
    core = EmulatorCore(loopback_config())
    done = threading.Event()
    with core.lock:
        worker = threading.Thread(target=lambda: (core.arm.step(5), done.set()), daemon=True)
        worker.start()
        assert not done.wait(0.3), "the arm stepped while the core held its lock"
        core.arm.step(1)  # the same thread may call the arm under the core's lock (re-entrant)
    assert done.wait(5.0)
    worker.join(5.0)
    assert core.arm.time == pytest.approx(0.006)
    core.stop()
