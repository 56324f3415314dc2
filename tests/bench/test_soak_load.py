"""The soak load's bookkeeping: every slot is answered, timed out, failed or skipped, exactly once."""
from __future__ import annotations

import math
import threading
import time

from soak_load import CirclePattern, run_cyclic, run_twist


def test_every_slot_is_counted_once_and_a_stall_skips_the_slots_whose_deadline_passed():
    calls = [0]

    def call(timeout_s: float) -> None:
        calls[0] += 1
        if calls[0] == 20:
            time.sleep(0.03)  # a 30 ms stall: answered late, then ~25 slots miss their deadline
        elif calls[0] == 40:
            raise TimeoutError("no reply")
        elif calls[0] == 41:
            raise RuntimeError("bad reply")

    stats = run_cyclic(call, lambda exc: isinstance(exc, TimeoutError), rate_hz=1000.0, duration_s=0.2,
                       timeout_s=0.02, late_s=0.005)
    s = stats.summary()
    assert s["slots"] == 200
    assert s["answered"] + s["timeouts"] + s["errors"] + s["skipped"] == 200
    assert s["timeouts"] == 1 and s["errors"] == 1
    assert s["late"] >= 1 and s["skipped"] >= 20
    assert s["worst_gap_ms"] >= 30.0 and s["rtt_worst_ms"] >= 30.0
    assert s["answered"] == len(stats.rtts)


def test_the_circle_pattern_pulls_back_to_the_circle_and_the_twist_loop_follows_it():
    pattern = CirclePattern(centre_cm=(0.0, 0.0), radius_cm=5.0, speed_cm_s=3.0, gain=2.0)
    vx, vy = pattern.velocity((5.0, 0.0))
    assert math.isclose(vx, 0.0, abs_tol=1e-12) and math.isclose(vy, 3.0)
    vx, vy = pattern.velocity((6.0, 0.0))  # 1 cm outside: pulled in at 2 cm/s
    assert math.isclose(vx, -2.0) and math.isclose(vy, 3.0)
    sent, stop = [], threading.Event()
    timer = threading.Timer(0.2, stop.set)
    timer.start()
    stats = run_twist(lambda vx, vy: sent.append((vx, vy)), lambda: (5.0, 0.0), pattern, 100.0, stop)
    assert stats.sent == len(sent) >= 5 and stats.errors == 0
