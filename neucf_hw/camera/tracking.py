"""Beacon tracking: per-frame detections -> BeaconStates with stable identities.

Rules (the paper's "Beacon State Description", made precise):
* Association: per colour, detections are matched to tracks by minimum total distance in W
  (Hungarian assignment) with a gate of ``gate_cm``; tracks still present are preferred over
  disappeared ones. An unmatched detection starts a new track (new id).
* Disappeared: a track not detected for ``disappear_after_s`` (3 s) since ``last_seen`` becomes
  DISAPPEARED; until then it keeps its last visibility and position. A disappeared track that is
  detected again within the gate of its last position gets its old id back (visibility
  STATIONARY); it is forgotten ``forget_after_s`` after it disappeared.
* Moving: a track becomes MOVING when its position differs from its anchor (where it last came
  to rest) by more than ``moving_fraction`` (5 %) of the table width in x or of the table height
  in y. It returns to STATIONARY, with a new anchor, once it has stayed within
  ``rest_tolerance_cm`` for ``settle_s``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..beacons import BeaconKind, BeaconState, Visibility
from .detect import Detection
from ..geometry import TABLE_SIZE_CM


@dataclass(frozen=True)
class TrackerConfig:
    disappear_after_s: float = 3.0
    moving_fraction: float = 0.05
    settle_s: float = 0.5
    rest_tolerance_cm: float = 0.6
    gate_cm: float = 8.0
    forget_after_s: float = 60.0

    def __post_init__(self) -> None:
        for name in ("disappear_after_s", "moving_fraction", "gate_cm", "forget_after_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.settle_s < 0 or self.rest_tolerance_cm < 0:
            raise ValueError("settle_s and rest_tolerance_cm must be >= 0")


@dataclass
class _Track:
    id: int
    kind: BeaconKind
    pixel: tuple[float, float]
    table: np.ndarray
    last_seen: float
    visibility: Visibility
    anchor: np.ndarray
    rest_pos: np.ndarray
    rest_since: float
    disappeared_at: float | None = None

    def state(self) -> BeaconState:
        return BeaconState(id=self.id, kind=self.kind, visibility=self.visibility, pixel=self.pixel,
                           table_cm=(float(self.table[0]), float(self.table[1])), last_seen=self.last_seen)


class BeaconTracker:
    def __init__(self, table_size_cm: Sequence[float] = TABLE_SIZE_CM,
                 config: TrackerConfig = TrackerConfig()) -> None:
        if not (table_size_cm[0] > 0 and table_size_cm[1] > 0):
            raise ValueError(f"table size must be positive, got {table_size_cm}")
        self.config = config
        self.table_size_cm = (float(table_size_cm[0]), float(table_size_cm[1]))
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._t: float | None = None

    def reset(self) -> None:
        self._tracks.clear()
        self._next_id = 1
        self._t = None

    def states(self) -> list[BeaconState]:
        return [tr.state() for tr in sorted(self._tracks, key=lambda tr: tr.id)]

    def update(self, detections: Sequence[Detection], t: float) -> list[BeaconState]:
        """Fold one frame's detections (taken at time t, seconds) into the tracks."""
        if self._t is not None and t < self._t:
            raise ValueError(f"time went backwards: {t} < {self._t}")
        self._t = t
        cfg = self.config
        matched: set[int] = set()
        for kind in {d.kind for d in detections} | {tr.kind for tr in self._tracks}:
            dets = [d for d in detections if d.kind == kind]
            tracks = [tr for tr in self._tracks if tr.kind == kind]
            pairs: list[tuple[int, int]] = []
            if dets and tracks:
                P = np.array([d.table_cm for d in dets])
                T = np.array([tr.table for tr in tracks])
                dist = np.linalg.norm(P[:, None, :] - T[None, :, :], axis=2)
                penalty = np.array([cfg.gate_cm if tr.visibility is Visibility.DISAPPEARED else 0.0
                                    for tr in tracks])
                cost = np.where(dist <= cfg.gate_cm, dist + penalty[None, :], 1e6)
                rows, cols = linear_sum_assignment(cost)
                pairs = [(r, c) for r, c in zip(rows, cols) if dist[r, c] <= cfg.gate_cm]
            used = set()
            for r, c in pairs:
                self._observe(tracks[c], dets[r], t)
                matched.add(id(tracks[c]))
                used.add(r)
            for r, d in enumerate(dets):
                if r not in used:
                    tr = self._new_track(d, t)
                    matched.add(id(tr))
        for tr in self._tracks:
            if id(tr) in matched:
                continue
            if tr.visibility is not Visibility.DISAPPEARED and t - tr.last_seen >= cfg.disappear_after_s:
                tr.visibility = Visibility.DISAPPEARED
                tr.disappeared_at = t
        self._tracks = [tr for tr in self._tracks
                        if tr.disappeared_at is None or t - tr.disappeared_at < cfg.forget_after_s]
        return self.states()

    def _new_track(self, d: Detection, t: float) -> _Track:
        p = np.array(d.table_cm, float)
        tr = _Track(id=self._next_id, kind=d.kind, pixel=d.pixel, table=p, last_seen=t,
                    visibility=Visibility.STATIONARY, anchor=p.copy(), rest_pos=p.copy(), rest_since=t)
        self._next_id += 1
        self._tracks.append(tr)
        return tr

    def _observe(self, tr: _Track, d: Detection, t: float) -> None:
        cfg = self.config
        p = np.array(d.table_cm, float)
        tr.pixel, tr.table, tr.last_seen = d.pixel, p, t
        if tr.visibility is Visibility.DISAPPEARED:  # reappeared
            tr.visibility, tr.disappeared_at = Visibility.STATIONARY, None
            tr.anchor, tr.rest_pos, tr.rest_since = p.copy(), p.copy(), t
            return
        if np.linalg.norm(p - tr.rest_pos) > cfg.rest_tolerance_cm:
            tr.rest_pos, tr.rest_since = p.copy(), t
        w, h = self.table_size_cm
        off = np.abs(p - tr.anchor)
        if tr.visibility is Visibility.STATIONARY:
            if off[0] > cfg.moving_fraction * w or off[1] > cfg.moving_fraction * h:
                tr.visibility = Visibility.MOVING
        elif t - tr.rest_since >= cfg.settle_s:
            tr.visibility, tr.anchor = Visibility.STATIONARY, p.copy()
