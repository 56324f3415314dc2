"""Ruckig rest-to-rest trajectories and their samples at the physics step, shared by the joint and
the Cartesian planners. Units: rad, rad/s, m, m/s, SI."""

from __future__ import annotations

import math
from typing import Sequence, Union

import numpy as np
import pinocchio as pin
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

from .kinematics import LWA, Kinematics
from .motion_types import MotionError

Vector = Union[Sequence[float], np.ndarray]

__all__ = ["rest_to_rest", "sample_positions", "finite_differences", "max_tool_speed"]


def rest_to_rest(
    start: Vector, goal: Vector, vmax: Vector, amax: Vector, jmax: Vector,
    v0: Vector | None = None, a0: Vector | None = None,
    min_duration: float | None = None, phase: bool = True,
) -> Trajectory:
    """Ruckig trajectory from ``start`` (at ``v0``, ``a0``; default rest) to rest at ``goal``
    within the per-axis limits, phase-synchronised unless ``phase`` is False; at least
    ``min_duration`` long if given. Raises MotionError (INVALID_PARAM) if Ruckig fails."""
    dofs = len(start)
    inp = InputParameter(dofs)
    inp.current_position = list(map(float, start))
    inp.current_velocity = [0.0] * dofs if v0 is None else list(map(float, v0))
    inp.current_acceleration = [0.0] * dofs if a0 is None else list(map(float, a0))
    inp.target_position = list(map(float, goal))
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = list(map(float, vmax))
    inp.max_acceleration = list(map(float, amax))
    inp.max_jerk = list(map(float, jmax))
    if phase:
        inp.synchronization = Synchronization.Phase
    if min_duration is not None:
        inp.minimum_duration = float(min_duration)
    traj = Trajectory(dofs)
    res = Ruckig(dofs).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise MotionError("INVALID_PARAM", f"trajectory generation failed ({res})")
    return traj


def sample_positions(traj: Trajectory, dt: float, t0: float = 0.0, n: int | None = None) -> np.ndarray:
    """Positions at t = t0 + k dt (k = 1..n): the start before the trajectory, its end after."""
    dur = traj.duration
    if n is None:
        n = max(1, math.ceil(dur / dt - 1e-9))
    ts = t0 + (np.arange(n) + 1) * dt
    inside = np.nonzero((ts > 0.0) & (ts < dur))[0]
    p = np.empty((n, traj.degrees_of_freedom))
    p[ts <= 0.0] = traj.at_time(0.0)[0]
    p[ts >= dur] = traj.at_time(dur)[0]
    if inside.size:
        at = traj.at_time
        p[inside] = [at(t)[0] for t in ts[inside].tolist()]
    return p


def finite_differences(q: np.ndarray, q0: np.ndarray, qd0: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Backward differences, consistent with semi-implicit Euler: q_k = q_{k-1} + dt qd_k."""
    qd = np.diff(q, axis=0, prepend=q0[None, :]) / dt
    qdd = np.diff(qd, axis=0, prepend=qd0[None, :]) / dt
    return qd, qdd


def max_tool_speed(kin: Kinematics, q: np.ndarray, qd: np.ndarray, stride: int = 1) -> float:
    best = 0.0
    model, data, fid = kin.model, kin.data, kin.tool_id
    for k in range(0, len(q), stride):
        jac = pin.computeFrameJacobian(model, data, q[k], fid, LWA)
        x, y, z = np.dot(jac[:3], qd[k]).tolist()
        best = max(best, x * x + y * y + z * z)
    return math.sqrt(best)
