"""Ctrl-C and the client: a KeyboardInterrupt never leaves a connection unable to hear its answers.

Before the held sections (``neucf_hw.kortex.interrupts``), a SIGINT landing between the router's
bookkeeping steps left the lead taken by a call that had gone: every later call, the Stop sent
after Ctrl-C included, timed out (interrupt_rig.py broke within 5-36 interrupts).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from neucf_hw.kortex import interrupts

RIG = Path(__file__).with_name("interrupt_rig.py")


@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler in place for the test, and put back after it."""
    saved = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, saved)


def test_a_held_section_raises_the_interrupt_when_it_ends(python_sigint) -> None:
    assert interrupts.install() and interrupts.installed()
    held = interrupts.hold()
    os.kill(os.getpid(), signal.SIGINT)  # noted, not raised
    with pytest.raises(KeyboardInterrupt):
        interrupts.release(held)
    interrupts.release(interrupts.hold())  # noted once, raised once


def test_a_safe_point_raises_it_inside_the_section(python_sigint) -> None:
    interrupts.install()
    held = interrupts.hold()
    try:
        interrupts.check()
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
    finally:
        interrupts.release(held)  # already raised: nothing more


def test_nested_sections_raise_once_the_outermost_ends(python_sigint) -> None:
    interrupts.install()
    outer = interrupts.hold()
    inner = interrupts.hold()
    os.kill(os.getpid(), signal.SIGINT)
    interrupts.release(inner)
    with pytest.raises(KeyboardInterrupt):
        interrupts.release(outer)


def test_outside_a_section_ctrl_c_is_pythons_own(python_sigint) -> None:
    interrupts.install()
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])  # a call: the handler runs by here


def test_a_programs_own_handler_is_left_alone() -> None:
    seen: list[int] = []
    saved = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        assert not interrupts.install() and not interrupts.installed()
        held = interrupts.hold()
        os.kill(os.getpid(), signal.SIGINT)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])
        interrupts.release(held)
        assert seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, saved)


@pytest.mark.parametrize("kind", ["tcp", "udp"])
def test_calls_survive_ctrl_c_at_random_instants(kind) -> None:
    proc = subprocess.run([sys.executable, str(RIG), kind, "300"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    print(f"| {kind} | {out} |")
    assert out["unanswered_after"] == 0, out  # every call after a Ctrl-C was answered
    assert out["ok"] > 0 and out["wrong"] == 0 and out["failed"] == 0, out  # the other thread's, its own
    assert out["notes_seen"] == out["notes_sent"], out  # no notification lost in a read cut short
