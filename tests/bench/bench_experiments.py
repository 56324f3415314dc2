#!/usr/bin/env python3
"""Time the whole experiment set through the real sockets: 5 scenarios x 3 setups x 3 repeats x
2 controllers = 90 runs on the embedded lockstep emulator with its virtual camera (what
`neucf experiments` does). Prints the wall time and the per-run breakdown.

    python tests/bench/bench_experiments.py [--repeats 3] [--out /tmp/neucf_bench]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="static_1,static_2,stop,switch_1,switch_2")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    from neucf_hw.cli.main import main as neucf

    out = Path(args.out or tempfile.mkdtemp(prefix="neucf_bench_"))
    t0 = time.perf_counter()
    rc = neucf(["experiments", "--scenario", args.scenario, "--repeats", str(args.repeats), "--out", str(out),
                "--no-progress"])
    wall = time.perf_counter() - t0
    records = json.loads((out / "results.json").read_text())
    per_run = [r["wall_s"] for r in records]
    emulated = [r["duration_s"] for r in records]
    print(f"\n{len(records)} runs in {wall:.1f} s wall ({wall / 60:.2f} min, including start-up and the report); "
          f"per run: median {statistics.median(per_run):.2f} s wall for {statistics.median(emulated):.1f} s of "
          f"emulated motion; peak tool speed over all runs "
          f"{max(r['peak_speed_cm_s'] for r in records):.2f} cm/s")
    return rc


if __name__ == "__main__":
    sys.exit(main())
