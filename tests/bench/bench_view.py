#!/usr/bin/env python3
"""What the live view costs the control loop: time per control step of a NeuCF static_1 trial on
the embedded lockstep emulator (camera frame and detection, controller, driver RPCs, Advance),
without the view, with the view served but no page open, and with one headless Chromium page
attached (Debian's /usr/bin/chromium through Playwright). Configurations alternate, in reversed
order every other round, so machine load drifts hit them alike.

    python tests/bench/bench_view.py [--rounds 3] [--trials 2] [--paced]

--paced also runs trials paced to real time (as --view does) and reports the loop's busy time per
25 ms step and how many steps overran the period.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "view"))

CONTROL_PERIOD_S = 0.025


class StepClock:
    """Wraps a world: the wall time of each control-period wait() call, entry and exit."""

    def __init__(self, inner) -> None:
        self.inner, self.enter, self.exit = inner, [], []
        self.cpu, self.proc_cpu = [], []  # this thread's / the whole process's CPU time at each entry

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def wait(self, seconds: float) -> None:
        timed = abs(seconds - CONTROL_PERIOD_S) < 1e-9
        if timed:
            self.enter.append(time.perf_counter())
            self.cpu.append(time.thread_time())
            self.proc_cpu.append(time.process_time())
        self.inner.wait(seconds)
        if timed:
            self.exit.append(time.perf_counter())

    def per_step_ms(self) -> list[float]:
        return [1e3 * (b - a) for a, b in zip(self.enter, self.enter[1:]) if b - a < 1.0]

    def cpu_ms(self, series) -> list[float]:
        return [1e3 * (b - a) for a, b, t0, t1 in zip(series, series[1:], self.enter, self.enter[1:]) if t1 - t0 < 1.0]

    def busy_ms(self, sleep_of) -> list[float]:
        """Per step: the loop's own work plus the Advance RPC, without the pacing sleep."""
        return [1e3 * (nxt - ex) + adv for ex, nxt, adv in zip(self.exit, self.enter[1:], sleep_of[1:])]


class AdvanceClock:
    """Wraps the inner (lockstep) world to time Advance alone, under the pacing wrapper."""

    def __init__(self, inner) -> None:
        self.inner, self.ms = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def wait(self, seconds: float) -> None:
        t0 = time.perf_counter()
        self.inner.wait(seconds)
        if abs(seconds - CONTROL_PERIOD_S) < 1e-9:
            self.ms.append(1e3 * (time.perf_counter() - t0))


def _run(world, observer, trials: int) -> None:
    from neucf_hw.experiments.runner import run_trial
    from neucf_hw.experiments.scenarios import load_builtin

    sc = load_builtin("static_1")
    for k in range(trials):
        run_trial(world, sc, sc.setup("A"), k + 1, "neucf", seed=k + 1, observer=observer)


def _stats(ms: list[float]) -> str:
    q = statistics.quantiles(ms, n=100)
    return (f"{len(ms):5d} steps  median {statistics.median(ms):6.2f}  p90 {q[89]:6.2f}  p99 {q[98]:6.2f}  "
            f"mean {statistics.fmean(ms):6.2f} ms")


class Rig:
    def __init__(self) -> None:
        from kortex_emulator.config import CameraConfig
        from kortex_emulator.emulator import Emulator, loopback_config
        from neucf_hw.experiments.world import EmulatorWorld
        from neucf_hw.scene.client import SceneClient
        from neucf_hw.view.actions import SceneActions
        from neucf_hw.view.hub import Hub
        from neucf_hw.view.observer import RunObserver
        from neucf_hw.view.server import ViewControls, ViewSettings, serve_view

        self.emu = Emulator(loopback_config(camera=CameraConfig(width=960, height=540, fps=15.0))).start()
        self.world = EmulatorWorld(self.emu.url, f"127.0.0.1:{self.emu.scene_port}", camera_fps=15.0)
        self.hub = Hub()
        self.observer = RunObserver(self.hub)
        self.observer.status("running")
        scene = SceneActions(SceneClient(self.world.scene_target, stub=self.world.scene))
        self.server = serve_view(self.hub, ViewControls(scene=scene), ViewSettings(port=0))

    def close(self) -> None:
        self.server.stop()
        self.world.close()
        self.emu.stop()


