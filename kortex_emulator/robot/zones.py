"""Protection zones: Kortex's zone shapes, and where a motion must brake to keep the tool out.

A zone is a convex solid in the base frame: a rectangular prism (dimensions x, y, z), a cylinder
(radius, height; its axis is the zone's z axis) or a sphere (radius), centred on its origin and
turned by its rotation matrix (columns: the zone's axes in the base frame). The tool position
(the tool frame's origin, as Kortex reports it) may not enter an enabled zone:

- an online motion (twist, joint speeds) brakes when the straight line along its velocity would
  enter a zone within its stopping distance (plus a margin), so the tool stops just before the
  boundary; moving along or away from a zone is free;
- a planned motion (reach, waypoints) is checked when it starts: it runs as planned up to the
  step where it must brake to stop before its first entry into a zone, then brakes;
- a motion that starts with the tool already inside a zone is not held back by that zone.

Either way the motion ends with ACTION_ABORT (see ``ABORT_SUB_CODE``) and the zone is reported
REACHED. Low-level servoing is not guarded (the arm's high-level controller does not run).
Pure geometry: no robot, no sockets; the arm asks the ``ZoneGuard`` (see :mod:`.braking`).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

SHAPE_DIMENSIONS = {"RECTANGULAR_PRISM": 3, "CYLINDER": 2, "SPHERE": 1}
#: The abort details of a motion stopped at a zone (the real arm's choice is not published; the
#: zone takes that space out of the workspace), with trajectory_info ENTERING_PROTECTION_ZONE.
ABORT_SUB_CODE = "CONTROL_OUTSIDE_WORKSPACE"
TRAJECTORY_INFO = "ENTERING_PROTECTION_ZONE"
BRAKE_MARGIN_M = 0.0005  # planned stopping point this far before the boundary


class ZoneError(ValueError):
    """A zone that cannot exist; ``sub_code`` is the Kortex SubErrorCodes name."""

    def __init__(self, sub_code: str, message: str) -> None:
        super().__init__(message)
        self.sub_code, self.message = sub_code, message


def _interval(p: float, u: float, half: float) -> tuple[float, float]:
    """Ray parameters t for which |p + t u| <= half (one axis of a slab)."""
    if abs(u) < 1e-12:
        return (-math.inf, math.inf) if abs(p) <= half else (math.inf, -math.inf)
    a, b = (-half - p) / u, (half - p) / u
    return (a, b) if a < b else (b, a)


def _quadratic(a: float, b: float, c: float) -> tuple[float, float]:
    """Roots of a t^2 + 2 b t + c <= 0 as an interval (empty when the ray misses)."""
    if a < 1e-12:
        return (-math.inf, math.inf) if c <= 0 else (math.inf, -math.inf)
    disc = b * b - a * c
    if disc < 0:
        return (math.inf, -math.inf)
    root = math.sqrt(disc)
    return ((-b - root) / a, (-b + root) / a)


@dataclass(frozen=True)
class Zone:
    shape: str
    origin: np.ndarray
    rotation: np.ndarray
    dimensions: tuple[float, ...]

    @classmethod
    def make(cls, shape: str, origin, rotation, dimensions) -> "Zone":
        """A validated zone (ZoneError with INVALID_PARAM for zero or negative sizes, a bad shape or rotation)."""
        if shape not in SHAPE_DIMENSIONS:
            raise ZoneError("INVALID_PARAM", f"zone shape {shape!r} is not one of {sorted(SHAPE_DIMENSIONS)}")
        dims = tuple(float(d) for d in dimensions)
        want = SHAPE_DIMENSIONS[shape]
        if len(dims) != want:
            raise ZoneError("INVALID_PARAM", f"a {shape} zone needs {want} dimension(s), got {len(dims)}")
        if not all(math.isfinite(d) and d > 0 for d in dims):
            raise ZoneError("INVALID_PARAM", f"zone dimensions {list(dims)} m must all be positive (a zone of zero "
                                             f"size cannot be entered or avoided)")
        o = np.asarray(origin, dtype=float).reshape(3)
        r = np.asarray(rotation, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(o)) or not np.allclose(r @ r.T, np.eye(3), atol=1e-3) or np.linalg.det(r) < 0:
            raise ZoneError("INVALID_PARAM", "zone origin must be finite and its orientation a rotation matrix "
                                             "(orthonormal, determinant 1)")
        return cls(shape, o, r, dims)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Boolean per point (N x 3, base frame): inside or on the boundary."""
        local = (np.asarray(points, dtype=float).reshape(-1, 3) - self.origin) @ self.rotation
        d = self.dimensions
        if self.shape == "RECTANGULAR_PRISM":
            return np.all(np.abs(local) <= np.asarray(d) / 2.0, axis=1)
        if self.shape == "SPHERE":
            return np.einsum("ij,ij->i", local, local) <= d[0] ** 2
        return (local[:, 0] ** 2 + local[:, 1] ** 2 <= d[0] ** 2) & (np.abs(local[:, 2]) <= d[1] / 2.0)

    def entry_distance(self, point, direction) -> Optional[float]:
        """How far along the unit ``direction`` from ``point`` (outside) the ray enters; None if never
        (or if ``point`` is already inside)."""
        p = (np.asarray(point, dtype=float) - self.origin) @ self.rotation
        u = np.asarray(direction, dtype=float) @ self.rotation
        d = self.dimensions
        if self.shape == "RECTANGULAR_PRISM":
            spans = [_interval(p[i], u[i], d[i] / 2.0) for i in range(3)]
        elif self.shape == "SPHERE":
            spans = [_quadratic(float(u @ u), float(p @ u), float(p @ p) - d[0] ** 2)]
        else:
            a = u[0] ** 2 + u[1] ** 2
            spans = [_quadratic(a, p[0] * u[0] + p[1] * u[1], p[0] ** 2 + p[1] ** 2 - d[0] ** 2),
                     _interval(p[2], u[2], d[1] / 2.0)]
        lo, hi = max(s[0] for s in spans), min(s[1] for s in spans)
        if lo > hi or lo < 0.0:
            return None
        return float(lo)


