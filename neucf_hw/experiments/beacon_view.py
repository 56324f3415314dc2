"""What the controllers see of the camera's beacon states, with the arm's occlusion handled."""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

from ..beacons import BeaconState, Visibility

STALE_S = 0.25
OCCLUSION_CM = 8.0  # half the arm's silhouette width plus a ball radius plus margin


class BeaconView:
    """What the controllers see of the camera's beacon states, with the arm's occlusion handled.

    From above, the arm hides the beacons under it (all of the ball the tool is reaching, and any
    under the arm's silhouette). A hidden beacon is not "gone", and a partly hidden one is seen
    off-centre, away from the arm. So: a beacon within ``occlusion_cm`` of the base-to-tool
    segment keeps the position it had when last clear of the arm, and stays present until the
    tracker declares it disappeared (3 s), and longer while the arm stays over it; a beacon clear of the arm that the camera has not seen
    for ``stale_s`` is treated as removed at once (a removed target would otherwise attract the
    arm for 3 s).
    """

    def __init__(self, stale_s: float = STALE_S, occlusion_cm: float = OCCLUSION_CM) -> None:
        self.stale_s = stale_s
        self.occlusion_cm = occlusion_cm
        self._clear_pos: dict[int, tuple[float, float]] = {}
        self._dropped: dict[int, float] = {}  # id -> last_seen when it was dropped as removed

    def __call__(self, states: Sequence[BeaconState], now: float, arm_segment_cm) -> list[BeaconState]:
        out = []
        for b in states:
            if b.id in self._dropped:
                if b.last_seen <= self._dropped[b.id]:
                    continue  # removed; the arm coming over its old place does not bring it back
                del self._dropped[b.id]  # seen again
            fresh = now - b.last_seen <= self.stale_s
            held = self._clear_pos.get(b.id)
            hidden = distance_to_segment(held or b.table_cm, *arm_segment_cm) <= self.occlusion_cm
            if not hidden:
                self._clear_pos[b.id] = b.table_cm
                if fresh and b.visibility is not Visibility.DISAPPEARED:
                    out.append(b)
                else:
                    self._dropped[b.id] = b.last_seen
                continue
            if b.visibility is Visibility.DISAPPEARED:  # under the arm: hidden, not gone
                b = replace(b, visibility=Visibility.STATIONARY)
            out.append(b if held is None else replace(b, table_cm=held))
        return out


def distance_to_segment(p, a, b) -> float:
    """Distance (cm) of the point p from the segment a-b, all (x, y). Plain floats: it runs for
    every beacon at every control step, where numpy's per-call cost on 2-vectors is most of it."""
    (px, py), (ax, ay), (bx, by) = p, a, b
    abx, aby = float(bx) - ax, float(by) - ay
    denom = abx * abx + aby * aby
    s = 0.0 if denom == 0 else min(max(((px - ax) * abx + (py - ay) * aby) / denom, 0.0), 1.0)
    return math.hypot(px - (ax + s * abx), py - (ay + s * aby))
