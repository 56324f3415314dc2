"""Tables (Markdown, CSV, JSON) and PNG plots of a finished experiment run."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from . import plots
from .tables import build_tables, to_markdown, write_tables

log = logging.getLogger(__name__)


def write_report(records: Sequence[dict], results: Sequence, out_dir: Path) -> list[Path]:
    written = list(write_tables(records, out_dir, with_paper=True))
    plot_dir = out_dir / "plots"
    plot_dir.mkdir(exist_ok=True)
    by_key = {}
    for r in results:
        by_key.setdefault((r.scenario, r.setup, r.repeat), {})[r.controller] = r
    done_scenarios = set()
    for (scenario, setup, repeat), pair in sorted(by_key.items()):
        if scenario in done_scenarios:
            continue  # one example trial per scenario (the first setup, first repeat)
        done_scenarios.add(scenario)
        stem = f"{scenario}_{setup}_r{repeat}"
        trajs = {name: (r.trajectory.t, r.trajectory.x, r.trajectory.y) for name, r in pair.items()}
        # cues come after each controller's own movement onset, so each has its own times
        markers = {f"cue {i + 1} ({name})": t for name, r in pair.items() for i, t in enumerate(r.cue_times)}
        cues = pair["neucf"].cue_times if "neucf" in pair else next(iter(pair.values())).cue_times
        try:
            written.append(plots.plot_xy_time(trajs, plot_dir / f"{stem}_xy_t.png", title=stem, markers=markers))
            paths = {name: (r.trajectory.x, r.trajectory.y) for name, r in pair.items()}
            beacons = _beacons_for_plot(pair)
            written.append(plots.plot_paths_topdown(paths, plot_dir / f"{stem}_paths.png", beacons=beacons, title=stem))
            neucf = pair.get("neucf")
            if neucf is not None and neucf.trajectory.activity:
                act = np.stack(neucf.trajectory.activity, axis=1)
                m = {"target onset": neucf.target_onset_s}
                if neucf.movement_onset_s is not None:
                    m["movement onset"] = neucf.movement_onset_s
                label = "stop cue" if scenario == "stop" else "switch cue"
                for i, t in enumerate(cues):
                    m[label if i == 0 else f"{label} {i + 1}"] = t
                written.append(plots.plot_activity(act, neucf.trajectory.t, plot_dir / f"{stem}_activity.png",
                                                   markers=m, title=f"{stem} reach planning field"))
                written.append(plots.plot_activity(act, neucf.trajectory.t, plot_dir / f"{stem}_activity_surface.png",
                                                   markers=m, surface=True, title=f"{stem} reach planning field"))
        except Exception:
            log.exception("plotting %s failed", stem)
    return written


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
    return "\n\n".join(to_markdown(t, with_paper=True) for t in build_tables(records))
