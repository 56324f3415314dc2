"""Ablation of NeuCF's switch results (issue 12): which of our choices moves them.

    python tests/bench/bench_ablation.py [--repeats 3] [--out DIR] [--only switch|stop]

switch_1 and switch_2, every setup, NeuCF only, on the embedded lockstep emulator through the
real sockets and camera. Each variant changes one thing from the default (position path, the
model's switching rule, our receding horizon, governor off, a stop freezes the plan): the command
path, the switching rule, the governor (on the twist path, where it acts), the horizon (the paper's:
each plan's time to reach p_j runs down, horizon.py), a switch's pause freezing the plan too. A
second table puts the stop rule, the horizon and the clocks beside the stop (the stop path) and the
two-target choice (static_2): the stop braked by our controller, the paper's horizon paced by its plan's duration
(a faster plant clock, 8 real s per model s, and a plan as long in real time, with the plant's
muscle lag 3-4x shorter in real time) against the same clock under our receding horizon. Prints Markdown tables (mean +- sd over runs).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from kortex_emulator.config import CameraConfig  # noqa: E402
from kortex_emulator.emulator import Emulator, loopback_config  # noqa: E402
from neucf_hw.experiments.runner import ExperimentPlan, run_experiments  # noqa: E402
from neucf_hw.experiments.scenarios import load_builtin  # noqa: E402
from neucf_hw.experiments.world import EmulatorWorld  # noqa: E402
from neucf_hw.neucf import NeuCFParams  # noqa: E402
from neucf_hw.neucf.governor import GovernorParams  # noqa: E402

BASE = NeuCFParams()
VARIANTS = [  # (label, command path, params)
    ("default: position path, model's switching, governor off", "position", BASE),
    ("command path: twist", "twist", BASE),
    ("switching: ours (continuation only)", "position", replace(BASE, switch_rule="continuation")),
    ("governor on (twist path)", "twist", replace(BASE, governor=GovernorParams.tuned())),
    ("horizon: the paper's (time to reach p_j)", "position", replace(BASE, horizon_rule="plan")),
    ("a switch's pause freezes the plan too", "position", replace(BASE, freeze_on_switch_pause=True)),
]
# the same plan in real time on a faster plant clock: 8 real s per model s, N steps as long
PACED_N = round(BASE.plant.horizon * BASE.plant_time_scale / 8.0)
PACED = dict(plant_time_scale=8.0, plant=replace(BASE.plant, horizon=PACED_N))
_CLOCK = f"clock {BASE.plant_time_scale:g}, N {BASE.plant.horizon}"
STOP_VARIANTS = [  # the stop and the choice under the stop rules, horizons and clocks
    (f"default: freeze, receding, {_CLOCK}", BASE),
    (f"brake (ours), receding, {_CLOCK}", replace(BASE, stop_rule="brake")),
    (f"brake, paper's horizon, {_CLOCK}", replace(BASE, stop_rule="brake", horizon_rule="plan")),
    (f"brake, paper's horizon, clock 8, N {PACED_N}", replace(BASE, stop_rule="brake", horizon_rule="plan", **PACED)),
    (f"brake, receding, clock 8, N {PACED_N}", replace(BASE, stop_rule="brake", **PACED)),
]
STOP_COLUMNS = ["Stop path (cm)", "Stops halted", "static_2: nearer target", "static_2 path (cm)",
                "Run time stop / static_2 (s)"]
COLUMNS = [("path_length_cm", "Path (cm)", ".1f"), ("second_derivative_variance", "2nd der. var", ".3g"),
           ("fractal_slope_table", "Fractal slope", ".3f"), ("jerk_x_sd", "Jerk x sd", ".3f"),
           ("jerk_y_sd", "Jerk y sd", ".3f"), ("duration_s", "Run time (s)", ".1f")]


def run_variant(world, command: str, params: NeuCFParams, repeats: int, out: Path,
                scenarios: tuple[str, ...] = ("switch_1", "switch_2")) -> list[dict]:
    plan = ExperimentPlan([load_builtin(s) for s in scenarios], repeats=repeats,
                          controllers=("neucf",), command=command)
    return run_experiments(world, plan, out, neucf_params=params, plots="none")


def cell(records: list[dict], scenario: str, key: str, fmt: str) -> str:
    vals = np.array([r[key] for r in records if r["scenario"] == scenario and r.get(key) is not None], float)
    if vals.size == 0:
        return "n/a"
    return f"{vals.mean():{fmt}} ± {vals.std(ddof=1) if vals.size > 1 else 0.0:{fmt}}"


def table(rows: list[tuple[str, list[dict]]]) -> str:
    head = "| Variant | Scenario | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|---|---|" + "---|" * len(COLUMNS)]
    for label, recs in rows:
        for sc in ("switch_1", "switch_2"):
            cells = [cell(recs, sc, k, f) for k, _, f in COLUMNS]
            lines.append(f"| {label} | {sc} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def stop_row(label: str, recs: list[dict]) -> str:
    stops = [r for r in recs if r["scenario"] == "stop"]
    choice = [r for r in recs if r["scenario"] == "static_2"]
    halted = sum(1 for r in stops if r.get("stopped"))
    nearer = sum(1 for r in choice if r.get("reached_id") == 1)
    dur = f"{cell(stops, 'stop', 'duration_s', '.1f')} / {cell(choice, 'static_2', 'duration_s', '.1f')}"
    cells = [cell(stops, "stop", "path_length_cm", ".1f"), f"{halted}/{len(stops)}", f"{nearer}/{len(choice)}",
             cell(choice, "static_2", "path_length_cm", ".1f"), dur]
    return f"| {label} | " + " | ".join(cells) + " |"


def stop_table(world, repeats: int, base: Path) -> str:
    lines = ["| Horizon and clocks | " + " | ".join(STOP_COLUMNS) + " |", "|---|" + "---|" * len(STOP_COLUMNS)]
    for i, (label, params) in enumerate(STOP_VARIANTS):
        t0 = time.perf_counter()
        recs = run_variant(world, "position", params, repeats, base / f"s{i}", ("stop", "static_2"))
        print(f"{label}: {len(recs)} runs in {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
        lines.append(stop_row(label, recs))
    return "\n".join(lines) + "\n\nPaper (Table II): stop path 16.15 cm NeuCF, 15.33 cm polynomial."


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--only", choices=("switch", "stop"), default=None, help="run one of the two tables")
    args = ap.parse_args()
    base = args.out or Path(tempfile.mkdtemp(prefix="neucf_ablation_"))
    cfg = loopback_config(camera=CameraConfig(width=960, height=540, fps=15.0))
    rows: list[tuple[str, list[dict]]] = []
    stops = ""
    with Emulator(cfg) as emu:
        world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
        try:
            for i, (label, command, params) in enumerate(VARIANTS if args.only != "stop" else []):
                t0 = time.perf_counter()
                recs = run_variant(world, command, params, args.repeats, base / f"v{i}")
                print(f"{label}: {len(recs)} runs in {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
                rows.append((label, recs))
            if args.only != "switch":
                stops = stop_table(world, args.repeats, base)
        finally:
            world.close()
    if rows:
        print(table(rows))
    if stops:
        print("\n" + stops)
    return 0


if __name__ == "__main__":
    sys.exit(main())
