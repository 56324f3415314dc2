"""Ctrl-C while the driver waits (for a motion, for a slow answer): KeyboardInterrupt comes out
within a wait slice and the driver answers the Stop that follows. (The waits are held sections,
so it never lands inside Condition.wait, where it can turn into "RuntimeError: release unlocked
lock"; tests/kortex/interrupt_rig.py sends Ctrl-C at random instants.)"""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.arm import open_arm
from neucf_hw.kortex import interrupts
from neucf_hw.kortex.ids import uid


@pytest.fixture
def emu():
    """A lockstep emulator: nobody advances its clock, so a started motion never ends."""
    with Emulator(loopback_config(lockstep=True, scene_port=None)) as emulator:
        yield emulator


@pytest.fixture(autouse=True)
def python_sigint():
    saved = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, saved)


def ctrl_c_after(seconds: float) -> list[float]:
    sent: list[float] = []

    def fire() -> None:
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    threading.Timer(seconds, fire).start()
    return sent


def interrupted_within(call, max_s: float = 0.5) -> float:
    sent = ctrl_c_after(0.2)
    with pytest.raises(KeyboardInterrupt):
        call()
    took = time.monotonic() - sent[0]
    assert took < max_s, took
    return took


def test_ctrl_c_ends_a_wait_for_a_motion_and_the_stop_is_answered(emu) -> None:
    with open_arm(emu.url) as arm:
        assert interrupts.installed()
        x, y = arm.position_cm()
        arm.move_to(x + 5.0, y, speed_cm_s=5.0, wait=False)
        interrupted_within(lambda: arm.wait_motion(timeout_s=20.0))
        arm.stop()
        assert arm.feedback().position_cm is not None


def test_ctrl_c_ends_a_call_waiting_for_a_slow_answer(emu) -> None:
    served = emu.table.handlers[uid("Base.GetArmState")]
    emu.table.handlers[uid("Base.GetArmState")] = lambda conn, msg: (time.sleep(3.0), served(conn, msg))[1]
    with open_arm(emu.url) as arm:
        interrupted_within(arm.arm_state)
        emu.table.handlers[uid("Base.GetArmState")] = served
        arm.stop()  # answered: the interrupted call left the connection in order
        assert arm.arm_state()
