"""ArmSim behaviour: reaches, limits, stop / e-stop, events, and the tool speed bound."""

import numpy as np
import pytest

from arm_helpers import DEFAULT_ACTIONS_DEG, run_default_action, table_pose, tool_table_cm
from kortex_emulator.robot import (
    ArmSim,
    CartesianWaypoint,
    MotionError,
    RobotConfig,
)

LIMIT = 0.25


def run(arm: ArmSim, max_s: float = 20.0, chunk: int = 1) -> float:
    """Step until idle; return the largest measured tool speed (checked every step)."""
    vmax = 0.0
    for _ in range(int(max_s / arm.dt / chunk)):
        arm.step(chunk)
        vmax = max(vmax, arm.tool_speed())
        if not arm.busy:
            break
    assert not arm.busy, "motion did not finish"
    return vmax


@pytest.fixture()
def arm():
    a = ArmSim(RobotConfig())
    a.events = []
    a.add_listener(a.events.append)
    return a


def test_starts_at_planar_start_pose(arm):
    assert np.allclose(tool_table_cm(arm), (26, 4), atol=1e-4)
    assert not arm.busy and not arm.in_fault and arm.active_motion_id is None
    arm.step(1000)
    assert np.allclose(tool_table_cm(arm), (26, 4), atol=1e-4)  # holds still
    assert arm.time == pytest.approx(1.0)


def test_home_reaches_joint_angles(arm):
    mid = run_default_action(arm, "Home")
    vmax = run(arm, chunk=2)
    err = (arm.joint_positions_deg() - DEFAULT_ACTIONS_DEG["Home"] + 180) % 360 - 180
    assert np.max(np.abs(err)) < 0.1
    assert vmax <= LIMIT
    assert [e.kind for e in arm.events] == ["start", "end"] and arm.events[0].motion_id == mid


def test_wrapped_joint_target_and_duration(arm):
    target = np.array([0, 343.96, 75.0, 0, 300.01, 0])  # Home as the services send it
    arm.reach_joint_angles(target, duration_s=6.0)
    t0 = arm.time
    run(arm, chunk=2)
    assert arm.time - t0 == pytest.approx(6.0, abs=0.01)
    err = (arm.joint_positions_deg() - target + 180) % 360 - 180
    assert np.max(np.abs(err)) < 0.1


def test_reach_pose_within_1mm_and_speed(arm):
    target = table_pose(arm, 27, 35)
    arm.reach_pose(target)
    vmax = run(arm)
    assert np.linalg.norm(arm.tool_pose()[:3] - target[:3]) < 1e-3
    assert vmax <= LIMIT
    # Then a lateral move in the far region at full speed.
    target2 = table_pose(arm, 8, 30)
    arm.reach_pose(target2, translation_speed=0.25)
    vmax = run(arm)
    assert np.linalg.norm(arm.tool_pose()[:3] - target2[:3]) < 1e-3
    assert 0.2 < vmax <= LIMIT


def test_reach_pose_path_is_straight(arm):
    arm.reach_pose(table_pose(arm, 26, 20))
    run(arm)
    a, b = np.array(arm.tool_pose()[:3]), table_pose(arm, 10, 30)[:3]
    arm.reach_pose(table_pose(arm, 10, 30))
    dev = 0.0
    while arm.busy:
        arm.step(5)
        p = arm.tool_pose()[:3]
        u = (b - a) / np.linalg.norm(b - a)
        dev = max(dev, np.linalg.norm((p - a) - ((p - a) @ u) * u))
    assert dev < 1e-4


def test_refusals(arm):
    with pytest.raises(MotionError) as e:
        arm.reach_pose(table_pose(arm, 27, 35), translation_speed=0.3)
    assert e.value.sub_code == "CONTROL_LARGE_SPEED"
    with pytest.raises(MotionError) as e:
        arm.reach_pose([1.5, 0, 0.2, 180, 0, 0])
    assert e.value.sub_code == "CONTROL_OUTSIDE_WORKSPACE"
    with pytest.raises(MotionError) as e:
        arm.reach_joint_angles([0, 160, 0, 0, 0, 0])
    assert e.value.sub_code == "CONTROL_JOINT_POSITION_LIMIT"
    with pytest.raises(MotionError) as e:
        arm.reach_joint_angles([0, 0, 0])
    assert e.value.sub_code == "CONTROL_ACTUATOR_COUNT_MISMATCH"
    with pytest.raises(MotionError) as e:
        arm.reach_pose(table_pose(arm, 27, 35), duration_s=0.2)
    assert e.value.sub_code == "CONTROL_LARGE_SPEED"
    assert not arm.busy and arm.events == []


