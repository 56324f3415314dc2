"""Driver benchmark against the emulator (real time, loopback): commands per second through the driver
and the feedback rate iter_feedback achieves at 1000 Hz requested, over UDP and over TCP.

    python tests/bench/bench_driver.py [--seconds 2] [--json]

Numbers depend on the machine (the emulator's 1 kHz physics shares the CPU with the client).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from kortex_emulator.emulator import Emulator, loopback_config  # noqa: E402
from neucf_hw.arm import open_arm  # noqa: E402


def percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


def rate_of(fn: Callable[[], object], seconds: float) -> dict[str, float]:
    """Call ``fn`` back to back for ``seconds``: calls per second and latency percentiles (ms)."""
    lat = []
    t_end = time.perf_counter() + seconds
    while True:
        t0 = time.perf_counter()
        if t0 >= t_end:
            break
        fn()
        lat.append(time.perf_counter() - t0)
    return {"calls": len(lat), "per_s": len(lat) / sum(lat), "p50_ms": percentile(lat, 0.5) * 1e3,
            "p99_ms": percentile(lat, 0.99) * 1e3, "max_ms": max(lat) * 1e3}


def feedback_rate(arm, seconds: float, rate_hz: float = 1000.0) -> dict[str, float]:
    ts = [s.t for s in arm.iter_feedback(rate_hz=rate_hz, duration_s=seconds)]
    gaps = [b - a for a, b in zip(ts, ts[1:])]
    return {"requested_hz": rate_hz, "samples": len(ts), "achieved_hz": (len(ts) - 1) / (ts[-1] - ts[0]),
            "gap_p50_ms": percentile(gaps, 0.5) * 1e3, "gap_p99_ms": percentile(gaps, 0.99) * 1e3,
            "gap_max_ms": max(gaps) * 1e3}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=2.0, help="duration of each measurement")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    results: dict[str, dict[str, float]] = {}
    with Emulator(loopback_config(lockstep=False, scene_port=None)) as emu:
        tcp_url = emu.url.split("?")[0] + "?udp_port=0"
        with open_arm(emu.url) as arm:
            arm.move_to(26.0, 23.5, speed_cm_s=20.0)
            flip = [1.0]

            def twist() -> None:  # +-0.5 cm/s: the tool stays near the centre
                flip[0] = -flip[0]
                arm.set_velocity(0.5 * flip[0], 0.0)

            results["set_velocity"] = rate_of(twist, args.seconds)
            arm.stop()
            time.sleep(0.3)
            results["pose()"] = rate_of(arm.pose, args.seconds)
            results["feedback() UDP"] = rate_of(arm.feedback, args.seconds)
            results["iter_feedback UDP"] = feedback_rate(arm, args.seconds)
        with open_arm(tcp_url) as arm:
            results["feedback() TCP"] = rate_of(arm.feedback, args.seconds)
            results["iter_feedback TCP"] = feedback_rate(arm, args.seconds)
        lag_drops = emu.core.clock.lag_drops
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"driver benchmark, emulator in real time on loopback, {args.seconds:g} s each "
          f"(emulator physics lag drops: {lag_drops})")
    for name, r in results.items():
        if "per_s" in r:
            print(f"  {name:18s} {r['per_s']:8.0f} calls/s   latency p50 {r['p50_ms']:.2f} ms, "
                  f"p99 {r['p99_ms']:.2f} ms, max {r['max_ms']:.1f} ms")
        else:
            print(f"  {name:18s} {r['achieved_hz']:8.0f} Hz of {r['requested_hz']:.0f} requested   interval p50 "
                  f"{r['gap_p50_ms']:.2f} ms, p99 {r['gap_p99_ms']:.2f} ms, max {r['gap_max_ms']:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
