"""Benchmark: ArmSim physics steps per second (1 kHz dynamics + controller + governor), planning times.

Run: python tests/bench/bench_robot.py [--repeat 5] [--steps 3000]
Prints steps/s, the real-time factor and the ratio to the bare dynamics step (the machine may be
shared and noisy: compare ratios within one run) for: twists (constant; a 40 Hz stream of changing
twists stepped like the lockstep clock, 20-step chunks), a Cartesian reach, a joint reach, holding
still; then planning times and the reach from the start pose. Best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run from a checkout
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "emulator_robot"))

from arm_helpers import run_default_action, table_pose  # noqa: E402

from kortex_emulator.robot import AngularWaypoint, ArmSim, CartesianWaypoint, RobotConfig
from kortex_emulator.robot.dynamics import JointDynamics
from kortex_emulator.robot.model import build_model
from kortex_emulator.robot.zones import Zone

CHUNK = 20  # the lockstep clock's step batch


def _best(fn: Callable[[], float], repeat: int) -> float:
    """fn() returns the seconds of its timed part; best of ``repeat``."""
    return min(fn() for _ in range(repeat))


def _arm_at(x_cm: float, y_cm: float, **cfg) -> ArmSim:
    arm = ArmSim(RobotConfig(**cfg))
    arm.reach_pose(table_pose(arm, x_cm, y_cm))
    arm.step(3000)
    return arm


def _stepped(arm: ArmSim, k: int, chunk: int) -> float:
    t = time.perf_counter()
    for _ in range(k // chunk):
        arm.step(chunk)
    arm.step(k % chunk)
    return time.perf_counter() - t


def _far_zones(arm: ArmSim) -> None:
    """Three enabled protection zones the motions below never come near: the check runs, never brakes."""
    zones = {i + 1: Zone.make("RECTANGULAR_PRISM", centre, np.eye(3), (0.1, 0.1, 0.1))
             for i, centre in enumerate([(-0.4, 0.4, 0.3), (-0.4, -0.4, 0.3), (0.0, 0.5, 0.6)])}
    arm.zone_guard.set_zones(zones)


def zone_cases(n: int, rep: int) -> tuple[list[tuple[str, float]], dict[str, float]]:
    """The cost of protection zones: a 40 Hz twist stream and a planned reach, with 3 zones set."""
    def stream() -> float:
        arm = _arm_at(26, 12)
        _far_zones(arm)
        t = time.perf_counter()
        for k in range(n // 25):
            arm.set_twist([0.02 * np.cos(k / 7), 0.05 + 0.05 * np.sin(k / 5), 0.0], [0, 0, 0])
            arm.step(20)
            arm.step(5)
        return time.perf_counter() - t

    def plan() -> float:
        arm = _arm_at(26, 12)
        _far_zones(arm)
        t = time.perf_counter()
        arm.reach_pose(table_pose(arm, 10, 35))
        return (time.perf_counter() - t) * 1e3

    rows = [("twist, 40 Hz stream, 3 protection zones", (n // 25) * 25 / _best(stream, rep))]
    return rows, {"reach_pose (26,12)->(10,35) cm, 3 zones": min(plan() for _ in range(rep))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3000)
    args = ap.parse_args()
    n, rep = args.steps, args.repeat
    rows: list[tuple[str, float]] = []

    dyn = JointDynamics(build_model(), np.radians([0, -16, 75, 0, -60, 0]))
    z = np.zeros(6)
    q = dyn.q.copy()

    def raw() -> float:
        t = time.perf_counter()
        for _ in range(n):
            dyn.step(q, z, z)
        return time.perf_counter() - t

    rows.append(("JointDynamics.step alone", n / _best(raw, rep)))

    def twist(chunk: int, **cfg) -> Callable[[], float]:
        def run() -> float:
            arm = _arm_at(26, 12, **cfg)
            arm.set_twist([0.0, 0.1, 0.0], [0, 0, 0])
            arm.step(200)
            return _stepped(arm, n, chunk)
        return run

    rows.append(("twist, constant, step(3000)", n / _best(twist(n), rep)))
    rows.append((f"twist, constant, step({CHUNK})", n / _best(twist(CHUNK), rep)))

    def stream() -> float:
        """40 Hz stream of changing twists, each followed by 25 ms in clock chunks (20 + 5)."""
        arm = _arm_at(26, 12)
        t = time.perf_counter()
        for k in range(n // 25):
            arm.set_twist([0.02 * np.cos(k / 7), 0.05 + 0.05 * np.sin(k / 5), 0.0], [0, 0, 0])
            arm.step(20)
            arm.step(5)
        return time.perf_counter() - t

    rows.append(("twist, 40 Hz stream, step(20)+step(5)", (n // 25) * 25 / _best(stream, rep)))
    rows.append((f"twist, control every 4 steps, step({CHUNK})", n / _best(twist(CHUNK, online_control_steps=4), rep)))
    rows.append((f"twist, control every step, step({CHUNK})", n / _best(twist(CHUNK, online_control_steps=1), rep)))

    plan_ms: dict[str, float] = {}

    def reach(chunk: int) -> Callable[[], float]:
        def run() -> float:
            arm = _arm_at(26, 12)
            t = time.perf_counter()
            arm.reach_pose(table_pose(arm, 10, 35))
            plan_ms["reach_pose (26,12)->(10,35) cm"] = (time.perf_counter() - t) * 1e3
            return _stepped(arm, min(n, 1500), chunk) * n / min(n, 1500)
        return run

    rows.append((f"reach_pose (planned), step({CHUNK})", n / _best(reach(CHUNK), rep)))
    rows.append(("reach_pose (planned), step(1)", n / _best(reach(1), rep)))

    def joint() -> float:
        arm = ArmSim(RobotConfig())
        t = time.perf_counter()
        run_default_action(arm, "Home")
        plan_ms["reach_joint_angles Home"] = (time.perf_counter() - t) * 1e3
        return _stepped(arm, n, CHUNK)

    rows.append((f"reach_joint_angles Home, step({CHUNK})", n / _best(joint, rep)))

    def idle() -> float:
        arm = ArmSim(RobotConfig())
        arm.step(10)
        return _stepped(arm, 100 * n, 100 * n)

    rows.append(("idle (at rest, fast path)", 100 * n / _best(idle, rep)))

    # Planning: Kinova's 110-Waypoints examples (Gen3-lite lists) from Home, best of `rep`.
    def at_home() -> ArmSim:
        arm = ArmSim(RobotConfig())
        run_default_action(arm, "Home")
        arm.step(20000)
        return arm

    theta = (90.6, -1.0, 150.0)
    cart = [CartesianWaypoint((x, y, z_) + theta) for x, y, z_ in
            [(0.439, 0.194, 0.448), (0.200, 0.150, 0.400), (0.350, 0.050, 0.300)]]
    ang = [AngularWaypoint(p, duration_s=5.0) for p in
           [(0.0, 344.0, 75.0, 360.0, 300.0, 0.0), (0.0, 21.0, 145.0, 272.0, 32.0, 273.0),
            (42.0, 334.0, 79.0, 241.0, 305.0, 56.0)]]

    def timed(fn: Callable[[], object]) -> float:
        t = time.perf_counter()
        fn()
        return (time.perf_counter() - t) * 1e3

    def best_ms(make: Callable[[], Callable[[], object]]) -> float:
        return min(timed(make()) for _ in range(rep))

    def validate_then_play() -> Callable[[], object]:
        arm = at_home()
        arm.validate_waypoints(cart, "cartesian")
        return lambda: arm.play_waypoints(cart, "cartesian")

    def fresh(call: Callable[[ArmSim], object]) -> Callable[[], Callable[[], object]]:
        def make() -> Callable[[], object]:
            arm = at_home()
            return lambda: call(arm)
        return make

    plan_ms["ValidateWaypointList 3 Cartesian (110/02)"] = best_ms(fresh(lambda a: a.validate_waypoints(cart, "cartesian")))
    plan_ms["  then play_waypoints (plan reused)"] = best_ms(validate_then_play)
    plan_ms["play_waypoints 3 Cartesian, not validated"] = best_ms(fresh(lambda a: a.play_waypoints(cart, "cartesian")))
    plan_ms["ValidateWaypointList 3 angular (110/01)"] = best_ms(fresh(lambda a: a.validate_waypoints(ang, "angular")))

    start = ArmSim(RobotConfig())
    t = time.perf_counter()
    start.reach_pose(table_pose(start, 27, 35))
    plan_ms["reach_pose start (26,4)->(27,35) cm"] = (time.perf_counter() - t) * 1e3
    t0, vmax = start.time, 0.0
    while start.busy:
        start.step(5)
        vmax = max(vmax, start.tool_speed())
    reach_s = start.time - t0

    extra_rows, extra_ms = zone_cases(n, rep)
    rows += extra_rows
    plan_ms.update(extra_ms)
    a, b = np.zeros(6), np.ones(6)

    def probe() -> float:
        t = time.perf_counter()
        for _ in range(100000):
            a.__iadd__(b)
        return time.perf_counter() - t

    probe_us = _best(probe, rep) * 10
    print(f"machine probe: numpy 6-vector in-place add = {probe_us:.2f} us (about 0.35 us on an idle core)")
    base = rows[0][1]
    print(f"{'case':46s} {'steps/s':>12s} {'x real time':>12s} {'us/step':>9s} {'/ dyn step':>10s}")
    for name, rate in rows:
        print(f"{name:46s} {rate:12.0f} {rate / 1000.0:12.1f} {1e6 / rate:9.2f} {rate / base:10.2f}")
    for name, ms in plan_ms.items():
        print(f"{name:46s} {ms:9.1f} ms")
    print(f"{'reach from the start (31 cm): duration, peak':46s} {reach_s:9.2f} s  {vmax:.3f} m/s")


if __name__ == "__main__":
    main()
