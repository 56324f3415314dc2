"""Tables (Markdown, CSV, JSON) and PNG plots of a finished experiment run."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from . import plots
from .tables import build_tables, left_out_note, to_markdown, write_tables

log = logging.getLogger(__name__)


PLOT_CHOICES = ("examples", "all", "none")


def write_report(records: Sequence[dict], results: Sequence, out_dir: Path, plots: str = "examples") -> list[Path]:
    """Tables, and plots: ``examples`` (the first setup and repeat of each scenario), ``all`` (every
    setup and repeat) or ``none``."""
    if plots not in PLOT_CHOICES:
        raise ValueError(f"plots must be one of {PLOT_CHOICES}, got {plots!r}")
    written = list(write_tables(records, out_dir, with_paper=True))
    if plots == "none":
        return written
    plot_dir = out_dir / "plots"
    plot_dir.mkdir(exist_ok=True)
    by_key = {}
    for r in results:
        by_key.setdefault((r.scenario, r.setup, r.repeat), {})[r.controller] = r
    done_scenarios = set()
    for (scenario, setup, repeat), pair in sorted(by_key.items()):
        if plots == "examples" and scenario in done_scenarios:
            continue  # one example trial per scenario (the first setup, first repeat)
        done_scenarios.add(scenario)
        written.extend(_plot_cell(scenario, setup, repeat, pair, plot_dir))
    return written


def _plot_cell(scenario: str, setup: str, repeat: int, pair: dict, plot_dir: Path) -> list[Path]:
    """x(t)/y(t), top-down paths and, for each controller with a field, its activity, of one cell."""
    stem = f"{scenario}_{setup}_r{repeat}"
    written: list[Path] = []
    try:
        trajs = {name: (r.trajectory.t, r.trajectory.x, r.trajectory.y) for name, r in pair.items()}
        # cues come after each controller's own movement onset, so each has its own times
        markers = {f"cue {i + 1} ({name})": t for name, r in pair.items() for i, t in enumerate(r.cue_times)}
        written.append(plots.plot_xy_time(trajs, plot_dir / f"{stem}_xy_t.png", title=stem, markers=markers))
        paths = {name: (r.trajectory.x, r.trajectory.y) for name, r in pair.items()}
        written.append(plots.plot_paths_topdown(paths, plot_dir / f"{stem}_paths.png",
                                                beacons=_beacons_for_plot(pair), title=stem))
        fields = {name: r for name, r in pair.items() if r.trajectory.activity}
        for name, r in fields.items():  # one such controller keeps the plain name
            written.extend(_plot_activity(scenario, stem if len(fields) == 1 else f"{stem}_{name}", r, plot_dir))
    except Exception:
        log.exception("plotting %s failed", stem)
    return written


def _plot_activity(scenario: str, stem: str, r, plot_dir: Path) -> list[Path]:
    """The reach planning field's activity as an image and a surface, with the trial's events."""
    act = np.stack(r.trajectory.activity, axis=1)
    m = {"target onset": r.target_onset_s}
    if r.movement_onset_s is not None:
        m["movement onset"] = r.movement_onset_s
    label = "stop cue" if scenario == "stop" else "switch cue"
    for i, t in enumerate(r.cue_times):
        m[label if i == 0 else f"{label} {i + 1}"] = t
    title = f"{stem} reach planning field"
    return [plots.plot_activity(act, r.trajectory.t, plot_dir / f"{stem}_activity.png", markers=m, title=title),
            plots.plot_activity(act, r.trajectory.t, plot_dir / f"{stem}_activity_surface.png", markers=m,
                                surface=True, title=title)]


def _beacons_for_plot(pair) -> list:
    """Every placed beacon; those a cue removed are labelled so (per controller they may differ
    in switch_2, where the removed one is whichever that controller chose)."""
    removed = set()
    for r in pair.values():
        removed.update(r.removed_ids)
    out = []
    for kind, pos, label in next(iter(pair.values())).placed:
        bid = int(label.lstrip("#"))
        out.append((kind, pos, f"{label} removed" if bid in removed else label))
    return out


def tables_markdown(records: Sequence[dict]) -> str:
    return left_out_note(records) + "\n\n".join(to_markdown(t, with_paper=True) for t in build_tables(records))
