"""Joint-space plans: a reach to joint angles and lists of angular waypoints, Ruckig position
trajectories time-scaled so the tool speed stays below ``Limits.lin_v``. Waypoint lists superpose
per-segment rest-to-rest trajectories, each starting ``overlap`` seconds before the previous ends
(blending; no overlap = stop at each waypoint). Units: rad, rad/s, m, m/s, SI."""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from .kinematics import Kinematics
from .motion_types import Limits, MotionError, PlannedMotion
from .sampling import finite_differences, max_tool_speed, rest_to_rest, sample_positions

__all__ = ["plan_joint_motion", "plan_angular_waypoints"]


def plan_joint_motion(
    kin: Kinematics, lim: Limits, q0: np.ndarray, qd0: np.ndarray, qdd0: np.ndarray, q1: np.ndarray,
    speed: np.ndarray, duration: float | None = None,
) -> PlannedMotion:
    """Ruckig joint-space reach, time-scaled so the tool speed stays within ``lim.lin_v``."""
    q1 = np.asarray(q1, dtype=float)
    if np.any(q1 < lim.q_lower - 1e-9) or np.any(q1 > lim.q_upper + 1e-9):
        bad = np.nonzero((q1 < lim.q_lower - 1e-9) | (q1 > lim.q_upper + 1e-9))[0].tolist()
        raise MotionError("CONTROL_JOINT_POSITION_LIMIT", f"target joint(s) {bad} outside the joint limits")
    scale = 1.0
    a0 = np.clip(qdd0, -lim.qdd_max, lim.qdd_max)
    for _ in range(4):
        traj = rest_to_rest(
            q0, q1, np.maximum(speed * scale, 1e-6), lim.qdd_max * scale**2, lim.qddd_max * scale**3,
            v0=qd0, a0=a0, min_duration=duration,
        )
        if duration is not None and traj.duration > duration + lim.dt:
            raise MotionError(
                "CONTROL_LARGE_SPEED", f"duration {duration:.3f} s is too short for the joint limits (needs {traj.duration:.3f} s)"
            )
        q = sample_positions(traj, lim.dt)
        qd, qdd = finite_differences(q, q0, qd0, lim.dt)  # integrator-consistent (exact tracking)
        vmax = max_tool_speed(kin, q, qd, stride=5)
        if vmax <= 0.98 * lim.lin_v:
            return PlannedMotion(q, qd, qdd, False, q0, qd0)
        if duration is not None:
            raise MotionError(
                "CONTROL_LARGE_SPEED", f"duration {duration:.3f} s would move the tool at {vmax:.3f} m/s > {lim.lin_v} m/s"
            )
        scale *= 0.97 * lim.lin_v / vmax
    raise MotionError("CONTROL_LARGE_SPEED", "could not keep the tool speed within its limit")


def _overlaps_ok(check: Callable[[list[float]], bool], base: list[float]) -> list[float]:
    ov = list(base)
    for _ in range(5):
        if check(ov):
            return ov
        ov = [o * 0.5 for o in ov]
    return [0.0] * len(base)


def _superpose(trajs: list, starts: list[np.ndarray], q0: np.ndarray, ov: Sequence[float],
               dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest joint segments laid end to end, each overlapping the next by ``ov[i]`` s."""
    t, st = 0.0, []
    for i, tr in enumerate(trajs):
        st.append(t)
        t += tr.duration - (ov[i] if i < len(ov) else 0.0)
    n = max(1, math.ceil(max(s + tr.duration for s, tr in zip(st, trajs)) / dt - 1e-9))
    q = np.tile(q0, (n, 1))
    for i, (s, tr) in enumerate(zip(st, trajs)):
        q += sample_positions(tr, dt, t0=-s, n=n) - starts[i]
    qd, qdd = finite_differences(q, q0, np.zeros(6), dt)  # integrator-consistent
    return q, qd, qdd


class _Blends:
    """Superposed plans and their peak tool speeds for candidate overlaps, each computed once."""

    def __init__(self, kin: Kinematics, lim: Limits, trajs: list, starts: list[np.ndarray], q0: np.ndarray) -> None:
        self.kin, self.lim, self.trajs, self.starts, self.q0 = kin, lim, trajs, starts, q0
        self._plans: dict[tuple, tuple] = {}
        self._speeds: dict[tuple, float] = {}

    def plan(self, ov: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = tuple(ov)
        if key not in self._plans:
            self._plans[key] = _superpose(self.trajs, self.starts, self.q0, ov, self.lim.dt)
        return self._plans[key]

    def tool_speed(self, ov: Sequence[float]) -> float:
        key = tuple(ov)
        if key not in self._speeds:
            q, qd, _ = self.plan(ov)
            self._speeds[key] = max_tool_speed(self.kin, q, qd, 5)
        return self._speeds[key]

    def feasible(self, ov: Sequence[float]) -> bool:
        qd = self.plan(ov)[1]
        return bool(np.all(np.abs(qd) <= self.lim.qd_max)) and self.tool_speed(ov) <= 0.98 * self.lim.lin_v


def plan_angular_waypoints(
    kin: Kinematics, lim: Limits, q0: np.ndarray, targets: list[np.ndarray], durations: list[float | None],
    speed: np.ndarray | Sequence[np.ndarray], blend: bool,
) -> PlannedMotion:
    """Joint-space segments through the targets; with ``blend`` consecutive segments overlap.
    ``speed``: joint speed caps, one array for all segments or one per segment.
    Time-scaled so the tool speed stays below the limit (refused if durations forbid it)."""
    starts = [q0] + targets[:-1]
    speeds = [np.asarray(speed, dtype=float)] * len(targets) if np.ndim(speed) == 1 else [
        np.asarray(s, dtype=float) for s in speed]
    if len(speeds) != len(targets):
        raise ValueError(f"need one speed array per waypoint ({len(targets)}), got {len(speeds)}")
    scale = 1.0
    fixed = any(d is not None for d in durations)
    for _ in range(4):
        trajs = [
            rest_to_rest(starts[i], targets[i], speeds[i] * scale, lim.qdd_max * scale**2,
                                 lim.qddd_max * scale**3, min_duration=durations[i])
            for i in range(len(targets))
        ]
        for i, tr in enumerate(trajs):
            wanted = durations[i]
            if wanted is not None and tr.duration > wanted + lim.dt:
                raise MotionError("CONTROL_LARGE_SPEED", f"waypoint {i}: duration {wanted} s too short")
        base = [min(trajs[i].duration, trajs[i + 1].duration) / 4 if blend else 0.0 for i in range(len(trajs) - 1)]
        blends = _Blends(kin, lim, trajs, starts, q0)
        ov = _overlaps_ok(blends.feasible, base)
        q, qd, qdd = blends.plan(ov)
        vt = blends.tool_speed(ov)
        if vt <= 0.98 * lim.lin_v:
            return PlannedMotion(q, qd, qdd, False, q0, np.zeros(6))
        if fixed:
            break
        scale *= 0.97 * lim.lin_v / vt
    raise MotionError("CONTROL_LARGE_SPEED", "angular waypoints would exceed the tool speed limit")