def test_twist_at_1m_s_is_clamped(arm):
    mid = arm.set_twist([1.0, 0.0, 0.0], [0, 0, 0])
    vmax = 0.0
    for _ in range(1200):
        arm.step(1)
        vmax = max(vmax, arm.tool_speed())
    assert 0.23 < vmax <= LIMIT
    assert arm.active_motion_id == mid
    # Orientation stays tool-down while twisting.
    dth = (arm.tool_pose()[3:] - [180, 0, -90] + 180) % 360 - 180
    assert np.max(np.abs(dth)) < 0.1
    # New twists at any rate keep the same motion; zero twist ends it.
    assert arm.set_twist([0.0, 0.1, 0.0], [0, 0, 0]) == mid
    arm.step(300)
    assert arm.set_twist([0, 0, 0], [0, 0, 0]) == mid
    vmax = max(vmax, run(arm))
    assert vmax <= LIMIT
    assert [e.kind for e in arm.events] == ["start", "end"]
    assert arm.tool_speed() < 1e-3


def test_stop_decelerates_to_rest(arm):
    arm.set_twist([0.2, 0.0, 0.0], [0, 0, 0])
    arm.step(1500)
    v0 = arm.tool_speed()
    assert v0 > 0.15
    p0 = arm.tool_pose()[:3]
    arm.stop()
    assert arm.events[-1].kind == "abort" and arm.events[-1].abort_sub_code == "CONTROL_MANUAL_STOP"
    speeds = []
    while arm.busy:
        arm.step(10)
        speeds.append(arm.tool_speed())
    assert len(speeds) * 10 * arm.dt < 1.0  # 0.2 m/s at 0.5 m/s^2: ~0.5 s
    assert speeds[-1] < 1e-3
    assert max(speeds) <= v0 + 1e-3
    dist = np.linalg.norm(arm.tool_pose()[:3] - p0)
    assert 0.02 < dist < 0.08  # v^2 / (2 a) = 0.04 m, plus the jerk-limited phase
    arm.step(500)
    assert arm.tool_speed() < 1e-6


def test_stop_during_joint_motion(arm):
    run_default_action(arm, "Home")
    arm.step(1500)
    arm.stop()
    run(arm)
    assert np.max(np.abs(arm.joint_velocities_deg())) < 0.01


def test_estop_halts_and_faults(arm):
    mid = arm.reach_pose(table_pose(arm, 27, 35))
    arm.step(800)
    q = arm.joint_positions_deg()
    arm.estop()
    assert arm.events[-1] == type(arm.events[-1])("abort", mid, "ROBOT_IN_EMERGENCY_STOP", "emergency stop")
    assert np.all(arm.joint_velocities_deg() == 0.0)
    arm.step(500)
    assert np.allclose(arm.joint_positions_deg(), q, atol=1e-6)
    assert arm.in_fault
    for call in (lambda: arm.reach_joint_angles(DEFAULT_ACTIONS_DEG["Home"]),
                 lambda: arm.set_twist([0.1, 0, 0], [0, 0, 0]),
                 lambda: arm.reach_pose(table_pose(arm, 26, 10))):
        with pytest.raises(MotionError) as e:
            call()
        assert e.value.sub_code == "ROBOT_IN_FAULT"
    arm.clear_faults()
    arm.reach_pose(table_pose(arm, 26, 10))
    run(arm)
    assert np.allclose(tool_table_cm(arm), (26, 10), atol=0.1)


def test_replaced_motion_aborts(arm):
    first = arm.reach_pose(table_pose(arm, 27, 35))
    arm.step(1000)
    second = arm.reach_pose(table_pose(arm, 10, 20))
    kinds = [(e.kind, e.motion_id) for e in arm.events]
    assert kinds == [("start", first), ("abort", first), ("start", second)]
    vmax = run(arm)
    assert vmax <= LIMIT
    assert arm.events[-1].kind == "end" and arm.events[-1].motion_id == second
    assert np.linalg.norm(arm.tool_pose()[:3] - table_pose(arm, 10, 20)[:3]) < 1e-3


def test_cartesian_waypoints(arm):
    arm.reach_pose(table_pose(arm, 26, 15))
    run(arm)
    wps = [CartesianWaypoint(table_pose(arm, 26, 25), blending_radius=0.03),
           CartesianWaypoint(table_pose(arm, 40, 30), blending_radius=0.0)]
    assert arm.validate_waypoints(wps, "cartesian") == []
    arm.play_waypoints(wps, "cartesian")
    vmax = run(arm)
    assert vmax <= LIMIT
    assert np.linalg.norm(arm.tool_pose()[:3] - wps[-1].pose[:3]) < 1e-3
    bad = arm.validate_waypoints([table_pose(arm, 26, 20), [1.5, 0, 0.2, 180, 0, 0]], "cartesian")
    assert bad and bad[0][0] == 1 and bad[0][1] == "CONTROL_OUTSIDE_WORKSPACE"
    bad = arm.validate_waypoints([CartesianWaypoint(table_pose(arm, 26, 20), max_linear_speed=0.5)], "cartesian")
    assert bad[0][1] == "CONTROL_LARGE_SPEED"


