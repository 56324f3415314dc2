"""A trial's trajectory and result, its JSON record, and the output folder they are kept in.

Results are written as they come: each finished run's trajectory file and the whole
``results.json`` are replaced atomically (temporary file, then rename), so an interrupted set
keeps every completed run and never leaves a half-written file.
"""
from __future__ import annotations

import csv
import io
import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ..datafile import write_atomic


@dataclass
class Trajectory:
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    vx: list[float] = field(default_factory=list)
    vy: list[float] = field(default_factory=list)
    cmd_vx: list[float] = field(default_factory=list)
    cmd_vy: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    target_x: list[float] = field(default_factory=list)  # the controller's selected target as it
    target_y: list[float] = field(default_factory=list)  # sees it (nan: none)
    activity: list[np.ndarray] = field(default_factory=list)

    def add(self, t, pos, vel, cmd, phase, activity=None, target=None) -> None:
        self.t.append(t)
        self.x.append(pos[0])
        self.y.append(pos[1])
        self.vx.append(vel[0])
        self.vy.append(vel[1])
        self.cmd_vx.append(cmd[0])
        self.cmd_vy.append(cmd[1])
        self.phase.append(phase)
        self.target_x.append(math.nan if target is None else target[0])
        self.target_y.append(math.nan if target is None else target[1])
        if activity is not None:
            self.activity.append(np.asarray(activity, dtype=np.float32))

    def write_csv(self, path: Path) -> None:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["t_s", "x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "cmd_vx_cm_s", "cmd_vy_cm_s", "phase",
                    "target_x_cm", "target_y_cm"])
        for row in zip(self.t, self.x, self.y, self.vx, self.vy, self.cmd_vx, self.cmd_vy, self.phase,
                       self.target_x, self.target_y):
            w.writerow([f"{row[0]:.4f}", *(f"{v:.4f}" for v in row[1:7]), row[7],
                        *("" if math.isnan(v) else f"{v:.4f}" for v in row[8:])])
        write_atomic(path, buf.getvalue())


@dataclass
class TrialResult:
    scenario: str
    setup: str
    repeat: int
    controller: str
    trajectory: Trajectory
    target_cm: Optional[tuple[float, float]]
    stopped: bool
    movement_onset_s: Optional[float]
    movement_end_s: Optional[float]
    cue_times: list[float]
    target_onset_s: float
    reached_id: Optional[int]
    wall_s: float
    placed: list = field(default_factory=list)  # (kind, (x, y), label) of every placed beacon
    removed_ids: list = field(default_factory=list)
    missed_events: list = field(default_factory=list)  # scripted events the camera never showed (event_check)

    @property
    def operating_time_s(self) -> Optional[float]:
        if self.movement_onset_s is None or self.movement_end_s is None:
            return None
        return self.movement_end_s - self.movement_onset_s


def record_of(result: TrialResult, trajectory_file: str) -> dict:
    tr = result.trajectory
    rec = {"scenario": result.scenario, "setup": result.setup, "repeat": result.repeat,
           "controller": result.controller,
           "target_cm": list(result.target_cm) if result.target_cm is not None else None}
    from .metrics import compute_record_metrics  # here: a worker that only runs trials never loads scipy.signal

    metrics = compute_record_metrics(tr.t, tr.x, tr.y, result.target_cm)
    rec.update(metrics)
    rec["error_norm_cm"] = metrics.get("error_cm")
    rec["error_cm"] = [metrics.get("error_x_cm"), metrics.get("error_y_cm")]
    speeds = np.hypot(tr.vx, tr.vy) if tr.t else np.zeros(1)
    rec["peak_speed_cm_s"] = float(np.max(speeds))
    rec["peak_command_cm_s"] = float(np.max(np.hypot(tr.cmd_vx, tr.cmd_vy))) if tr.t else 0.0
    rec["stopped"] = bool(result.stopped)
    rec["reached_id"] = result.reached_id
    rec["removed_ids"] = result.removed_ids
    rec["switched"] = bool(result.removed_ids) and result.reached_id is not None \
        and result.reached_id not in result.removed_ids
    rec["movement_onset_s"] = result.movement_onset_s
    rec["operating_time_s"] = result.operating_time_s
    rec["cue_times_s"] = result.cue_times
    rec["wall_s"] = result.wall_s
    rec["missed_events"] = list(result.missed_events)  # non-empty: left out of the tables
    rec["trajectory"] = trajectory_file
    return _jsonable(rec)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return None if not math.isfinite(v) else v
    if isinstance(value, np.integer):
        return int(value)
    return value


