"""Benchmark: wall time of one NeuCF control step (fields + policy blend), 25 ms control period.

Run: python tests/bench/bench_neucf.py [--steps 2000]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import sys  # noqa: E402
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.neucf import EndEffectorState, NeuCFController, NeuCFParams


def beacon(id_: int, x: float, y: float) -> BeaconState:
    return BeaconState(id=id_, kind=BeaconKind.TARGET, visibility=Visibility.STATIONARY,
                       pixel=(0.0, 0.0), table_cm=(x, y), last_seen=0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    t0 = time.perf_counter()
    ctrl = NeuCFController(NeuCFParams(record=False), seed=1)
    print(f"controller construction (gain solve, cached afterwards): {time.perf_counter() - t0:.2f} s")
    dt = 0.025
    pos = np.array([26.0, 4.0])
    times = []
    scene = [beacon(1, 14.0, 33.0), beacon(2, 38.0, 33.0)]
    for i in range(args.steps):
        if i == args.steps // 2:  # second half: re-target to a new beacon
            scene = [beacon(3, 20.0, 10.0)]
        ee = EndEffectorState(position_cm=(float(pos[0]), float(pos[1])))
        t_start = time.perf_counter()
        out = ctrl.step(scene, ee, i * dt)
        times.append(time.perf_counter() - t_start)
        pos = pos + np.asarray(out.velocity_cm_s) * dt  # ideal arm
    us = np.array(times) * 1e6
    print(f"NeuCF control step over {args.steps} steps (1 field+plant sub-step each): "
          f"median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us, max {us.max():.0f} us")


if __name__ == "__main__":
    main()
