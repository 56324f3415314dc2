"""Ctrl-C during lockstep clock exchanges: the next exchange gets its own reply.

Before ClockLink's exchange was a held section, a KeyboardInterrupt between the request and its
reply left the reply unread, and every later advance returned the state of the one before it
(clock_interrupt_rig.py: 300 wrong replies in 300 interrupts).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

RIG = Path(__file__).with_name("clock_interrupt_rig.py")


def test_exchanges_after_ctrl_c_get_their_own_reply() -> None:
    proc = subprocess.run([sys.executable, str(RIG), "200"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    print(f"| lockstep clock | {out} |")
    assert out["interrupted"] == 200 and out["exchanges"] > 0, out
    assert out["wrong_reply"] == 0, out