class OutputFolderError(ValueError):
    """The output folder cannot take this set (bad input: exit 2)."""


SET_FILES = ("results.json", "tables.md", "tables.csv", "tables.json", "neucf.log")


def holds_a_set(out: Path) -> bool:
    return (out / "results.json").exists() or any((out / "trajectories").glob("*.csv"))


ASIDE = ".replaced-set"  # the set --force replaces, kept here until the new set keeps its first run


def _set_files(out: Path) -> list[Path]:
    """The files of the set in ``out``, relative to it."""
    files = [Path(name) for name in SET_FILES if (out / name).is_file()]
    for sub, pattern in (("trajectories", "*.csv"), ("plots", "*.png")):
        files += [f.relative_to(out) for f in sorted((out / sub).glob(pattern))]
    return files


def _move_files(src: Path, dst: Path, files: list[Path]) -> None:
    for rel in files:
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).replace(dst / rel)


def set_aside(out: Path) -> None:
    """Move the set in ``out`` into ``out/.replaced-set``: it comes back if the new set keeps no run."""
    _move_files(out, out / ASIDE, _set_files(out))


def restore_set_aside(out: Path) -> bool:
    """Put a replaced set back (the set that replaced it kept no run); True if there was one."""
    aside = out / ASIDE
    if not aside.is_dir():
        return False
    for rel in _set_files(out):  # what the failed start wrote (its log) gives way to the old set's
        (out / rel).unlink()
    _move_files(aside, out, _set_files(aside))
    shutil.rmtree(aside, ignore_errors=True)
    return True


def drop_set_aside(out: Path) -> None:
    """The new set kept a run: the set it replaces goes for good."""
    shutil.rmtree(out / ASIDE, ignore_errors=True)


def prepare_out_dir(out: Path, force: bool = False) -> Path:
    """Make ``out`` ready for a new set: refused when it is a file, when a parent is a file, or when
    it holds another set (unless ``force``: that set is set aside, and removed only once the new
    set keeps a run; a start that fails before brings it back)."""
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"output folder {out} is a file")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputFolderError(f"output folder {out}: {parent} is a file, not a folder")
            break
    if not holds_a_set(out):
        restore_set_aside(out)  # a replacement that was killed before it kept a run
    if holds_a_set(out):
        if not force:
            raise OutputFolderError(f"output folder {out} holds another experiment set (results.json); "
                                    f"choose another --out, or add --force to replace it")
        set_aside(out)
    make_out_dir(out)
    return out


def make_out_dir(out: Path) -> None:
    """``out`` with its trajectories folder; a folder that cannot be made is bad input (exit 2)."""
    try:
        (out / "trajectories").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputFolderError(f"cannot make output folder {out}: {exc.strerror or exc}") from None


def fresh_out_dir(base: Path, stamp: str) -> Path:
    """A new sub-folder of ``base`` named by ``stamp`` (with -2, -3... if taken)."""
    candidate, n = base / stamp, 1
    while candidate.exists():
        n += 1
        candidate = base / f"{stamp}-{n}"
    return candidate


class ResultsStore:
    """The output folder of one set, written as runs finish (see the module docstring)."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.traj_dir = out_dir / "trajectories"
        self.traj_dir.mkdir(parents=True, exist_ok=True)
        self.records: list[dict] = []
        self.results: list = []

    def add(self, result: "TrialResult") -> dict:
        name = f"{result.scenario}_{result.setup}_r{result.repeat}_{result.controller}.csv"
        result.trajectory.write_csv(self.traj_dir / name)
        rec = record_of(result, f"trajectories/{name}")
        self.records.append(rec)
        self.results.append(result)
        write_atomic(self.out_dir / "results.json", json.dumps(self.records, indent=2))
        if len(self.records) == 1:
            drop_set_aside(self.out_dir)
        return rec

    def finish(self, plots: str = "examples") -> None:
        """Tables and plots of what was kept (also after an interruption)."""
        from .report import write_report

        write_report(self.records, self.results, self.out_dir, plots=plots)