def test_angular_waypoints(arm):
    home = DEFAULT_ACTIONS_DEG["Home"]
    mid = np.array(arm.joint_positions_deg()) * 0.5 + home * 0.5
    assert arm.validate_waypoints([mid, home], "angular") == []
    bad = arm.validate_waypoints([mid, [0, 170, 0, 0, 0, 0]], "angular")
    assert bad[0][:2] == (1, "CONTROL_JOINT_POSITION_LIMIT")
    arm.play_waypoints([mid, home], "angular", use_optimal_blending=True)
    assert run(arm) <= LIMIT
    err = (arm.joint_positions_deg() - home + 180) % 360 - 180
    assert np.max(np.abs(err)) < 0.1


def test_joint_speeds_brake_before_limit(arm):
    arm.set_joint_speeds([40, 0, 0, 0, 0, 0])
    for _ in range(20000):
        arm.step(5)
        if not arm.busy:
            break
    assert arm.events[-1].kind == "abort" and arm.events[-1].abort_sub_code == "CONTROL_JOINT_POSITION_LIMIT"
    assert arm.joint_positions_deg()[0] <= arm.joint_limits_deg[0, 1]
    assert abs(arm.joint_velocities_deg()[0]) < 0.01


def test_low_level_follows_commands(arm):
    arm.set_low_level(True)
    with pytest.raises(MotionError) as e:
        arm.reach_pose(table_pose(arm, 26, 10))
    assert e.value.sub_code == "WRONG_SERVOING_MODE"
    q0 = arm.joint_positions_deg()
    vmax = 0.0
    for k in range(3000):  # 1 kHz stream: a slow sinusoid on J0 and J1
        t = k * 0.001
        cmd = q0 + np.array([10, 8, 0, 0, 0, 0]) * np.sin(2 * np.pi * 0.3 * t)
        arm.low_level_command(cmd % 360)
        arm.step(1)
        vmax = max(vmax, arm.tool_speed())
    assert vmax <= LIMIT
    assert np.max(np.abs(arm.joint_positions_deg() - cmd)) < 1.0
    arm.set_low_level(False)
    run(arm)
    assert not arm.low_level


def test_ik_and_fk_api(arm):
    q = arm.inverse_kinematics(table_pose(arm, 30, 25))
    assert np.allclose(arm.forward_kinematics(q)[:3], table_pose(arm, 30, 25)[:3], atol=1e-6)
    assert arm.joint_limits_deg.shape == (6, 2)
    assert arm.joint_speed_limits_deg_s.shape == (6,) and arm.joint_accel_limits_deg_s2.shape == (6,)


def test_angular_waypoints_with_durations_use_the_hard_limits(arm):
    """Kinova's 110-Waypoints/01 (Gen3-lite poses, 5 s each): joint 5 turns 143 deg in 5 s, faster
    than the default joint speed (28.65 deg/s), which only applies to waypoints without a duration."""
    from kortex_emulator.robot import AngularWaypoint

    run_default_action(arm, "Home")
    run(arm, chunk=10)
    poses = [(0.0, 344.0, 75.0, 360.0, 300.0, 0.0), (0.0, 21.0, 145.0, 272.0, 32.0, 273.0),
             (42.0, 334.0, 79.0, 241.0, 305.0, 56.0)]
    wps = [AngularWaypoint(p, duration_s=5.0) for p in poses]
    assert arm.validate_waypoints(wps, "angular") == []
    arm.play_waypoints(wps, "angular")
    t0 = arm.time
    vmax = run(arm, max_s=30.0, chunk=5)
    assert arm.time - t0 == pytest.approx(15.0, abs=0.01)  # the durations are met
    assert vmax <= LIMIT
    err = (arm.joint_positions_deg() - np.array(poses[-1]) + 180) % 360 - 180
    assert np.max(np.abs(err)) < 0.1
    # Without a duration the same list is slower: the default joint speed caps it.
    arm.play_waypoints([AngularWaypoint(p) for p in poses[:2]], "angular")
    t0 = arm.time
    run(arm, max_s=30.0, chunk=10)
    def wrap(a):
        return (np.asarray(a) + 180) % 360 - 180

    path = [poses[-1]] + poses[:2]
    least = sum(np.max(np.abs(wrap(b) - wrap(a))) / 28.65 for a, b in zip(path, path[1:]))
    assert least > 7.0 and arm.time - t0 >= least  # no joint faster than 28.65 deg/s
    # A duration below what the hard limits allow is still refused.
    bad = arm.validate_waypoints([AngularWaypoint(poses[0], duration_s=0.5)], "angular")
    assert bad and bad[0][1] == "CONTROL_LARGE_SPEED"


