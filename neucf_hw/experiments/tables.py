"""Result tables in the layout of the paper's Tables I-III (Markdown, CSV, JSON).

Input: result records (dicts) with at least ``scenario``, ``controller`` ("neucf" or
"polynomial") and the metric keys of :func:`neucf_hw.experiments.metrics.compute_record_metrics`.
Cells are "mean ± sd" over the trials (setups x repeats) of one scenario and controller, except
the acceleration and jerk rows, which follow the paper: mean over trials of the per-trajectory
mean ± mean over trials of the per-trajectory standard deviation (METRICS.md).
"""
from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

import numpy as np

from neucf_hw.experiments.metrics import compute_record_metrics  # re-exported for the runner

__all__ = ["Cell", "Row", "Table", "RowSpec", "TABLE_SPECS", "PAPER_VALUES", "build_tables",
           "to_markdown", "to_csv", "to_json", "write_tables", "compute_record_metrics"]

CONTROLLERS = ("neucf", "polynomial")
CONTROLLER_LABEL = {"neucf": "NeuCF", "polynomial": "Polynomial"}


@dataclass(frozen=True)
class RowSpec:
    label: str
    key: str  # record key of the value (or of the per-trajectory mean)
    fmt: str  # format spec for mean and sd
    sd_key: Optional[str] = None  # per-trajectory sd key (acceleration / jerk rows)
    ours: bool = False  # a measure of ours beside the paper's (labelled, after the paper's rows)
    paper_key: Optional[str] = None  # the paper's number to show beside it (default: key)


@dataclass(frozen=True)
class TableSpec:
    name: str
    title: str
    scenarios: tuple[str, ...]
    rows: tuple[RowSpec, ...]
    notes: str = ""


def _axis_rows(what: str, key: str, unit: str, paper_key: str) -> tuple[RowSpec, ...]:
    """The paper's acceleration / jerk rows: per axis (x and y), its one number shown beside both."""
    return tuple(RowSpec(f"{what} {ax} ({unit})", f"{key}_{ax}_mean", ".3f", f"{key}_{ax}_sd", paper_key=paper_key)
                 for ax in "xy")


_PER_AXIS = (*_axis_rows("Acceleration", "accel", "cm/s^2", "accel_mean"),
             *_axis_rows("Jerk", "jerk", "cm/s^3", "jerk_mean"))
_OURS_TANGENTIAL = (RowSpec("Acceleration along the path (cm/s^2)", "accel_mean", ".3f", "accel_sd", ours=True,
                            paper_key="-"),
                    RowSpec("Jerk along the path (cm/s^3)", "jerk_mean", ".3f", "jerk_sd", ours=True, paper_key="-"))
_R2_PAPER = RowSpec("Straightness r^2", "r2_ols", ".4f", paper_key="r2")
_R2_OURS = RowSpec("Straightness r^2, principal axis", "r2", ".4f", ours=True, paper_key="-")
_NOTES = {
    "r2": "Straightness r^2: ordinary least squares of y on x in the table axes (the paper's); ours beside it "
          "regresses along the path's principal axis (rotation-invariant).",
    "axes": "Acceleration and jerk: per axis, mean of per-trajectory means ± mean of per-trajectory sds "
            "(Savitzky-Golay on 50 Hz samples, METRICS.md); the paper gives one number for both axes.",
    "switch": "2nd derivative variance: var of the second difference of x and of y (metres) on positions "
              "resampled at 5 Hz, summed. Fractal slope: box counting on 50 box sizes from 0.5 to 52 cm, grid "
              "anchored at W's origin (the paper's scales are not given). Fractal dimension (ours): the positive "
              "box-counting slope over 50 sizes from 1/512 to 1/4 of the path's extent.",
}
TABLE_SPECS: tuple[TableSpec, ...] = (
    TableSpec("table_I_static", "Experimental results for static cases", ("static_1", "static_2"), (
        RowSpec("X Error (cm)", "error_x_cm", ".2f"),
        RowSpec("Y Error (cm)", "error_y_cm", ".2f"),
        RowSpec("Path Length (cm)", "path_length_cm", ".2f"),
        _R2_PAPER, _R2_OURS,
    ), notes=_NOTES["r2"]),
    TableSpec("table_II_stop", "Experimental results for stop cases", ("stop",), (
        RowSpec("Path Length (cm)", "path_length_cm", ".2f"),
        _R2_PAPER, *_PER_AXIS, _R2_OURS, *_OURS_TANGENTIAL,
    ), notes=_NOTES["r2"] + " " + _NOTES["axes"]),
    TableSpec("table_III_switch", "Experimental results for switch cases", ("switch_1", "switch_2"), (
        RowSpec("2nd Der. Variance", "second_derivative_variance", ".3g"),
        RowSpec("Fractal slope, table grid", "fractal_slope_table", ".3f"),
        *_PER_AXIS,
        RowSpec("Path Length (cm)", "path_length_cm", ".2f", ours=True),
        RowSpec("Fractal dimension", "fractal_dimension", ".3f", ours=True),
        *_OURS_TANGENTIAL,
    ), notes=_NOTES["switch"] + " " + _NOTES["axes"]),
)

