"""Shared fixtures: locating ../shared, free ports, an emulator started per test module."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C reaches the processes the tests start. A shell without job control starts a
    background command (``pytest &`` in a script) with SIGINT ignored, and every child inherits
    that, so the tests that press Ctrl-C on a CLI would see it ignored; with Python's own handler
    here, a child starts with the default action (exec resets handled signals, not ignored ones)."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def shared_dir() -> Path | None:
    """The reference material beside the repo (../shared), or $NEUCF_SHARED; None if absent."""
    env = os.environ.get("NEUCF_SHARED")
    for candidate in ([Path(env)] if env else []) + [REPO.parent / "shared"]:
        if candidate.is_dir():
            return candidate
    return None


@pytest.fixture
def shared() -> Path:
    path = shared_dir()
    if path is None:
        pytest.skip("../shared reference material is not present")
    return path


# The start of a script in which a signal lands where Python cannot raise: a slow weakref callback.
_SLOW_WEAKREF_CALLBACK = """
import sys, time, weakref

class Thing:
    pass

def slow_callback(ref):
    print("in the callback", flush=True)
    time.sleep(3.0)

def run_into_the_callback():
    thing = Thing()
    ref = weakref.ref(thing, slow_callback)
    del thing  # the callback runs here; the signal lands in it
    end = time.monotonic() + 10
    while time.monotonic() < end:
        time.sleep(0.01)
"""


@pytest.fixture
def signal_in_a_callback():
    """``run(script, signum)``: runs the script after a prelude whose ``run_into_the_callback()``
    sits 3 s in a weakref callback, sends ``signum`` then; returns (exit code, stdout, stderr, s
    from the signal to the end)."""
    def run(script: str, signum: int) -> tuple[int, str, str, float]:
        proc = subprocess.Popen([sys.executable, "-c", _SLOW_WEAKREF_CALLBACK + script], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO)
        assert proc.stdout.readline().strip() == "in the callback", proc.communicate()
        t0 = time.monotonic()
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
        return proc.returncode, out, err, time.monotonic() - t0
    return run