def _scripted_session(arm: ArmSim) -> list[np.ndarray]:
    """Reach, twists (changing every 25 ms), stop, joint reach; joint states every 5 ms."""
    out = []

    def go(steps: int) -> None:
        for _ in range(steps // 5):
            arm.step(5)
            out.append(np.concatenate([arm.dyn.q, arm.dyn.qd]))

    arm.reach_pose(table_pose(arm, 30, 20))
    go(2500)
    for k in range(40):
        arm.set_twist([0.05 * np.sin(k / 6), 0.08 * np.cos(k / 9), 0.0], [0, 0, 0])
        go(25)
    arm.stop()
    go(1000)
    run_default_action(arm, "Home")
    go(8000)
    return out


def test_fast_path_matches_step_by_step_simulation():
    """The fast path (jumps along exactly tracked references) against the full simulation of
    every step (always_aba: no shortcut at all)."""
    fast, slow = ArmSim(RobotConfig()), ArmSim(RobotConfig())
    slow.dyn.always_aba = True
    a, b = _scripted_session(fast), _scripted_session(slow)
    assert len(a) == len(b)
    diff = np.max(np.abs(np.array(a) - np.array(b)), axis=0)
    assert diff[:6].max() < 1e-6 and diff[6:].max() < 1e-4, diff
    assert not fast.busy and not slow.busy


def test_validated_waypoint_plan_is_reused(arm, monkeypatch):
    arm.reach_pose(table_pose(arm, 26, 15))
    run(arm)
    calls = []
    original = arm._plan_waypoints
    monkeypatch.setattr(arm, "_plan_waypoints", lambda *a: calls.append(1) or original(*a))
    wps = [CartesianWaypoint(table_pose(arm, 30, 25)), CartesianWaypoint(table_pose(arm, 20, 30))]
    assert arm.validate_waypoints(wps, "cartesian") == []
    assert arm.validate_waypoints(wps, "cartesian") == []  # same list, same state: cached
    arm.play_waypoints(wps, "cartesian")
    assert len(calls) == 1
    run(arm)
    assert np.linalg.norm(arm.tool_pose()[:3] - wps[-1].pose[:3]) < 1e-3
    arm.play_waypoints(wps[:1], "cartesian")  # no validation before: plans once, not twice
    assert len(calls) == 2
    run(arm)
    # The arm moved: the list validated from the old state is planned again.
    arm.play_waypoints(wps, "cartesian")
    assert len(calls) == 3


def test_reach_from_the_start_slows_only_near_the_singular_wrist(arm):
    """The start pose has the wrist at J4 = 0; the reach is slowed where the joint speeds bind
    (near the start), not along the whole path."""
    target = table_pose(arm, 27, 35)
    arm.reach_pose(target)
    t0, p0 = arm.time, arm.tool_pose()[:3]
    speeds, qd_ratio = [], 0.0
    while arm.busy:
        arm.step(2)
        speeds.append(arm.tool_speed())
        qd_ratio = max(qd_ratio, float(np.max(np.abs(np.radians(arm.joint_velocities_deg())) / arm.lim.qd_max)))
    speeds = np.array(speeds)
    assert speeds.max() <= LIMIT and speeds.max() > 0.24  # reaches the requested speed
    assert arm.time - t0 < 2.8  # 31 cm (uniformly slowed: 5.5 s)
    assert qd_ratio <= 1.0 + 1e-6
    assert np.linalg.norm(arm.tool_pose()[:3] - target[:3]) < 1e-3
    # Near full speed after the first centimetres: above 0.2 m/s from 11 cm on until braking.
    dist = np.cumsum(speeds * 0.002)
    cruise = (dist > 0.11) & (dist < 0.25)
    assert cruise.any() and speeds[cruise].min() > 0.2
    assert np.linalg.norm(target[:3] - p0) > 0.3


def test_set_speed_limit_applies_to_twists_and_reaches(arm):
    arm.set_speed_limit(0.1)
    assert arm.config.speed_limit == 0.1 and arm.lim.lin_v == 0.1
    arm.set_twist([0.5, 0.0, 0.0], [0, 0, 0])
    vmax = 0.0
    for _ in range(800):
        arm.step(1)
        vmax = max(vmax, arm.tool_speed())
    assert 0.09 < vmax <= 0.1
    arm.stop()
    run(arm)
    with pytest.raises(MotionError) as e:
        arm.reach_pose(table_pose(arm, 26, 30), translation_speed=0.2)
    assert e.value.sub_code == "CONTROL_LARGE_SPEED"
    arm.reach_pose(table_pose(arm, 26, 30))
    assert run(arm) <= 0.1
    with pytest.raises(ValueError):
        arm.set_speed_limit(0.0)