# The paper's published numbers (mean, sd or None), for side-by-side comparison.
PAPER_VALUES: dict[tuple[str, str, str], tuple[float, Optional[float]]] = {
    ("static_1", "neucf", "error_x_cm"): (0.32, 0.02), ("static_1", "polynomial", "error_x_cm"): (0.20, 0.01),
    ("static_2", "neucf", "error_x_cm"): (0.20, 0.12), ("static_2", "polynomial", "error_x_cm"): (0.12, 0.04),
    ("static_1", "neucf", "error_y_cm"): (0.39, 0.28), ("static_1", "polynomial", "error_y_cm"): (0.74, 0.12),
    ("static_2", "neucf", "error_y_cm"): (0.87, 0.14), ("static_2", "polynomial", "error_y_cm"): (0.77, 0.01),
    ("static_1", "neucf", "path_length_cm"): (31.02, None), ("static_1", "polynomial", "path_length_cm"): (30.92, None),
    ("static_2", "neucf", "path_length_cm"): (28.22, None), ("static_2", "polynomial", "path_length_cm"): (28.83, None),
    ("static_1", "neucf", "r2"): (0.9994, None), ("static_1", "polynomial", "r2"): (1.0, None),
    ("static_2", "neucf", "r2"): (0.9985, None), ("static_2", "polynomial", "r2"): (0.9999, None),
    ("stop", "neucf", "path_length_cm"): (16.15, None), ("stop", "polynomial", "path_length_cm"): (15.33, None),
    ("stop", "neucf", "r2"): (0.9983, None), ("stop", "polynomial", "r2"): (0.9999, None),
    ("stop", "neucf", "accel_mean"): (0.051, 0.25), ("stop", "polynomial", "accel_mean"): (0.052, 0.07),
    ("stop", "neucf", "jerk_mean"): (0.173, 2.55), ("stop", "polynomial", "jerk_mean"): (0.009, 0.18),
    ("switch_1", "neucf", "second_derivative_variance"): (5.10e-9, None),
    ("switch_1", "polynomial", "second_derivative_variance"): (1.59e-8, None),
    ("switch_2", "neucf", "second_derivative_variance"): (4.85e-9, None),
    ("switch_2", "polynomial", "second_derivative_variance"): (3.66e-8, None),
    ("switch_1", "neucf", "fractal_slope_table"): (-0.668, None),
    ("switch_1", "polynomial", "fractal_slope_table"): (-0.744, None),
    ("switch_2", "neucf", "fractal_slope_table"): (-0.767, None),
    ("switch_2", "polynomial", "fractal_slope_table"): (-0.784, None),
    ("switch_1", "neucf", "accel_mean"): (0.01, 0.20), ("switch_1", "polynomial", "accel_mean"): (0.02, 0.09),
    ("switch_2", "neucf", "accel_mean"): (0.01, 0.22), ("switch_2", "polynomial", "accel_mean"): (0.02, 0.18),
    ("switch_1", "neucf", "jerk_mean"): (0.11, 1.62), ("switch_1", "polynomial", "jerk_mean"): (0.01, 0.20),
    ("switch_2", "neucf", "jerk_mean"): (0.15, 1.92), ("switch_2", "polynomial", "jerk_mean"): (0.01, 0.39),
}


@dataclass(frozen=True)
class Cell:
    mean: float
    sd: float
    n: int
    paper: Optional[tuple[float, Optional[float]]] = None

    def text(self, fmt: str, with_paper: bool = False) -> str:
        if self.n == 0:
            s = "n/a"
        else:
            s = f"{self.mean:{fmt}} ± {self.sd:{fmt}}" if math.isfinite(self.sd) else f"{self.mean:{fmt}}"
        if with_paper and self.paper is not None:
            pm, psd = self.paper
            s += f" (paper {pm:{fmt}}" + (f" ± {psd:{fmt}})" if psd is not None else ")")
        return s


@dataclass(frozen=True)
class Row:
    spec: RowSpec
    cells: list[Cell]


@dataclass(frozen=True)
class Table:
    spec: TableSpec
    columns: list[tuple[str, str]]  # (scenario, controller)
    rows: list[Row]
    n_trials: list[int] = field(default_factory=list)


def _value(rec: Mapping[str, Any], key: str) -> float:
    if key in ("error_x_cm", "error_y_cm") and key not in rec:
        tgt, fin = rec.get("target_cm"), rec.get("final_cm")
        if tgt is None or fin is None:
            return float("nan")
        i = 0 if key == "error_x_cm" else 1
        return abs(float(fin[i]) - float(tgt[i]))
    v = rec.get(key)
    try:
        return float(v) if v is not None else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def _stats(vals: Sequence[float]) -> tuple[float, float, int]:
    a = np.asarray([v for v in vals if math.isfinite(v)], float)
    if a.size == 0:
        return float("nan"), float("nan"), 0
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0, int(a.size)