def _configs(rig, page):
    from neucf_hw.view.live_world import LiveWorld

    yield "no view", lambda: rig.world, None
    yield "view served, no page", lambda: LiveWorld(rig.world, rig.hub), rig.observer
    if page is not None:
        yield "view + 1 Chromium page", lambda: LiveWorld(rig.world, rig.hub), rig.observer


def _publish_cost() -> None:
    """The hooks alone: what one control step pays the hub, with nobody watching."""
    from neucf_hw.view.hub import Hub
    from neucf_hw.view.observer import RunObserver

    obs, n = RunObserver(Hub()), 200_000
    beacons, out = [], object()
    t0 = time.perf_counter()
    for i in range(n):
        obs.step(i * CONTROL_PERIOD_S, beacons, out, "moving")
    print(f"\nobserver.step (one hub publish), nobody watching: {1e9 * (time.perf_counter() - t0) / n:.0f} ns per step")


def _flat_out(rig, page, rounds: int, trials: int) -> None:
    _run(rig.world, None, 1)  # warm-up, not counted
    results: dict[str, list[float]] = {}
    cpu: dict[str, list[float]] = {}
    proc: dict[str, list[float]] = {}
    ticks: dict[str, list[float]] = {}
    for r in range(rounds):
        configs = list(_configs(rig, page))
        for name, make, observer in (configs if r % 2 == 0 else configs[::-1]):  # no config always first
            clock = StepClock(make())
            n0, t0 = (page.evaluate("neucfView.ticks") if page is not None else 0), time.perf_counter()
            _run(clock, observer, trials)
            if "Chromium" in name:
                ticks.setdefault(name, []).append((page.evaluate("neucfView.ticks") - n0) / (time.perf_counter() - t0))
            results.setdefault(name, []).extend(clock.per_step_ms())
            cpu.setdefault(name, []).extend(clock.cpu_ms(clock.cpu))
            proc.setdefault(name, []).extend(clock.cpu_ms(clock.proc_cpu))
    print("\nLockstep, as fast as it goes: wall time per control step (whole loop iteration)")
    for name, ms in results.items():
        extra = f"  (page got {statistics.fmean(ticks[name]):.1f} ticks/s)" if name in ticks else ""
        print(f"  {name:24s} {_stats(ms)}{extra}")
    print("CPU time per control step: the control loop's own thread | the whole process (emulator, camera, server)")
    for name in results:
        print(f"  {name:24s} loop thread median {statistics.median(cpu[name]):5.2f} mean {statistics.fmean(cpu[name]):5.2f} ms"
              f" | process median {statistics.median(proc[name]):5.2f} mean {statistics.fmean(proc[name]):5.2f} ms")


def _paced(rig, page, rounds: int) -> None:
    from neucf_hw.view.live_world import LiveWorld

    print("\nPaced to real time (as with --view): busy time per 25 ms step (loop work + Advance, no sleep)")
    for name, _make, observer in _configs(rig, page):
        busy: list[float] = []
        for _ in range(rounds):
            adv = AdvanceClock(rig.world)
            clock = StepClock(LiveWorld(adv, rig.hub, pace=1.0))
            _run(clock, observer, 1)
            busy.extend(clock.busy_ms(adv.ms))
        over = sum(b > 1e3 * CONTROL_PERIOD_S for b in busy)
        print(f"  {name:24s} {_stats(busy)}  overran the period: {over}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--trials", type=int, default=2, help="trials per configuration and round")
    ap.add_argument("--paced", action="store_true")
    args = ap.parse_args()
    from view_rig import browser_skip_reason, launch_chromium

    _publish_cost()
    rig = Rig()
    reason = browser_skip_reason()
    try:
        if reason is not None:
            print(f"no browser: {reason}; measuring without a page")
            _flat_out(rig, None, args.rounds, args.trials)
            if args.paced:
                _paced(rig, None, 1)
            return 0
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1400, "height": 1500})
            page.goto(rig.server.url)
            page.wait_for_function("neucfView.connected", timeout=15000)
            _flat_out(rig, page, args.rounds, args.trials)
            if args.paced:
                _paced(rig, page, 1)
            browser.close()
    finally:
        rig.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
