"""The driver's gripper (``arm.gripper``) against a real-time emulator: position commands reach their
target within 1 % of the stroke at the rated speed, open/close, the state and the cyclic feedback,
and bad input refused before anything is sent."""
from __future__ import annotations

import math

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from kortex_emulator.robot.gripper import RATED_SPEED
from neucf_hw.arm import ArmCommandError, open_arm


@pytest.fixture(scope="module")
def arm():
    emu = Emulator(loopback_config(lockstep=False, scene_port=None)).start()
    try:
        with open_arm(emu.url) as a:
            yield a
    finally:
        emu.stop()


def test_gripper_position_open_close_and_feedback(arm):
    start = arm.gripper.state().position
    result = arm.gripper(0.3)
    assert result.reached and abs(result.position - 0.3) <= 0.01
    assert result.seconds == pytest.approx(abs(start - 0.3) / RATED_SPEED, abs=0.25)
    assert arm.gripper.state().speed == 0.0
    assert arm.feedback().gripper_position == pytest.approx(result.position, abs=0.002)
    opened = arm.gripper.open()
    assert opened.reached and opened.position <= 0.01
    closed = arm.gripper.close()
    assert closed.reached and closed.position >= 0.99
    assert closed.seconds == pytest.approx(1.0 / RATED_SPEED, abs=0.25)  # the whole stroke in 1.75 s


def test_gripper_without_waiting_moves_on_its_own(arm):
    arm.gripper(1.0)
    assert arm.gripper(0.0, wait=False) is None
    assert arm.gripper.state().position > 0.5  # it has only just started
    arm.gripper(0.0)  # and this one waits for it


@pytest.mark.parametrize("bad, sub", [(1.5, "VALUE_IS_ABOVE_MAXIMUM"), (-0.2, "VALUE_IS_BELOW_MINIMUM"),
                                      (math.nan, "INVALID_PARAM"), ("half", "INVALID_PARAM")])
def test_bad_gripper_positions_are_refused_before_sending(arm, bad, sub):
    before = arm.gripper.state().position
    with pytest.raises(ArmCommandError) as info:
        arm.gripper(bad)
    assert info.value.sub_code_name == sub
    assert "[0, 1]" in str(info.value)
    assert arm.gripper.state().position == before