def build_tables(records: Iterable[Mapping[str, Any]], specs: Sequence[TableSpec] = TABLE_SPECS) -> list[Table]:
    """One Table per spec whose scenarios occur in the records."""
    recs = list(records)
    for i, r in enumerate(recs):
        for k in ("scenario", "controller"):
            if k not in r:
                raise ValueError(f"record {i} has no {k!r} key")
    # the paper's tables compare these two; a run whose scripted scene the camera never showed
    # (experiments/event_check.py) measured nothing the tables claim
    recs = [r for r in recs if r["controller"] in CONTROLLERS and not r.get("missed_events")]
    present = {r["scenario"] for r in recs}
    out = []
    for spec in specs:
        if not present.intersection(spec.scenarios):
            continue
        cols = [(s, c) for s in spec.scenarios for c in CONTROLLERS]
        groups = {col: [r for r in recs if (r["scenario"], r["controller"]) == col] for col in cols}
        rows = []
        for rs in spec.rows:
            cells = []
            for col in cols:
                g = groups[col]
                mean, sd, n = _stats([_value(r, rs.key) for r in g])
                if rs.sd_key is not None:  # pooled within-trajectory sd
                    sd = _stats([_value(r, rs.sd_key) for r in g])[0]
                cells.append(Cell(mean, sd, n, PAPER_VALUES.get((col[0], col[1], rs.paper_key or rs.key))))
            rows.append(Row(rs, cells))
        out.append(Table(spec, cols, rows, [len(groups[c]) for c in cols]))
    return out


def to_markdown(table: Table, with_paper: bool = False) -> str:
    head = "| Scenario | " + " | ".join(s for s, _ in table.columns) + " |"
    ctrl = "| Controller | " + " | ".join(CONTROLLER_LABEL[c] for _, c in table.columns) + " |"
    sep = "|---|" + "---|" * len(table.columns)
    lines = [f"**{table.spec.title}**", "", head, sep, ctrl]
    for row in table.rows:
        label = f"{row.spec.label} (ours)" if row.spec.ours else row.spec.label
        lines.append(f"| {label} | " + " | ".join(c.text(row.spec.fmt, with_paper) for c in row.cells) + " |")
    lines.append("| Trials (n) | " + " | ".join(str(n) for n in table.n_trials) + " |")
    lines += ["", "Cells: mean ± sd over trials. Rows marked (ours) are our own measures, beside the paper's. "
              + table.spec.notes]
    return "\n".join(lines) + "\n"


def _long_rows(tables: Sequence[Table]) -> list[dict[str, Any]]:
    out = []
    for t in tables:
        for row in t.rows:
            for (scen, ctrl), c in zip(t.columns, row.cells):
                out.append({"table": t.spec.name, "scenario": scen, "controller": ctrl, "metric": row.spec.key,
                            "label": row.spec.label, "mean": c.mean, "sd": c.sd, "n": c.n,
                            "paper_mean": c.paper[0] if c.paper else None,
                            "paper_sd": c.paper[1] if c.paper else None})
    return out


def to_csv(tables: Sequence[Table]) -> str:
    buf = io.StringIO()
    rows = _long_rows(tables)
    w = csv.DictWriter(buf, fieldnames=["table", "scenario", "controller", "metric", "label", "mean", "sd", "n",
                                        "paper_mean", "paper_sd"], lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def to_json(tables: Sequence[Table]) -> str:
    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return json.dumps([{k: clean(v) for k, v in r.items()} for r in _long_rows(tables)], indent=1)


def left_out_note(records: Sequence[Mapping[str, Any]]) -> str:
    """A line saying which runs the tables leave out, and why ('' when none)."""
    out = [r for r in records if r.get("missed_events")]
    if not out:
        return ""
    runs = ", ".join(f"{r['scenario']}/{r.get('setup')} r{r.get('repeat')} {r['controller']}" for r in out)
    return (f"Left out of the tables: {len(out)} run(s) whose scripted beacon events the camera did not "
            f"show ({runs}); see missed_events in results.json.\n\n")


def write_tables(records: Iterable[Mapping[str, Any]], out_dir: str | Path, with_paper: bool = True) -> list[Path]:
    """Write tables.md, tables.csv and tables.json into out_dir; return their paths."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    records = list(records)
    tables = build_tables(records)
    md = left_out_note(records) + "\n".join(to_markdown(t, with_paper) for t in tables)
    paths = [d / "tables.md", d / "tables.csv", d / "tables.json"]
    paths[0].write_text(md, encoding="utf-8")
    paths[1].write_text(to_csv(tables), encoding="utf-8")
    paths[2].write_text(to_json(tables), encoding="utf-8")
    return paths
