#!/usr/bin/env python3
"""Time the experiment set through the real sockets on embedded lockstep emulators (what
`neucf experiments` does): first one cell's control loop timed without a profiler (wall and CPU
time per control period, context switches per control step), then again with each part of a
control step timed by per-thread CPU clocks (``time.thread_time``: no profiler's own cost, which
inflates code that makes many small C calls several-fold), then profiled (cProfile of the
runner's thread, and of the embedded emulator's threads where they serve the lockstep exchange
and the Kortex requests: they share the process), then the whole set with --jobs 1 and with
--jobs 2, in one run, with simulated seconds per wall second for each, the CPU time of all its
processes per emulated second (how fast the host itself was: it changes from day to day), and
whether their tables are the same byte for byte.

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
import resource
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

PHASES = {  # (file, function) in the runner's profile -> what it is in a control period
    ("lockstep.py", "advance"): "lockstep exchange (clock, feedback of the new state, camera frame when due)",
    ("kortex_arm.py", "feedback"): "feedback (the sample the exchange brought)",
    ("kortex_arm.py", "set_velocity"): "twist, Base.SendTwistCommand over TCP",
    ("pipeline.py", "process"): "camera detection + tracking",
    ("sources.py", "read"): "camera frame by its own request (first of a trial, after a scene change)",
    ("script.py", "play"): "scripted beacon events (scene service)",
    ("controller.py", "step"): "NeuCF controller step",
    ("cubic.py", "step"): "polynomial controller step",
}
EMULATOR_PHASES = {  # the same for the emulator's threads
    ("clock_socket.py", "answer"): "lockstep exchange served (the clock's socket)",
    ("clock.py", "advance"): "  physics: 1 ms steps + observers (clock.py)",
    ("arm.py", "step"): "    of which ArmSim.step (robot/arm.py)",
    ("cyclic_service.py", "feedback"): "  BaseCyclic feedback of the new state",
    ("service.py", "_state"): "  scene state",
    ("service.py", "_frame"): "  camera frame when due, rendered into the shared-memory ring",
    ("render.py", "render"): "    of which Renderer.render",
    ("server.py", "_handle"): "Kortex requests (the twist), decode to reply",
}

# (module, class or None, function, what it is): timed with per-thread CPU clocks, no profiler
PARTS = (
    ("neucf_hw.experiments.runner", None, "_control_step", "runner: the control step, all of it"),
    ("neucf_hw.neucf.controller", "NeuCFController", "step", "  NeuCF controller step"),
    ("neucf_hw.baseline.cubic", "PolynomialController", "step", "  polynomial controller step"),
    ("neucf_hw.camera.pipeline", "BeaconPipeline", "process", "  camera detection + tracking"),
    ("neucf_hw.arm.kortex_arm", "KortexArm", "set_velocity", "  twist, the client's side"),
    ("neucf_hw.arm.kortex_arm", "KortexArm", "feedback", "  feedback (the sample the exchange brought)"),
    ("neucf_hw.experiments.world", "EmulatorWorld", "wait", "runner: the lockstep exchange, the client's side"),
    ("kortex_emulator.scene.clock_socket", None, "answer", "emulator: the lockstep exchange served"),
    ("kortex_emulator.robot.arm", "ArmSim", "step", "  physics (ArmSim.step)"),
    ("kortex_emulator.services.cyclic_service", "CyclicService", "feedback", "  BaseCyclic feedback of the new state"),
    ("kortex_emulator.scene.service", "SceneServicer", "_frame", "  camera frame when due (rendering)"),
    ("neucf_hw.kortex.server", "KortexServer", "_handle", "emulator: Kortex requests (the twist), decode to reply"),
)


class PartClocks:
    """The CPU time each part of a control step takes in the thread that runs it (time.thread_time:
    what a profiler's own cost does not inflate), and each thread's total."""

    def __init__(self) -> None:
        self.parts: dict[str, list[int]] = {}
        self.threads: dict[str, int] = {}
        self._undo: list[tuple[object, str, object]] = []

    def __enter__(self) -> "PartClocks":
        import importlib

        for module, owner, name, label in PARTS:
            holder = importlib.import_module(module)
            holder = getattr(holder, owner) if owner else holder
            fn = getattr(holder, name)
            self._undo.append((holder, name, fn))
            setattr(holder, name, self._timed(label, fn))
        run = threading.Thread.run
        self._undo.append((threading.Thread, "run", run))
        threading.Thread.run = self._thread_timed(run)
        return self

    def __exit__(self, *exc) -> None:
        for holder, name, fn in reversed(self._undo):
            setattr(holder, name, fn)

    def _timed(self, label: str, fn):
        entry = self.parts.setdefault(label, [0, 0])

        def timed(*args, **kwargs):
            t0 = time.thread_time_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                entry[0] += 1
                entry[1] += time.thread_time_ns() - t0
        return timed

    def _thread_timed(self, run):
        threads = self.threads

        def timed(thread: threading.Thread) -> None:
            t0 = time.thread_time_ns()
            try:
                run(thread)
            finally:
                threads[thread.name] = threads.get(thread.name, 0) + time.thread_time_ns() - t0
        return timed


def part_clocks(scenario: str, setup: str) -> None:
    """One cell with every part of a control step timed by per-thread CPU clocks."""
    with PartClocks() as clocks:
        t0 = time.thread_time_ns()
        _periods, steps, _wall, cpu = _run_cell(scenario, setup)
        main_ns = time.thread_time_ns() - t0
    print(f"== the same cell, CPU time per control step of each part, per-thread clocks (no profiler): "
          f"{1000 * cpu / steps:.3f} ms per step, the whole process")
    for label, (calls, ns) in clocks.parts.items():
        print(f"  {ns / steps / 1e6:6.3f} ms/step  {calls:6d} calls  {label}")
    busiest = sorted(clocks.threads.items(), key=lambda kv: -kv[1])[:3]
    print("  threads: " + ", ".join(f"{name} {ns / steps / 1e6:.3f}" for name, ns in
                                    [("runner (main)", main_ns), *busiest]) + " ms/step (a cell's start-up included)")


class ThreadProfiles:
    """cProfile of a function wherever it runs: one profile per thread (a profile follows one
    thread), merged for the report."""

    def __init__(self) -> None:
        self._profiles: dict[int, cProfile.Profile] = {}
        self._lock = threading.Lock()

    def wrap(self, fn):
        def profiled(*args, **kwargs):
            with self._lock:
                prof = self._profiles.setdefault(threading.get_ident(), cProfile.Profile())
            return prof.runcall(fn, *args, **kwargs)
        return profiled

    def stats(self) -> pstats.Stats | None:
        profiles = list(self._profiles.values())
        return pstats.Stats(*profiles) if profiles else None


def _run_cell(scenario: str, setup: str, runner_profile: cProfile.Profile | None = None) -> tuple[int, int, float, float]:
    """One cell (both controllers): (recorded periods, control steps, wall s, process CPU s)."""
    from neucf_hw.experiments import runner
    from neucf_hw.experiments.embedded import embedded_world
    from neucf_hw.experiments.scenarios import load_builtin

    sc = load_builtin(scenario)
    su = next(s for s in sc.setups if s.name == setup)
    runs, steps = [], [0]
    step = runner._control_step

    def counted(*args, **kwargs):
        steps[0] += 1
        return step(*args, **kwargs)

    runner._control_step = counted
    try:
        with embedded_world() as world:
            t0, c0 = time.perf_counter(), time.process_time()
            if runner_profile is not None:
                runner_profile.enable()
            runner.run_cell(world, runner.ExperimentPlan([sc]), sc, su, 1, runs.append)
            if runner_profile is not None:
                runner_profile.disable()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        runner._control_step = step
    return sum(len(r.trajectory.t) for r in runs), steps[0], wall, cpu


def _profile_cell(scenario: str, setup: str) -> tuple[pstats.Stats, pstats.Stats | None, int, float]:
    from kortex_emulator.scene import clock_socket
    from neucf_hw.kortex.server import KortexServer

    emulator = ThreadProfiles()
    answer, handle = clock_socket.answer, KortexServer._handle
    clock_socket.answer, KortexServer._handle = emulator.wrap(answer), emulator.wrap(handle)
    prof = cProfile.Profile()
    try:
        periods, _steps, wall, _cpu = _run_cell(scenario, setup, prof)
    finally:
        clock_socket.answer, KortexServer._handle = answer, handle
    return pstats.Stats(prof), emulator.stats(), periods, wall


def _by_name(stats: pstats.Stats) -> dict[tuple[str, str], tuple[int, float]]:
    out: dict[tuple[str, str], tuple[int, float]] = {}
    for (file, _line, func), (_cc, ncalls, _tt, cum, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        key = (Path(file).name, func)
        calls, total = out.get(key, (0, 0.0))
        out[key] = (calls + ncalls, total + cum)
    return out


def _phases(stats: pstats.Stats, phases: dict, periods: int) -> None:
    by_name = _by_name(stats)
    for key, what in phases.items():
        calls, cum = by_name.get(key, (0, 0.0))
        print(f"  {1000 * cum / max(periods, 1):6.3f} ms/period  {calls:6d} calls  {what}")


def _top(stats: pstats.Stats, n: int = 18) -> None:
    buf = io.StringIO()
    stats.stream = buf  # type: ignore[attr-defined]
    stats.sort_stats("tottime").print_stats(n)
    lines = buf.getvalue().splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip().startswith("ncalls")), 0)
    for line in lines[start:start + n + 1]:
        print("   ", line[:150])


def profile(scenario: str = "switch_1", setup: str = "A") -> None:
    import cv2

    cv2.setNumThreads(1)  # one OpenCV thread, as in the experiment workers (parallel.SINGLE_THREAD_ENV)
    load, switches = os.getloadavg()[0], _context_switches()
    periods, steps, wall, cpu = _run_cell(scenario, setup)
    switches = _context_switches() - switches
    print(f"== {scenario}/{setup} r1, both controllers, no profiler: {periods} recorded control periods "
          f"({steps} control steps with the unrecorded pace-setting reach) in {wall:.2f} s wall: "
          f"{1000 * wall / periods:.2f} ms per period wall, {1000 * cpu / periods:.2f} ms CPU (the whole "
          f"process: runner and emulator); {switches / steps:.1f} context switches per control step (a "
          f"thread wake-up costs tens of microseconds here); load average {load:.1f} -> {os.getloadavg()[0]:.1f}")
    part_clocks(scenario, setup)
    stats, emulator, periods, wall = _profile_cell(scenario, setup)
    print(f"== profile of the same cell: {periods} periods in {wall:.2f} s wall "
          f"({1000 * wall / max(periods, 1):.2f} ms per period, profilers on)")
    print("  the runner's thread:")
    _phases(stats, PHASES, periods)
    if emulator is not None:
        print("  the embedded emulator's threads (their own time, beside the runner's waits for them):")
        _phases(emulator, EMULATOR_PHASES, periods)
    print("  top of the runner's profile (own time):")
    _top(stats)
    if emulator is not None:
        print("  top of the emulator's profile (own time):")
        _top(emulator, 12)


def _context_switches() -> int:
    """Voluntary and involuntary context switches of this process's threads so far (ended ones too)."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_nvcsw + ru.ru_nivcsw


def cpu_seconds() -> float:
    """User + system CPU time of this process and of its children that have ended (the workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def cpu_model() -> str:
    """The CPU's name, as the kernel reports it (the host's speed differs from day to day)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def run_set(scenario: str, repeats: int, jobs: int, out: Path) -> tuple[float, float, list[dict]]:
    """(wall s, CPU s of every process, records) of one `neucf experiments` run."""
    from neucf_hw.cli.main import main as neucf

    t0, c0 = time.perf_counter(), cpu_seconds()
    rc = neucf(["experiments", "--scenario", scenario, "--repeats", str(repeats), "--out", str(out), "--force",
                "--no-progress", "--plots", "none", "--jobs", str(jobs)])
    wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
    if rc != 0:
        raise SystemExit(f"neucf experiments --jobs {jobs} failed with exit code {rc}")
    return wall, cpu, json.loads((out / "results.json").read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="static_1,static_2,stop,switch_1,switch_2")
    ap.add_argument("--jobs", default="1,2", help="comma-separated worker counts to time")
    ap.add_argument("--profile-only", action="store_true")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores ({cpu_model()}), load average {os.getloadavg()[0]:.1f} at the start "
          f"(shared with other agents: wall times are noisy, compare within this run; the CPU time per emulated "
          f"second below shows how fast the host itself was)")
    profile()
    if args.profile_only:
        return 0
    base = Path(tempfile.mkdtemp(prefix="neucf_bench_"))
    rates, tables = {}, {}
    for jobs in (int(j) for j in args.jobs.split(",")):
        out = base / f"jobs{jobs}"
        load0 = os.getloadavg()[0]
        wall, cpu, records = run_set(args.scenario, args.repeats, jobs, out)
        emulated = sum(r["duration_s"] for r in records)
        rates[jobs] = emulated / wall
        tables[jobs] = b"".join((out / f).read_bytes() for f in ("tables.md", "tables.csv", "tables.json"))
        per_run = statistics.median(r["wall_s"] for r in records)
        print(f"== --jobs {jobs}: {len(records)} runs, {emulated:.0f} s emulated in {wall:.1f} s wall "
              f"({wall / 60:.2f} min, start-up and report included) = {rates[jobs]:.1f} simulated s per wall s; "
              f"median run {per_run:.2f} s wall; CPU of all processes {cpu:.0f} s "
              f"({1e3 * cpu / emulated:.0f} ms per emulated s); load average {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    if len(rates) > 1:
        first, *rest = sorted(rates)
        for jobs in rest:
            same = "the same byte for byte" if tables[jobs] == tables[first] else "DIFFERENT"
            print(f"--jobs {jobs} / --jobs {first}: {rates[jobs] / rates[first]:.2f}x the rate; tables {same}")
    print(f"outputs in {base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
