"""The driver's command monitor: velocity changes kept within the arm's Cartesian acceleration."""
from __future__ import annotations

import logging
import math

import pytest

from neucf_hw.arm.monitor import CommandMonitor, limit_change
from neucf_hw.geometry import CARTESIAN_ACCEL_CM_S2


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_limit_change_keeps_direction_of_the_change() -> None:
    assert limit_change((3.0, 4.0), (0.0, 0.0), 1.0) == pytest.approx((0.6, 0.8))
    assert limit_change((1.0, 1.0), (0.9, 1.0), 1.0) == (1.0, 1.0)


def test_step_is_ramped_at_the_arm_limit_and_logged(caplog) -> None:
    clock = FakeClock()
    mon = CommandMonitor(clock=clock)
    sent = []
    with caplog.at_level(logging.WARNING, logger="neucf_hw.arm.monitor"):
        for _ in range(10):
            sent.append(mon.apply((0.0, -18.0)))  # a jump to -18 cm/s, as in the reversal
            clock.t += 0.025
    speeds = [math.hypot(*v) for v in sent]
    steps = [b - a for a, b in zip([0.0] + speeds, speeds)]
    assert max(steps) <= CARTESIAN_ACCEL_CM_S2 * 0.025 + 1e-9
    assert speeds[-1] == pytest.approx(12.5)
    assert mon.limited == 10
    assert len(caplog.records) == 1 and "limited" in caplog.records[0].getMessage()  # once a second


def test_late_or_bunched_commands_change_by_one_period_each() -> None:
    clock = FakeClock()
    mon = CommandMonitor(clock=clock)
    mon.apply((0.0, 0.0))
    clock.t += 0.2  # a late command: the change still takes effect within one 25 ms period
    assert mon.apply((20.0, 0.0)) == pytest.approx((1.25, 0.0))
    clock.t += 0.001  # a burst: each command one period's change
    assert mon.apply((20.0, 0.0)) == pytest.approx((2.5, 0.0))


def test_off_and_reset() -> None:
    mon = CommandMonitor(accel_cm_s2=0.0)
    assert not mon.enabled and mon.apply((20.0, 0.0)) == (20.0, 0.0)
    on = CommandMonitor()
    on.apply((1.0, 0.0))
    on.reset()
    assert on.apply((-1.25, 0.0)) == pytest.approx((-1.25, 0.0))
    with pytest.raises(ValueError, match="must be >= 0"):
        CommandMonitor(accel_cm_s2=-1.0)


def test_driver_limits_a_jump_through_the_wire(lockstep_arm) -> None:
    arm, rig = lockstep_arm
    first = arm.set_velocity(0.0, 18.0)
    assert first == pytest.approx((0.0, 1.25))
    rig.advance(0.025)
    second = arm.set_velocity(0.0, -18.0)  # a reversal asked at once
    assert second == pytest.approx((0.0, 0.0), abs=1e-9)
    arm.stop()
    assert arm.monitor.limited == 2


@pytest.fixture(scope="module")
def lockstep_rig():
    from arm_rig import LockstepEmulatorRig

    rig = LockstepEmulatorRig()
    yield rig
    rig.close()


@pytest.fixture
def lockstep_arm(lockstep_rig):
    arm = lockstep_rig.open()
    lockstep_rig.reset(arm)
    yield arm, lockstep_rig
    arm.close()
