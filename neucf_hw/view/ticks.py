"""The messages the live page receives, built from the hub for one open view (no sockets here).

One ``tick`` message carries only what changed since the last one: the run's status, the trial
being played, the newest control step (phase, speed, tool, target, the beacons the controller
saw, the fields), the tool's path and the reach field's history since the previous tick (both
read from the trial's own records, so nothing is lost when ticks are dropped), cue marks, and
the finished runs' metrics.
"""
from __future__ import annotations

import base64
import bisect
import time
from typing import Any, Optional

import numpy as np

from .hub import HubReader
from .observer import RECORDS, RUN, STEP, TRIAL, RunStatus, StepSample, TrialContext

HISTORY_MAX_COLUMNS = 1600  # the recent history image: 40 s of 25 ms control steps
PATH_MAX_POINTS = 20000


def _r(v: Any, digits: int = 3) -> Any:
    if v is None:
        return None
    if isinstance(v, np.ndarray):
        return np.round(v.astype(float), digits).tolist()
    if isinstance(v, (tuple, list)):
        return [_r(x, digits) for x in v]
    return round(float(v), digits)


def run_json(run: RunStatus) -> dict:
    return {"state": run.state, "message": run.message, "trials_total": run.trials_total, "rest": run.rest,
            **run.extra}


def trial_json(trial: TrialContext) -> dict:
    return {"serial": trial.serial, "scenario": trial.scenario, "setup": trial.setup, "repeat": trial.repeat,
            "controller": trial.controller, "probe": trial.probe,
            "fields": getattr(trial.controller_obj, "fields", None) is not None}


def beacons_json(beacons) -> list[dict]:
    return [{"id": b.id, "kind": b.kind.value, "state": b.visibility.value, "x": _r(b.table_cm[0], 2),
             "y": _r(b.table_cm[1], 2)} for b in beacons]


def fields_json(ctrl: Any, out: Any) -> dict:
    """The reach planning field's output f(u) and, for NeuCF, its other elements (181 neurons each)."""
    d: dict[str, Any] = {}
    if getattr(out, "activity", None) is not None:
        d["reach"] = _r(out.activity)
        d["nu"] = _r(out.desirability)
    fields = getattr(ctrl, "fields", None)
    if fields is not None:
        d.update(spatial=_r(fields.spatial.output), outcome=_r(fields.outcome.output),
                 cost=_r(fields.cost.output), pause=_r(fields.pause_level))
    return d


def state_json(step: StepSample, traj: Any) -> dict:
    n = min(len(traj.x), len(traj.y), len(traj.vx), len(traj.vy), len(traj.cmd_vx), len(traj.cmd_vy))
    out = step.output
    d = {"t": _r(step.t), "phase": step.phase, "target": _r(out.target_cm, 2), "target_id": out.target_id,
         "beacons": beacons_json(step.beacons)}
    if n:
        i = n - 1
        vel = (traj.vx[i], traj.vy[i])
        d.update(pos=_r((traj.x[i], traj.y[i]), 2), vel=_r(vel, 2), speed=_r(float(np.hypot(*vel)), 2),
                 cmd=_r((traj.cmd_vx[i], traj.cmd_vy[i]), 2))
    return d


def history_columns(activity: list, start: int, stop: int) -> str:
    """Columns start..stop of the field history as base64 bytes, 181 per column, f(u) * 255."""
    cols = np.stack(activity[start:stop], axis=0) if stop > start else np.zeros((0, 0))
    return base64.b64encode(np.clip(np.rint(cols * 255.0), 0, 255).astype(np.uint8).tobytes()).decode()


class TickBuilder:
    def __init__(self, reader: HubReader) -> None:
        self.reader = reader
        self.trial: Optional[TrialContext] = None
        self.run: Optional[RunStatus] = None
        self._path_i = 0
        self._hist_i = 0
        self._events_n = -1

    def tick(self) -> dict:
        msg: dict[str, Any] = {"type": "tick"}
        run = self.reader.changed(RUN)
        if run is not None:
            self.run = run
            msg["run"] = run_json(run)
        if self.run is not None:
            msg["elapsed_s"] = round(time.monotonic() - self.run.wall_start, 2)
        trial = self.reader.changed(TRIAL)
        if trial is not None:
            self.trial, self._path_i, self._hist_i, self._events_n = trial, 0, 0, -1
            msg["trial"] = trial_json(trial)
        if self.trial is not None:
            self._trial_parts(msg, self.trial)
        records = self.reader.changed(RECORDS)
        if records is not None:
            msg["records"] = list(records)
        return msg

    def _trial_parts(self, msg: dict, trial: TrialContext) -> None:
        traj = trial.trajectory
        msg["trial_elapsed_s"] = round(time.monotonic() - trial.wall_start, 2)
        step = self.reader.changed(STEP)
        if step is not None:
            msg["state"] = state_json(step, traj)
            msg["fields"] = fields_json(trial.controller_obj, step.output)
        n = min(len(traj.x), len(traj.y))
        if n > self._path_i:
            start = max(self._path_i, n - PATH_MAX_POINTS)
            msg["path"] = {"from": start, "x": _r(traj.x[start:n], 2), "y": _r(traj.y[start:n], 2)}
            self._path_i = n
        m = len(traj.activity)
        if m > self._hist_i:
            start = max(self._hist_i, m - HISTORY_MAX_COLUMNS)
            msg["history"] = {"from": start, "count": m - start, "data": history_columns(traj.activity, start, m)}
            self._hist_i = m
        self._events(msg, trial)

    def _events(self, msg: dict, trial: TrialContext) -> None:
        """Cue marks of the controller's recorder, as (history column, name)."""
        history = getattr(trial.controller_obj, "history", None)
        events = list(getattr(history, "events", ()))
        if len(events) == self._events_n:
            return
        self._events_n = len(events)
        times = list(trial.trajectory.t)
        msg["events"] = [[bisect.bisect_left(times, t - 1e-9), name, _r(t)] for t, name in events]
