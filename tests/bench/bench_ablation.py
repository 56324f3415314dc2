"""Ablation of NeuCF's switch results (issue 12): which of our choices moves them.

    python tests/bench/bench_ablation.py [--repeats 3] [--out DIR]

switch_1 and switch_2, every setup, NeuCF only, on the embedded lockstep emulator through the
real sockets and camera. Each variant changes one thing from the default (position path, the
model's switching rule, governor off): the command path, the switching rule, the governor (on the
twist path, where it acts). The horizon as the paper defines it (time to reach p_j) is not
implemented: its row says so. Prints a Markdown table (mean ± sd over runs).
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
]
COLUMNS = [("path_length_cm", "Path (cm)", ".1f"), ("second_derivative_variance", "2nd der. var", ".3g"),
           ("fractal_slope_table", "Fractal slope", ".3f"), ("jerk_x_sd", "Jerk x sd", ".3f"),
           ("jerk_y_sd", "Jerk y sd", ".3f"), ("duration_s", "Run time (s)", ".1f")]


def run_variant(world, command: str, params: NeuCFParams, repeats: int, out: Path) -> list[dict]:
    plan = ExperimentPlan([load_builtin("switch_1"), load_builtin("switch_2")], repeats=repeats,
                          controllers=("neucf",), command=command)
    return run_experiments(world, plan, out, neucf_params=params, plots="none")


def cell(records: list[dict], scenario: str, key: str, fmt: str) -> str:
    vals = np.array([r[key] for r in records if r["scenario"] == scenario and r.get(key) is not None], float)
    if vals.size == 0:
        return "n/a"
    return f"{vals.mean():{fmt}} ± {vals.std(ddof=1) if vals.size > 1 else 0.0:{fmt}}"


def table(rows: list[tuple[str, list[dict] | None]]) -> str:
    head = "| Variant | Scenario | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|---|---|" + "---|" * len(COLUMNS)]
    for label, recs in rows:
        for sc in ("switch_1", "switch_2"):
            cells = ["not implemented"] * len(COLUMNS) if recs is None else [cell(recs, sc, k, f) for k, _, f in COLUMNS]
            lines.append(f"| {label} | {sc} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    base = args.out or Path(tempfile.mkdtemp(prefix="neucf_ablation_"))
    cfg = loopback_config(camera=CameraConfig(width=960, height=540, fps=15.0))
    rows: list[tuple[str, list[dict] | None]] = []
    with Emulator(cfg) as emu:
        world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
        try:
            for i, (label, command, params) in enumerate(VARIANTS):
                t0 = time.perf_counter()
                recs = run_variant(world, command, params, args.repeats, base / f"v{i}")
                print(f"{label}: {len(recs)} runs in {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
                rows.append((label, recs))
        finally:
            world.close()
    rows.append(("horizon: the paper's (time to reach p_j)", None))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
