#!/usr/bin/env python3
"""Time the experiment set through the real sockets on embedded lockstep emulators (what
`neucf experiments` does): first a profile of one cell's control loop (cProfile of the runner's
thread; the embedded emulator's threads share the process), then the whole set with --jobs 1 and
with --jobs 2, in one run, with simulated seconds per wall second for each and whether their
tables are the same byte for byte.

    python tests/bench/bench_experiments.py [--repeats 3] [--scenario a,b] [--jobs 1,2] [--profile-only]

The machine is shared (other processes' load is printed): compare the ratios within one run.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

PHASES = {  # (file, function) in the profile -> what it is in a control period
    ("lockstep.py", "advance"): "Advance (clock + camera frame when due), one gRPC exchange",
    ("kortex_arm.py", "feedback"): "feedback, BaseCyclic over UDP",
    ("kortex_arm.py", "set_velocity"): "twist, Base.SendTwistCommand over TCP",
    ("pipeline.py", "process"): "camera detection + tracking",
    ("sources.py", "read"): "camera frame by its own request (first of a trial, after a scene change)",
    ("script.py", "play"): "scripted beacon events (scene service)",
    ("controller.py", "step"): "NeuCF controller step",
    ("cubic.py", "step"): "polynomial controller step",
}


def _profile_cell(scenario: str, setup: str) -> tuple[pstats.Stats, int, float]:
    from neucf_hw.experiments.embedded import embedded_world
    from neucf_hw.experiments.runner import ExperimentPlan, run_cell
    from neucf_hw.experiments.scenarios import load_builtin

    sc = load_builtin(scenario)
    su = next(s for s in sc.setups if s.name == setup)
    runs = []
    with embedded_world() as world:
        prof = cProfile.Profile()
        t0 = time.perf_counter()
        prof.enable()
        run_cell(world, ExperimentPlan([sc]), sc, su, 1, runs.append)
        prof.disable()
        wall = time.perf_counter() - t0
    steps = sum(len(r.trajectory.t) for r in runs)
    return pstats.Stats(prof), steps, wall


def _by_name(stats: pstats.Stats) -> dict[tuple[str, str], tuple[int, float]]:
    out: dict[tuple[str, str], tuple[int, float]] = {}
    for (file, _line, func), (_cc, ncalls, _tt, cum, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        key = (Path(file).name, func)
        calls, total = out.get(key, (0, 0.0))
        out[key] = (calls + ncalls, total + cum)
    return out


def profile(scenario: str = "switch_1", setup: str = "A") -> None:
    stats, steps, wall = _profile_cell(scenario, setup)
    print(f"== profile: {scenario}/{setup} r1, both controllers: {steps} control periods in {wall:.2f} s wall "
          f"({1000 * wall / max(steps, 1):.2f} ms per period, profiler on)")
    by_name = _by_name(stats)
    for key, what in PHASES.items():
        calls, cum = by_name.get(key, (0, 0.0))
        print(f"  {1000 * cum / max(steps, 1):6.3f} ms/period  {calls:6d} calls  {what}")
    buf = io.StringIO()
    stats.stream = buf  # type: ignore[attr-defined]
    stats.sort_stats("tottime").print_stats(18)
    print("  top of the profile (own time):")
    lines = buf.getvalue().splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip().startswith("ncalls")), 0)
    for line in lines[start:start + 19]:
        print("   ", line[:150])


def run_set(scenario: str, repeats: int, jobs: int, out: Path) -> tuple[float, list[dict]]:
    from neucf_hw.cli.main import main as neucf

    t0 = time.perf_counter()
    rc = neucf(["experiments", "--scenario", scenario, "--repeats", str(repeats), "--out", str(out), "--force",
                "--no-progress", "--plots", "none", "--jobs", str(jobs)])
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"neucf experiments --jobs {jobs} failed with exit code {rc}")
    return wall, json.loads((out / "results.json").read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="static_1,static_2,stop,switch_1,switch_2")
    ap.add_argument("--jobs", default="1,2", help="comma-separated worker counts to time")
    ap.add_argument("--profile-only", action="store_true")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start "
          f"(shared with other agents: wall times are noisy, compare within this run)")
    profile()
    if args.profile_only:
        return 0
    base = Path(tempfile.mkdtemp(prefix="neucf_bench_"))
    rates, tables = {}, {}
    for jobs in (int(j) for j in args.jobs.split(",")):
        out = base / f"jobs{jobs}"
        load0 = os.getloadavg()[0]
        wall, records = run_set(args.scenario, args.repeats, jobs, out)
        emulated = sum(r["duration_s"] for r in records)
        rates[jobs] = emulated / wall
        tables[jobs] = b"".join((out / f).read_bytes() for f in ("tables.md", "tables.csv", "tables.json"))
        per_run = statistics.median(r["wall_s"] for r in records)
        print(f"== --jobs {jobs}: {len(records)} runs, {emulated:.0f} s emulated in {wall:.1f} s wall "
              f"({wall / 60:.2f} min, start-up and report included) = {rates[jobs]:.1f} simulated s per wall s; "
              f"median run {per_run:.2f} s wall; load average {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    if len(rates) > 1:
        first, *rest = sorted(rates)
        for jobs in rest:
            same = "the same byte for byte" if tables[jobs] == tables[first] else "DIFFERENT"
            print(f"--jobs {jobs} / --jobs {first}: {rates[jobs] / rates[first]:.2f}x the rate; tables {same}")
    print(f"outputs in {base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
