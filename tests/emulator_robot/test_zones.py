"""Protection zones on the robot model alone: random twists and planned reaches aimed into a zone stop
before its boundary (within 5 mm), never enter it, and never exceed the speed limit."""
from __future__ import annotations

import numpy as np
import pytest

from kortex_emulator.robot import ArmSim
from kortex_emulator.robot.zones import Zone

START = np.array([0.30, 0.0, 0.15, 180.0, 0.0, 90.0])


@pytest.fixture(scope="module")
def start_joints():
    return ArmSim().inverse_kinematics(START)


def _arm_at_start(start_joints) -> ArmSim:
    arm = ArmSim()
    arm.reach_joint_angles(start_joints)
    arm.step(20000)
    return arm


def _zone_ahead(u: np.ndarray, gap: float, across_m: float = 0.1) -> Zone:
    """A 10 cm deep box whose near face is ``gap`` ahead of the start along ``u``, square to it."""
    side = np.cross([0.0, 0.0, 1.0], u)
    side /= np.linalg.norm(side)
    rotation = np.column_stack([u, side, np.cross(u, side)])
    return Zone.make("RECTANGULAR_PRISM", START[:3] + u * (gap + 0.05), rotation, (0.1, across_m, across_m))


def _run(arm: ArmSim, zone: Zone, seconds: float) -> tuple[float, bool, list]:
    events: list = []
    arm.add_listener(events.append)
    peak, inside = 0.0, False
    for _ in range(int(seconds * 1000)):
        arm.step(1)
        peak = max(peak, arm.tool_speed())
        inside |= bool(zone.inside(arm.tool_pose()[:3])[0])
    return peak, inside, events


@pytest.mark.parametrize("seed", range(20))
def test_random_twists_stop_before_the_zone(start_joints, seed):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    u[2] = min(u[2], 0.3)  # not far upward: the arm would run out of reach first
    u /= np.linalg.norm(u)
    speed, gap = rng.uniform(0.03, 0.3), rng.uniform(0.03, 0.12)
    arm = _arm_at_start(start_joints)
    zone = _zone_ahead(u, gap)
    arm.zone_guard.set_zones({1: zone})
    arm.set_twist(u * speed, [0.0, 0.0, 0.0])
    peak, inside, events = _run(arm, zone, gap / min(speed, 0.25) + 1.0)
    short = gap - (arm.tool_pose()[:3] - START[:3]) @ u
    assert 0.0 <= short <= 0.005, f"stopped {short * 1000:.2f} mm before the zone"
    assert not inside and not arm.busy and peak <= 0.25 + 1e-6
    assert [(e.kind, e.abort_sub_code, e.info) for e in events if e.kind != "start"] == [
        ("abort", "CONTROL_OUTSIDE_WORKSPACE", "ENTERING_PROTECTION_ZONE")]
    assert arm.zone_guard.drain() == [(1, "REACHED")]


@pytest.mark.parametrize("seed", range(8))
def test_random_reaches_stop_before_the_zone(start_joints, seed):
    rng = np.random.default_rng(100 + seed)
    u = rng.normal(size=3)
    u[2] = min(u[2], 0.2)
    u /= np.linalg.norm(u)
    gap = rng.uniform(0.03, 0.10)
    arm = _arm_at_start(start_joints)
    zone = _zone_ahead(u, gap, across_m=0.3)
    arm.zone_guard.set_zones({1: zone})
    target = START.copy()
    target[:3] += u * (gap + 0.05)
    if seed % 2:
        arm.reach_joint_angles(arm.inverse_kinematics(target, guess_deg=start_joints))
    else:
        arm.reach_pose(target, translation_speed=rng.uniform(0.05, 0.25))
    peak, inside, events = _run(arm, zone, 8.0)
    assert not inside and not arm.busy and peak <= 0.25 + 1e-6
    assert [e.kind for e in events] == ["abort"]  # the start came before the listener
    if seed % 2 == 0:  # a straight line: the stop is on the line, just before the face
        short = gap - (arm.tool_pose()[:3] - START[:3]) @ u
        assert 0.0 <= short <= 0.005, f"stopped {short * 1000:.2f} mm before the zone"


def test_a_zone_the_tool_starts_in_does_not_hold_it(start_joints):
    arm = _arm_at_start(start_joints)
    zone = Zone.make("SPHERE", START[:3], np.eye(3), (0.05,))
    arm.zone_guard.set_zones({1: zone})
    arm.set_twist([0.0, 0.1, 0.0], [0.0, 0.0, 0.0])
    arm.step(1500)
    arm.stop()
    arm.step(1000)
    assert arm.tool_pose()[1] > 0.1 and arm.zone_guard.drain() == []
