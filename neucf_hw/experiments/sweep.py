"""A parameter sweep's cells and its output folder.

Cells are (parameter set, scenario, setup, repeat) with every controller (the first sets the pace,
as in ``neucf experiments``); each runs on a fresh embedded emulator, so a run's numbers are those
``neucf experiments`` gives for the same cell and parameters, wherever the cell ran.

Output folder:
- ``sweep.json``: the grid, the parameter sets, every run's record with its parameter set and
  parameters, the cells that failed and the workers that were lost (rewritten atomically at most
  every few seconds while the sweep runs, at once when a cell fails or a worker is lost, and at the
  end);
- ``trajectories/p<set>_<scenario>_<setup>_r<repeat>_<controller>.csv``;
- ``tables.md`` (the paper's tables for each parameter set, one section per set) and
  ``sets/p<set>/tables.md|csv|json``;
- ``plots/sweep_metrics.png``: each chosen metric against each swept parameter (mean and standard
  deviation over the runs with that value, one line per controller).
"""
from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Optional, Sequence

from ..datafile import write_atomic
from .parallel import CellTask
from .records import TrialResult, make_out_dir, record_of
from .sweep_spec import SweepSpec, neucf_params

log = logging.getLogger(__name__)

SAVE_EVERY_S = 5.0


def sweep_tasks(spec: SweepSpec) -> list[CellTask]:
    """Every cell of the sweep, parameter set by parameter set, in the order the output keeps."""
    tasks: list[CellTask] = []
    for set_no, overrides in enumerate(spec.sets, start=1):
        params = neucf_params(overrides)
        for sc in spec.scenarios:
            for su in sc.setups:
                if spec.setups is not None and su.name not in spec.setups:
                    continue
                for r in spec.repeats:
                    tasks.append(CellTask(len(tasks), sc, su.name, r, spec.controllers, params, set_no))
    return tasks


def prepare_sweep_dir(out: Path, force: bool) -> Path:
    """A folder for a new sweep: refused when it is a file or holds another sweep (unless ``force``)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"output folder {out} is a file")
    if (out / "sweep.json").exists():
        if not force:
            raise ValueError(f"output folder {out} holds another sweep (sweep.json); choose another --out, "
                             f"or add --force to replace it")
        for f in [out / "sweep.json", out / "tables.md", *(out / "trajectories").glob("*.csv"),
                  *(out / "plots").glob("*.png"), *(out / "sets").glob("p*/tables.*")]:
            f.unlink(missing_ok=True)
    make_out_dir(out)
    return out


class SweepStore:
    """The sweep's output folder, written as cells finish (see the module docstring)."""

    def __init__(self, out_dir: Path, spec: SweepSpec, grid_file: str) -> None:
        self.out_dir, self.spec, self.grid_file = out_dir, spec, grid_file
        self.records: list[dict] = []
        self.failures: list[dict] = []
        self.lost: list[dict] = []
        self._saved = 0.0

    def add(self, result: TrialResult, task: CellTask) -> dict:
        name = f"p{task.param_set}_{result.scenario}_{result.setup}_r{result.repeat}_{result.controller}.csv"
        result.trajectory.write_csv(self.out_dir / "trajectories" / name)
        rec = {"param_set": task.param_set, "params": self.spec.sets[task.param_set - 1],
               **record_of(result, f"trajectories/{name}")}
        self.records.append(rec)
        if time.monotonic() - self._saved >= SAVE_EVERY_S:
            self.save()
        return rec

    def fail(self, task: CellTask, error: str) -> None:
        self.failures.append({"param_set": task.param_set, "scenario": task.scenario.name, "setup": task.setup,
                              "repeat": task.repeat, "error": error})
        self.save()  # rare, and worth keeping even if the sweep is then cut short

    def lose(self, task: CellTask, worker: str, reason: str) -> None:
        self.lost.append({"worker": worker, "param_set": task.param_set, "cell": task.label, "reason": reason})
        self.save()  # a lost worker may be the first sign of a lost cluster, which ends this process

    def save(self) -> None:
        doc = {"grid": self.grid_file, "swept": self.spec.swept, "metrics": self.spec.metrics,
               "controllers": list(self.spec.controllers),
               "parameter_sets": [{"param_set": i, "params": s} for i, s in enumerate(self.spec.sets, start=1)],
               "runs": self.records, "failures": self.failures, "lost_workers": self.lost}
        write_atomic(self.out_dir / "sweep.json", json.dumps(doc, indent=1))
        self._saved = time.monotonic()

    def finish(self) -> list[Path]:
        """sweep.json, the tables of each parameter set and the metrics plot."""
        from .tables import write_tables
        from .report import tables_markdown

        self.save()
        sections = []
        for set_no, overrides in enumerate(self.spec.sets, start=1):
            recs = [r for r in self.records if r["param_set"] == set_no]
            if recs:
                write_tables(recs, self.out_dir / "sets" / f"p{set_no}")
                sections.append(f"## Parameter set {set_no}: {describe_set(overrides)}\n\n{tables_markdown(recs)}")
        write_atomic(self.out_dir / "tables.md", "\n\n".join(sections) + "\n")
        written = [self.out_dir / "sweep.json", self.out_dir / "tables.md"]
        plot = plot_metrics(self.records, self.spec, self.out_dir / "plots" / "sweep_metrics.png")
        return written + ([plot] if plot else [])


def describe_set(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in overrides.items()) or "defaults"


def mean_sd(values: Sequence[float]) -> tuple[float, float]:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return math.nan, math.nan
    m = sum(vals) / len(vals)
    return m, math.sqrt(sum((v - m) ** 2 for v in vals) / len(vals))


def plot_metrics(records: list[dict], spec: SweepSpec, path: Path) -> Optional[Path]:
    """Each metric (rows) against each swept parameter (columns); None when nothing is swept."""
    swept = spec.swept
    if not swept or not records:
        return None
    from .plots import _save, plt

    fig, axes = plt.subplots(len(spec.metrics), len(swept), squeeze=False,
                             figsize=(4.2 * len(swept), 3.0 * len(spec.metrics)))
    for col, name in enumerate(swept):
        values = sorted({r["params"].get(name) for r in records if r["params"].get(name) is not None})
        for row, metric in enumerate(spec.metrics):
            ax = axes[row][col]
            for ctrl in spec.controllers:
                stats = [mean_sd([r.get(metric) for r in records
                                   if r["controller"] == ctrl and r["params"].get(name) == v]) for v in values]
                ax.errorbar(values, [s[0] for s in stats], yerr=[s[1] for s in stats], marker="o", capsize=3,
                            label=ctrl)
            ax.set_xlabel(name)
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("sweep: mean and sd over the runs with each value")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)