def stop_time(speed, accel, jerk):
    """Time to stop from ``speed`` (at zero acceleration) with acceleration and jerk limits; works
    on numbers and numpy arrays alike."""
    speed = np.abs(speed)
    return np.where(speed <= accel * accel / jerk, 2.0 * np.sqrt(speed / jerk), speed / accel + accel / jerk)


def stop_distance(speed, accel, jerk):
    """Distance to stop from ``speed``: the jerk-limited velocity profile is symmetric about its
    midpoint, so the distance is speed x stop time / 2."""
    return 0.5 * np.abs(speed) * stop_time(speed, accel, jerk)


class ZoneGuard:
    """The enabled zones the arm keeps its tool out of, and the zone events it reported."""

    def __init__(self) -> None:
        self.zones: dict[int, Zone] = {}
        self._events: list[tuple[int, str]] = []
        self._lock = threading.Lock()

    def set_zones(self, zones: dict[int, Zone]) -> None:
        self.zones = dict(zones)  # replaced, never mutated: the physics thread reads it unlocked

    def heading_into(self, position, velocity, distance: float) -> Optional[int]:
        """Id of a zone the tool would enter within ``distance`` along ``velocity``, if any."""
        v = np.asarray(velocity, dtype=float)
        speed = float(np.linalg.norm(v))
        if speed < 1e-9:
            return None
        u = v / speed
        for zone_id, zone in self.zones.items():
            hit = zone.entry_distance(position, u)
            if hit is not None and hit <= distance:
                return zone_id
        return None

    def first_entry(self, points: np.ndarray) -> Optional[tuple[int, int]]:
        """(index, zone id) of the first of ``points`` inside a zone that the first point is not in."""
        best: Optional[tuple[int, int]] = None
        for zone_id, zone in self.zones.items():
            inside = zone.inside(points)
            if inside[0]:
                continue
            hits = np.flatnonzero(inside)
            if hits.size and (best is None or hits[0] < best[0]):
                best = (int(hits[0]), zone_id)
        return best

    def report(self, zone_id: int, event: str) -> None:
        with self._lock:
            self._events.append((zone_id, event))

    def drain(self) -> list[tuple[int, str]]:
        with self._lock:
            events, self._events = self._events, []
        return events


def brake_index(points: np.ndarray, dt: float, entry: int, distance_at: Callable[[np.ndarray], np.ndarray]) -> int:
    """The last sample from which braking still stops short of ``points[entry]``: samples ``dt``
    apart along a path; ``distance_at(speeds)`` gives the stopping distance at each sample."""
    seg = np.linalg.norm(np.diff(points[:entry + 1], axis=0), axis=1)
    remaining = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])  # path length left to the entry
    speeds = np.concatenate([seg / dt, [seg[-1] / dt if seg.size else 0.0]])
    short = np.flatnonzero(remaining < distance_at(speeds) + BRAKE_MARGIN_M)
    first_short = int(short[0]) if short.size else entry
    return max(first_short - 1, 0)
