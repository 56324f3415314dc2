"""Benchmark: ArmSim physics steps per second (1 kHz dynamics + controller + governor).

Run: python tests/bench/bench_robot.py [--repeat 3]
Prints steps/s and the real-time factor for: a twist, a Cartesian reach, a joint reach, holding
still (idle fast path), plus the planning times. Best of ``--repeat`` runs (the machine may be shared).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run from a checkout

from kortex_emulator.robot import ArmSim, RobotConfig
from kortex_emulator.robot.dynamics import JointDynamics
from kortex_emulator.robot.model import build_model


def _rate(fn, steps: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn(steps)
        best = min(best, time.perf_counter() - t)
    return steps / best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=3000)
    args = ap.parse_args()
    n, rep = args.steps, args.repeat
    rows = []

    dyn = JointDynamics(build_model(), np.radians([0, -16, 75, 0, -60, 0]))
    z = np.zeros(6)
    q = dyn.q.copy()

    def raw(k: int) -> None:
        for _ in range(k):
            dyn.step(q, z, z)

    rows.append(("JointDynamics.step alone", _rate(raw, n, rep)))

    def twist(k: int) -> None:
        arm = ArmSim(RobotConfig())
        arm.reach_pose(arm.table_pose(26, 12))
        arm.step(2000)
        arm.set_twist([0.0, 0.1, 0.0], [0, 0, 0])
        arm.step(200)
        t = time.perf_counter()
        arm.step(k)
        twist.elapsed = time.perf_counter() - t  # type: ignore[attr-defined]

    def best_inner(fn, k: int) -> float:
        best = float("inf")
        for _ in range(rep):
            fn(k)
            best = min(best, fn.elapsed)
        return k / best

    rows.append(("twist (online, control every 4 steps)", best_inner(twist, n)))

    def twist1(k: int) -> None:
        arm = ArmSim(RobotConfig(online_control_steps=1))
        arm.reach_pose(arm.table_pose(26, 12))
        arm.step(2000)
        arm.set_twist([0.0, 0.1, 0.0], [0, 0, 0])
        arm.step(200)
        t = time.perf_counter()
        arm.step(k)
        twist1.elapsed = time.perf_counter() - t  # type: ignore[attr-defined]

    rows.append(("twist (online, control every step)", best_inner(twist1, n)))

    plan_times = {}

    def reach(k: int) -> None:
        arm = ArmSim(RobotConfig())
        arm.reach_pose(arm.table_pose(26, 12))
        arm.step(2000)
        t = time.perf_counter()
        arm.reach_pose(arm.table_pose(10, 35))
        plan_times["reach_pose (26,12)->(10,35) cm plan"] = time.perf_counter() - t
        t = time.perf_counter()
        arm.step(min(k, 1000))
        reach.elapsed = (time.perf_counter() - t) * k / min(k, 1000)  # type: ignore[attr-defined]

    rows.append(("reach_pose (planned, per step)", best_inner(reach, n)))

    def joint(k: int) -> None:
        arm = ArmSim(RobotConfig())
        t = time.perf_counter()
        arm.run_default_action("Home")
        plan_times["Home plan"] = time.perf_counter() - t
        t = time.perf_counter()
        arm.step(k)
        joint.elapsed = time.perf_counter() - t  # type: ignore[attr-defined]

    rows.append(("reach_joint_angles Home (planned)", best_inner(joint, n)))

    def idle(k: int) -> None:
        arm = ArmSim(RobotConfig())
        arm.step(10)
        t = time.perf_counter()
        arm.step(k)
        idle.elapsed = time.perf_counter() - t  # type: ignore[attr-defined]

    rows.append(("idle (at rest, fast path)", best_inner(idle, 100 * n)))

    a, b = np.zeros(6), np.ones(6)

    def probe(k: int) -> None:
        for _ in range(k):
            a.__iadd__(b)

    probe_us = 1e6 / _rate(probe, 100000, rep)
    print(f"machine probe: numpy 6-vector in-place add = {probe_us:.2f} us (about 0.35 us on an idle core; "
          "scale the numbers below by it)")
    print(f"{'case':42s} {'steps/s':>12s} {'x real time':>12s} {'us/step':>9s}")
    for name, rate in rows:
        print(f"{name:42s} {rate:12.0f} {rate / 1000.0:12.1f} {1e6 / rate:9.2f}")
    for name, t in plan_times.items():
        print(f"{name:42s} {t * 1e3:9.1f} ms")


if __name__ == "__main__":
    main()
