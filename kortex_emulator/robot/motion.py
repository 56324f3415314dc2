"""Reference generators: every motion is planned with Ruckig.

Two kinds of generator feed the joint controller one reference per physics step:

* :class:`PlannedMotion`: precomputed arrays (q, qd, qdd) at every step, built at command time so
  that every refusal (limits, workspace, speed) happens before the arm moves; qd and qdd are the
  backward differences of q, so the joint controller tracks them exactly. Joint-space reaches
  are Ruckig position trajectories in joint space; Cartesian reaches are Ruckig trajectories of the
  path parameters (distance along the straight line, angle about the fixed rotation axis), IK at
  knots 1 mm apart with a cubic spline between, and a local time warp where joint speeds bind
  (see the Cartesian section). Waypoint lists superpose per-segment rest-to-rest trajectories,
  each starting ``overlap`` seconds before the previous ends (blending; no overlap = stop at each
  waypoint).
* online generators (:class:`TwistGenerator`, :class:`JointVelocityGenerator`,
  :class:`LowLevelGenerator`): a joint velocity per control block, from Ruckig's online velocity
  (or position) interface; the arm ramps to it after its safety governor.

Units inside this module: rad, rad/s, m, m/s, SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    Synchronization,
    Trajectory,
)

from scipy.linalg import solve_banded as _solve_banded
from scipy.linalg.lapack import dposv as _dposv

from .kinematics import IKError, Kinematics

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

__all__ = [
    "MotionError",
    "Limits",
    "PlannedMotion",
    "plan_joint_motion",
    "plan_cartesian_line",
    "plan_cartesian_waypoints",
    "plan_angular_waypoints",
    "TwistGenerator",
    "JointVelocityGenerator",
    "LowLevelGenerator",
]


class MotionError(Exception):
    """A refused or failed motion; ``sub_code`` is a Kortex SubErrorCodes name."""

    def __init__(self, sub_code: str, message: str) -> None:
        super().__init__(f"{sub_code}: {message}")
        self.sub_code = sub_code
        self.message = message


@dataclass(frozen=True)
class Limits:
    dt: float
    q_lower: np.ndarray
    q_upper: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray
    qddd_max: np.ndarray
    lin_v: float  # tool linear speed limit, m/s
    lin_a: float
    lin_j: float
    ang_v: float  # tool angular speed limit, rad/s
    ang_a: float
    ang_j: float


class PlannedMotion:
    """Precomputed reference: row k of q, qd is the reference at (k + 1) dt after the start,
    qdd[k] the acceleration over step k; q_now / qd_now are the references at k dt."""

    def __init__(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, cartesian: bool,
                 q0: np.ndarray, qd0: np.ndarray) -> None:
        self.q, self.qd, self.qdd = q, qd, qdd
        self.q_now = np.vstack([q0[None, :], q[:-1]])
        self.qd_now = np.vstack([qd0[None, :], qd[:-1]])
        self.cartesian = cartesian
        self.k = 0
        self.n = len(q)
        self.brake_at: int | None = None  # step at which to brake for a protection zone (arm.py)
        self.brake_zone: int | None = None


# -- helpers -------------------------------------------------------------------------------------

def _ruckig_rest_to_rest(
    start: Sequence[float], goal: Sequence[float], vmax, amax, jmax,
    v0: Sequence[float] | None = None, a0: Sequence[float] | None = None,
    min_duration: float | None = None, phase: bool = True,
) -> Trajectory:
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


def _positions(traj: Trajectory, dt: float, t0: float = 0.0, n: int | None = None) -> np.ndarray:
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


def _finite_diff(q: np.ndarray, q0: np.ndarray, qd0: np.ndarray, dt: float):
    """Backward differences, consistent with semi-implicit Euler: q_k = q_{k-1} + dt qd_k."""
    qd = np.diff(q, axis=0, prepend=q0[None, :]) / dt
    qdd = np.diff(qd, axis=0, prepend=qd0[None, :]) / dt
    return qd, qdd


def _max_tool_speed(kin: Kinematics, q: np.ndarray, qd: np.ndarray, stride: int = 1) -> float:
    best = 0.0
    model, data, fid = kin.model, kin.data, kin.tool_id
    for k in range(0, len(q), stride):
        jac = pin.computeFrameJacobian(model, data, q[k], fid, _LWA)
        x, y, z = np.dot(jac[:3], qd[k]).tolist()
        best = max(best, x * x + y * y + z * z)
    return math.sqrt(best)


# -- joint space -----------------------------------------------------------------------------------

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
        traj = _ruckig_rest_to_rest(
            q0, q1, np.maximum(speed * scale, 1e-6), lim.qdd_max * scale**2, lim.qddd_max * scale**3,
            v0=qd0, a0=a0, min_duration=duration,
        )
        if duration is not None and traj.duration > duration + lim.dt:
            raise MotionError(
                "CONTROL_LARGE_SPEED", f"duration {duration:.3f} s is too short for the joint limits (needs {traj.duration:.3f} s)"
            )
        q = _positions(traj, lim.dt)
        qd, qdd = _finite_diff(q, q0, qd0, lim.dt)  # integrator-consistent (exact tracking)
        vmax = _max_tool_speed(kin, q, qd, stride=5)
        if vmax <= 0.98 * lim.lin_v:
            return PlannedMotion(q, qd, qdd, False, q0, qd0)
        if duration is not None:
            raise MotionError(
                "CONTROL_LARGE_SPEED", f"duration {duration:.3f} s would move the tool at {vmax:.3f} m/s > {lim.lin_v} m/s"
            )
        scale *= 0.97 * lim.lin_v / vmax
    raise MotionError("CONTROL_LARGE_SPEED", "could not keep the tool speed within its limit")


# -- Cartesian ---------------------------------------------------------------------------------------
#
# A Cartesian plan has a nominal time law tau -> tool pose (Ruckig on the path parameters, at the
# requested speeds), IK at knots every few millimetres (cubic spline in tau between them, refined
# where the spline strays from the path), and a local time warp t(tau): where the nominal speed
# would need joint speeds above the limits (near singularities, e.g. the wrist-down start pose),
# d tau / d t = sigma(tau) < 1 slows the motion there and only there. sigma is the bound
# 0.97 qd_max / |dq/dtau| eroded and then smoothed over WARP_WINDOW, so it stays below the bound
# and changes slowly (bounded extra acceleration). The tool path is the same; the tool speed is
# sigma times the nominal one, so it never exceeds it.

KNOT_STEP_M = 1e-3  # knot spacing along the path (m), and ...
KNOT_STEP_RAD = np.radians(0.5)  # ... in tool rotation
KNOT_MAX_S = 0.02  # at most this much nominal time between knots
PATH_TOL_M = 2e-5  # spline vs straight path, checked at knot midpoints
PATH_TOL_RAD = 1e-4
WARP_WINDOW_S = 0.2  # time-warp smoothing window (nominal time): keeps the tool acceleration ~lin_a
JOINT_SPEED_MARGIN = 0.97


@dataclass
class _Segment:
    p0: np.ndarray
    r0: np.ndarray
    u: np.ndarray  # unit translation direction (base)
    axis: np.ndarray  # unit rotation axis in the frame of r0
    traj: Trajectory
    start: float = 0.0


def _line_segment(t0: pin.SE3, t1: pin.SE3, v_lin: float, v_ang: float, lim: Limits) -> _Segment:
    d = t1.translation - t0.translation
    length = float(np.linalg.norm(d))
    rv = pin.log3(t0.rotation.T @ t1.rotation)
    angle = float(np.linalg.norm(rv))
    u = d / length if length > 1e-12 else np.zeros(3)
    axis = rv / angle if angle > 1e-12 else np.zeros(3)
    traj = _ruckig_rest_to_rest(
        [0.0, 0.0], [length, angle], [max(v_lin, 1e-6), max(v_ang, 1e-6)],
        [lim.lin_a, lim.ang_a], [lim.lin_j, lim.ang_j], phase=False,
    )
    return _Segment(t0.translation.copy(), t0.rotation.copy(), u, axis, traj)


PoseFn = Callable[[np.ndarray], tuple[np.ndarray, list[np.ndarray]]]


def _segments_pose_fn(segs: list[_Segment]) -> tuple[PoseFn, float]:
    """Superposed segments: positions (n, 3) and rotations at the nominal times ``taus``."""
    end = max(s.start + s.traj.duration for s in segs)
    p_start, r_start = segs[0].p0, segs[0].r0

    def poses(taus: np.ndarray):
        taus = np.minimum(np.asarray(taus, dtype=float), end)
        pos = np.tile(p_start, (len(taus), 1))
        angs = []
        for sg in segs:
            local = np.clip(taus - sg.start, 0.0, sg.traj.duration).tolist()
            at = sg.traj.at_time
            dist_ang = np.array([at(t)[0] for t in local])
            pos += dist_ang[:, :1] * sg.u
            angs.append(dist_ang[:, 1] if sg.axis.any() else None)
        if all(a is None for a in angs):
            return pos, [r_start] * len(taus)
        rots = []
        for k in range(len(taus)):
            rot = r_start
            for sg, a in zip(segs, angs):
                if a is not None and a[k] != 0.0:
                    rot = rot @ pin.exp3(a[k] * sg.axis)
            rots.append(rot)
        return pos, rots

    return poses, end


def _knots(poses: PoseFn, duration: float, extra: Sequence[float] = ()) -> np.ndarray:
    """Nominal times of the IK knots: at most KNOT_STEP_M / KNOT_STEP_RAD of tool motion and
    KNOT_MAX_S apart (dense knots keep the IK on one solution branch where branches meet), plus
    the times in ``extra``."""
    tau_f = np.linspace(0.0, duration, max(3, math.ceil(duration / 0.005) + 1))
    pos, rots = poses(tau_f)
    dp = np.linalg.norm(np.diff(pos, axis=0), axis=1) / KNOT_STEP_M
    dr = np.array([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(rots, rots[1:])]) / KNOT_STEP_RAD
    cost = np.maximum(np.maximum(dp, dr), np.diff(tau_f) / KNOT_MAX_S)
    cum = np.concatenate([[0.0], np.cumsum(cost)])
    n = max(2, math.ceil(cum[-1]))
    knots = np.interp(np.linspace(0.0, cum[-1], n + 1), cum, tau_f)
    knots = np.union1d(knots, np.clip(np.asarray(extra, dtype=float), 0.0, duration))
    return knots[np.concatenate([[True], np.diff(knots) > 1e-9])]


def _ik_knots(kin: Kinematics, lim: Limits, q0: np.ndarray, pos: np.ndarray, rots: list, first_guess=None,
              progress: np.ndarray | None = None) -> np.ndarray:
    """IK at every knot but the first (q0), warm-started by linear extrapolation. Raises MotionError."""
    n = len(pos)
    out = np.empty((n, 6))
    out[0] = q0
    prev2, prev = q0, q0
    lo, hi = lim.q_lower - 1e-9, lim.q_upper + 1e-9
    for k in range(1, n):
        target = pin.SE3(rots[k], pos[k])
        guess = 2.0 * prev - prev2 if first_guess is None else first_guess[k]
        q, res = kin.track(target, guess)
        if res > 1e-6:
            q, res = kin.track(target, prev, iters=20)
        if res > 1e-5 or not math.isfinite(res) or not (lo <= q).all() or not (q <= hi).all():
            pct = 100.0 * (k / (n - 1) if progress is None else progress[k])
            if res > 1e-5 or not np.all(np.isfinite(q)):
                raise MotionError("CONTROL_OUTSIDE_WORKSPACE",
                                  f"straight-line path leaves the workspace at {pct:.0f}% of its length")
            bad = np.nonzero((q < lim.q_lower) | (q > lim.q_upper))[0].tolist()
            raise MotionError("CONTROL_JOINT_POSITION_LIMIT",
                              f"straight-line path needs joint(s) {bad} beyond their limits at {pct:.0f}%")
        out[k] = q
        prev2, prev = prev, q
    return out


class _Spline:
    """C2 cubic spline through rows ``y`` at increasing ``x``, first derivatives ``d0`` / ``d1``
    at the ends (clamped). Slopes from the tridiagonal system, Hermite evaluation. (scipy's
    CubicSpline does the same; its import alone costs the first plan ~0.3 s.)"""

    def __init__(self, x: np.ndarray, y: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> None:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        n = len(x)
        h = np.diff(x)
        delta = np.diff(y, axis=0) / h[:, None]
        m = np.empty_like(y)
        m[0], m[-1] = d0, d1
        if n > 2:
            # h_i m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_{i-1} m_{i+1} = 3 (h_i d_{i-1} + h_{i-1} d_i)
            hl, hr = h[:-1], h[1:]
            rhs = 3.0 * (hr[:, None] * delta[:-1] + hl[:, None] * delta[1:])
            rhs[0] -= hr[0] * m[0]
            rhs[-1] -= hl[-1] * m[-1]
            ab = np.zeros((3, n - 2))
            ab[0, 1:] = hl[:-1]  # upper diagonal: coefficient of m_{i+1} in row i
            ab[1] = 2.0 * (hl + hr)
            ab[2, :-1] = hr[1:]  # lower diagonal: coefficient of m_{i-1} in row i
            m[1:-1] = _solve_banded((1, 1), ab, rhs)
        self.x, self.y, self.m, self.h = x, y, m, h

    def __call__(self, xq: np.ndarray, nu: int = 0) -> np.ndarray:
        x, y, m, h = self.x, self.y, self.m, self.h
        xq = np.clip(np.asarray(xq, dtype=float), x[0], x[-1])
        i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, len(x) - 2)
        hi = h[i][:, None]
        t = ((xq - x[i]) / h[i])[:, None]
        y0, y1, m0, m1 = y[i], y[i + 1], m[i] * hi, m[i + 1] * hi
        if nu == 0:
            t2 = t * t
            t3 = t2 * t
            return ((2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * m0
                    + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * m1)
        t2 = t * t
        return ((6 * t2 - 6 * t) * (y0 - y1) + (3 * t2 - 4 * t + 1) * m0 + (3 * t2 - 2 * t) * m1) / hi


def _min_filter(a: np.ndarray, radius: int) -> np.ndarray:
    """Running minimum over [i - radius, i + radius] (edges: the window inside the array)."""
    padded = np.pad(a, radius, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * radius + 1).min(axis=1)


def _box_filter(a: np.ndarray, width: int) -> np.ndarray:
    """Running mean over ``width`` samples centred on each (edges padded with the edge value)."""
    left = width // 2
    padded = np.pad(a, (left, width - 1 - left), mode="edge")
    c = np.concatenate([[0.0], np.cumsum(padded)])
    return (c[width:] - c[:-width]) / width


def _path_spline(kin: Kinematics, lim: Limits, q0: np.ndarray, dq0: np.ndarray, poses: PoseFn, taus: np.ndarray):
    """Joint-space cubic spline q(tau) through IK knots, refined until it follows the Cartesian
    path within PATH_TOL at every knot midpoint. ``dq0``: dq/dtau at the start (the path's own,
    not necessarily the current joint velocity); the path ends at rest."""
    pos, rots = poses(taus)
    qk = _ik_knots(kin, lim, q0, pos, rots)
    for _ in range(4):
        spline = _Spline(taus, qk, np.asarray(dq0, dtype=float), np.zeros(6))
        mids = 0.5 * (taus[1:] + taus[:-1])
        qm = spline(mids)
        pm, rm = poses(mids)
        bad = np.zeros(len(mids), dtype=bool)
        for i in range(len(mids)):
            tf = kin.tool_se3(qm[i])
            if (np.linalg.norm(tf.translation - pm[i]) > PATH_TOL_M
                    or np.linalg.norm(pin.log3(rm[i] @ tf.rotation.T)) > PATH_TOL_RAD):
                bad[i] = True
        if not bad.any():
            return spline, qk[-1]
        # Add knots at the bad midpoints (IK from the spline's guess).
        idx = np.nonzero(bad)[0]
        qn = _ik_knots(kin, lim, qm[idx[0]], pm[idx], [rm[i] for i in idx], first_guess=qm[idx],
                       progress=mids[idx] / taus[-1])
        # _ik_knots keeps row 0 as given: solve it too.
        qn[0], res = kin.track(pin.SE3(rm[idx[0]], pm[idx[0]]), qm[idx[0]], iters=20)
        if res > 1e-5:
            raise MotionError("CONTROL_OUTSIDE_WORKSPACE", "straight-line path leaves the workspace")
        taus = np.concatenate([taus, mids[idx]])
        qk = np.concatenate([qk, qn])
        order = np.argsort(taus)
        taus, qk = taus[order], qk[order]
    raise MotionError("CONTROL_OUTSIDE_WORKSPACE", "path passes too close to a singularity")


def _warp_and_sample(spline, q_end: np.ndarray, lim: Limits, q0: np.ndarray, qd0: np.ndarray, duration: float,
                     fixed: bool) -> PlannedMotion:
    """Sample the spline at every physics step, slowed locally where joint speeds would exceed
    their limits (``fixed``: the nominal timing was asked for; refuse instead)."""
    dt = lim.dt
    ng = max(2, math.ceil(duration / dt - 1e-9) + 1)
    tau_g = np.linspace(0.0, duration, ng)
    dq = np.abs(spline(tau_g, 1))
    need = (dq / lim.qd_max).max(axis=1)  # joint speed / limit at nominal timing
    margin = JOINT_SPEED_MARGIN
    for _ in range(4):
        bound = np.minimum(1.0, margin / np.maximum(need, 1e-12))
        if bound.min() >= 1.0:
            sigma = None
            t_end = duration
        else:
            if fixed:
                raise MotionError("CONTROL_LARGE_SPEED",
                                  f"duration {duration:.3f} s needs joint speeds {float(need.max()):.2f}x the limit")
            w = max(1, int(round(WARP_WINDOW_S / (tau_g[1] - tau_g[0]))))
            sigma = _box_filter(_box_filter(_min_filter(bound, w), w), w)
            sigma = np.minimum(sigma, bound)  # guard against rounding at the window edges
            # t(tau) = integral of dtau / sigma (trapezoids).
            inv = 1.0 / sigma
            t_g = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(tau_g))])
            t_end = float(t_g[-1])
        n = max(1, math.ceil(t_end / dt - 1e-9))
        t = np.minimum((np.arange(n) + 1) * dt, t_end)
        tau = t if sigma is None else np.interp(t, t_g, tau_g)
        q = spline(np.minimum(tau, duration))
        q[-1] = q_end
        qd, qdd = _finite_diff(q, q0, qd0, dt)
        ratio = float(np.max(np.abs(qd) / lim.qd_max))
        if ratio <= 1.0:
            return PlannedMotion(q, qd, qdd, True, q0, qd0)
        if fixed:
            raise MotionError("CONTROL_LARGE_SPEED", f"duration {duration:.3f} s needs joint speeds {ratio:.2f}x the limit")
        margin *= 0.97 / ratio
    raise MotionError("CONTROL_OUTSIDE_WORKSPACE", "path passes too close to a singularity")


def plan_cartesian_line(
    kin: Kinematics, lim: Limits, q0: np.ndarray, qd0: np.ndarray, target: pin.SE3,
    v_lin: float, v_ang: float, duration: float | None = None,
) -> PlannedMotion:
    """Straight tool path to ``target``; the tool moves at most ``v_lin`` m/s and ``v_ang`` rad/s.

    The path is one parameter u in [0, 1]: position ``p0 + u (p1 - p0)``, orientation
    ``R0 exp(u log(R0^T R1))``. Ruckig plans u(t) with the linear/angular limits mapped onto u
    (speeds 0.5 % below the limits); the time warp slows it locally where the joint speed limits
    need it (not with a ``duration``: then a too fast path is refused).
    """
    try:
        kin.ik(target, guess=q0)
    except IKError as err:
        raise MotionError(err.sub_code, err.message) from err
    start = kin.tool_se3(q0)
    d = target.translation - start.translation
    length = float(np.linalg.norm(d))
    rv = pin.log3(start.rotation.T @ target.rotation)
    angle = float(np.linalg.norm(rv))
    if length < 1e-9 and angle < 1e-9:
        q = q0[None, :].copy()
        return PlannedMotion(q, np.zeros((1, 6)), -qd0[None, :] / lim.dt, True, q0, qd0)
    v_lin = min(v_lin, 0.995 * lim.lin_v)
    v_ang = min(v_ang, 0.995 * lim.ang_v)

    def per_u(lin: float, ang: float) -> float:  # limits of u (1/s, 1/s^2, 1/s^3)
        return min(lin / length if length > 1e-9 else np.inf, ang / angle if angle > 1e-9 else np.inf)

    tw = kin.jacobian(q0) @ qd0
    ud0 = float(tw[:3] @ d) / length**2 if length > 1e-9 else float((start.rotation.T @ tw[3:]) @ rv) / angle**2
    traj = _ruckig_rest_to_rest([0.0], [1.0], [per_u(v_lin, v_ang)], [per_u(lim.lin_a, lim.ang_a)],
                                [per_u(lim.lin_j, lim.ang_j)], v0=[ud0], min_duration=duration, phase=False)
    if duration is not None and traj.duration > duration + lim.dt:
        raise MotionError(
            "CONTROL_LARGE_SPEED", f"duration {duration:.3f} s is too short (needs {traj.duration:.3f} s within the speed limits)"
        )
    T = traj.duration
    p0, r0 = start.translation.copy(), start.rotation.copy()

    def poses(taus: np.ndarray):
        us = np.array([traj.at_time(min(t, T))[0][0] for t in taus.tolist()])
        us = np.clip(us, 0.0, 1.0)
        return p0 + us[:, None] * d, [r0 @ pin.exp3(u * rv) for u in us.tolist()]

    # dq/dtau at the start: the joint velocity that moves the tool along the path at u' = ud0.
    twist0 = np.concatenate([d * ud0, r0 @ rv * ud0])
    dq0 = np.linalg.lstsq(kin.jacobian(q0), twist0, rcond=None)[0] if ud0 != 0.0 else np.zeros(6)
    spline, q_end = _path_spline(kin, lim, q0, dq0, poses, _knots(poses, T))
    return _warp_and_sample(spline, q_end, lim, q0, qd0, T, fixed=duration is not None)


@dataclass
class CartesianWaypoint:
    pose: Sequence[float]  # x, y, z m, theta deg
    blending_radius: float = 0.0  # m
    max_linear_speed: float | None = None  # m/s
    max_angular_speed: float | None = None  # deg/s


@dataclass
class AngularWaypoint:
    angles_deg: Sequence[float]
    duration_s: float | None = None


def _blend_speed_ok(segs: list[_Segment], ov: list[float], v_max: float) -> bool:
    """Place the segments with overlaps ``ov``; True if the superposed tool speed stays below
    ``v_max`` in every overlap (elsewhere one segment moves alone, within its own limit)."""
    t = 0.0
    for i, sg in enumerate(segs):
        sg.start = t
        t += sg.traj.duration - (ov[i] if i < len(ov) else 0.0)
    for i, o in enumerate(ov):
        if o <= 0.0:
            continue
        a, b = segs[i], segs[i + 1]
        for tt in np.linspace(b.start, a.start + a.traj.duration, 40).tolist():
            va = a.traj.at_time(min(max(tt - a.start, 0.0), a.traj.duration))[1][0]
            vb = b.traj.at_time(min(max(tt - b.start, 0.0), b.traj.duration))[1][0]
            if float(np.linalg.norm(va * a.u + vb * b.u)) > v_max:
                return False
    return True


def plan_cartesian_waypoints(
    kin: Kinematics, lim: Limits, q0: np.ndarray, targets: list[pin.SE3], speeds: list[tuple[float, float]],
    blend_radii: list[float],
) -> PlannedMotion:
    """Straight segments through the targets; a waypoint's blending radius rounds the corner
    (consecutive segments overlap in time, shortened until the blended speed is within the
    limit). Slowed locally where the joint speed limits need it."""
    poses = [kin.tool_se3(q0)] + targets
    speeds = [(min(v, 0.995 * lim.lin_v), min(w, 0.995 * lim.ang_v)) for v, w in speeds]
    segs = [_line_segment(poses[i], poses[i + 1], *speeds[i], lim) for i in range(len(targets))]
    base = []
    for i in range(len(segs) - 1):
        v = max(speeds[i][0], 1e-6)
        base.append(min(blend_radii[i] / v, segs[i].traj.duration / 2, segs[i + 1].traj.duration / 2))
    ov = list(base)
    for _ in range(6):
        if _blend_speed_ok(segs, ov, 0.99 * lim.lin_v):
            break
        ov = [o * 0.5 for o in ov]
    else:
        ov = [0.0] * len(base)
        _blend_speed_ok(segs, ov, lim.lin_v)
    pose_fn, end = _segments_pose_fn(segs)
    # Knots at every segment end too (rest points: the spline must pass through them exactly).
    knots = _knots(pose_fn, end, [sg.start + sg.traj.duration for sg in segs])
    spline, q_end = _path_spline(kin, lim, q0, np.zeros(6), pose_fn, knots)
    return _warp_and_sample(spline, q_end, lim, q0, np.zeros(6), end, fixed=False)


def _overlaps_ok(check: Callable[[list[float]], bool], base: list[float]) -> list[float]:
    ov = list(base)
    for _ in range(5):
        if check(ov):
            return ov
        ov = [o * 0.5 for o in ov]
    return [0.0] * len(base)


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
            _ruckig_rest_to_rest(starts[i], targets[i], speeds[i] * scale, lim.qdd_max * scale**2,
                                 lim.qddd_max * scale**3, min_duration=durations[i])
            for i in range(len(targets))
        ]
        for i, tr in enumerate(trajs):
            if durations[i] is not None and tr.duration > durations[i] + lim.dt:
                raise MotionError("CONTROL_LARGE_SPEED", f"waypoint {i}: duration {durations[i]} s too short")
        base = [min(trajs[i].duration, trajs[i + 1].duration) / 4 if blend else 0.0 for i in range(len(trajs) - 1)]

        built: dict[tuple, tuple] = {}

        def build(ov: list[float]):
            key = tuple(ov)
            if key not in built:
                built[key] = _build(ov)
            return built[key]

        def _build(ov: list[float]):
            t, st = 0.0, []
            for i, tr in enumerate(trajs):
                st.append(t)
                t += tr.duration - (ov[i] if i < len(ov) else 0.0)
            n = max(1, math.ceil(max(s + tr.duration for s, tr in zip(st, trajs)) / lim.dt - 1e-9))
            q = np.tile(q0, (n, 1))
            for i, (s, tr) in enumerate(zip(st, trajs)):
                q += _positions(tr, lim.dt, t0=-s, n=n) - starts[i]
            qd, qdd = _finite_diff(q, q0, np.zeros(6), lim.dt)  # integrator-consistent
            return q, qd, qdd

        tool_speed: dict[tuple, float] = {}

        def speed_of(ov: list[float]) -> float:
            key = tuple(ov)
            if key not in tool_speed:
                q, qd, _ = build(ov)
                tool_speed[key] = _max_tool_speed(kin, q, qd, 5)
            return tool_speed[key]

        def check(ov: list[float]) -> bool:
            qd = build(ov)[1]
            return bool(np.all(np.abs(qd) <= lim.qd_max)) and speed_of(ov) <= 0.98 * lim.lin_v

        ov = _overlaps_ok(check, base)
        q, qd, qdd = build(ov)
        vt = speed_of(ov)
        if vt <= 0.98 * lim.lin_v:
            return PlannedMotion(q, qd, qdd, False, q0, np.zeros(6))
        if fixed:
            break
        scale *= 0.97 * lim.lin_v / vt
    raise MotionError("CONTROL_LARGE_SPEED", "angular waypoints would exceed the tool speed limit")


# -- online generators -------------------------------------------------------------------------

class TwistGenerator:
    """Cartesian velocity reference (base frame) via Ruckig's velocity interface + CLIK.

    The tool's reference pose is integrated from the Ruckig velocity; the joint velocity is
    ``J^-1 (v + k e)`` with ``e`` the pose error of the joint reference, so the tool does not drift.
    """

    cartesian = True
    GAIN = 20.0  # 1/s, pose error feedback
    LAMBDA = 2e-3  # DLS damping

    def __init__(self, kin: Kinematics, lim: Limits, q: np.ndarray, qd: np.ndarray) -> None:
        self.kin, self.lim = kin, lim
        self._damp = self.LAMBDA**2 * np.eye(6)
        ref = kin.tool_se3(q)
        self.p = ref.translation.copy()
        self.r = ref.rotation.copy()
        tw = kin.jacobian(q) @ qd
        self.otg = Ruckig(6, lim.dt)
        self.inp = InputParameter(6)
        self.out = OutputParameter(6)
        self.inp.control_interface = ControlInterface.Velocity
        self.inp.current_position = [0.0] * 6
        self.inp.current_velocity = tw.tolist()
        self.inp.current_acceleration = [0.0] * 6
        self.inp.max_velocity = [1e3] * 6
        self.target = np.full(6, np.nan)
        self._target_list: list[float] = []
        self.finished = False
        self.v = tw.copy()
        self.error = np.zeros(6)
        self._e_lin, self._e_rot = self.error[:3], self.error[3:]
        self.jac = kin.jacobian(q)
        self.set_target(np.zeros(6))

    def set_target(self, twist: np.ndarray) -> None:
        """``twist``: (6,) linear m/s, angular rad/s, base frame, already within the limits."""
        tw = [float(x) for x in twist]
        if tw == self._target_list:
            return
        self._target_list = tw
        self.target = np.array(tw)
        dv = [a - b for a, b in zip(tw, self.inp.current_velocity)]
        lim = self.lim
        amax, jmax = [], []
        # Per-axis limits in proportion to the change: the velocity moves along a straight line.
        for part, a, j in ((dv[:3], lim.lin_a, lim.lin_j), (dv[3:], lim.ang_a, lim.ang_j)):
            n = math.sqrt(sum(x * x for x in part))
            for x in part:
                frac = abs(x) / n if n > 1e-12 else 1.0
                amax.append(max(a * frac, 1e-3 * a))
                jmax.append(max(j * frac, 1e-3 * j))
        # keep the current acceleration: a stream of changing twists (40 Hz) must not restart
        # from zero acceleration each time, or the arm accelerates far below its limit
        self.inp.max_acceleration = amax
        self.inp.max_jerk = jmax
        self.inp.target_velocity = tw
        self.inp.target_acceleration = [0.0] * 6
        self.finished = False
        self._target_zero = not any(tw)
        self._turning = True  # re-evaluated by commit()

    def qd_next(self, q: np.ndarray) -> np.ndarray:
        """Joint velocity for the next step; the arm then calls :meth:`commit` with its scale.
        Leaves the Jacobian at ``q`` in :attr:`jac` (the arm's governor reuses it) and the pose
        error in :attr:`error`. Written for few numpy calls: this runs every control block."""
        if self.otg.update(self.inp, self.out) == Result.Finished:
            self.finished = True
        self.out.pass_to_input(self.inp)
        v = self.v
        v[:] = self.out.new_velocity
        kin = self.kin
        # computeFrameJacobian also updates the frame placement.
        self.jac = jac = pin.computeFrameJacobian(kin.model, kin.data, q, kin.tool_id, _LWA)
        cur = kin.data.oMf[kin.tool_id]
        e = self.error
        np.subtract(self.p, cur.translation, out=self._e_lin)
        self._e_rot[:] = pin.log3(self.r @ cur.rotation.T)
        rhs = self.GAIN * e
        rhs += v
        # Damped least squares with a small constant damping: exact away from singularities
        # (relative error lambda^2 / sigma^2), bounded joint speeds near them. J J^T + lambda^2 I
        # is symmetric positive definite: LAPACK's Cholesky solve, without numpy's wrapper cost.
        a = np.dot(jac, jac.T)
        a += self._damp
        _, x, info = _dposv(a, rhs, overwrite_a=1, overwrite_b=1)
        if info != 0:  # cannot happen with lambda > 0; keep a safe answer anyway
            x = np.linalg.lstsq(jac, rhs, rcond=None)[0]
            return x
        return np.dot(x, jac)

    def commit(self, scale: float) -> None:
        """Advance the Cartesian reference by the fraction of the step the governor allowed."""
        dt = self.lim.dt * scale
        v = self.v
        self.p += dt * v[:3]
        if self._turning:
            self.r = pin.exp3(v[3:] * dt) @ self.r
            self._turning = bool(v[3:].any() or self.target[3:].any())

    @property
    def at_rest(self) -> bool:
        return self.finished and self._target_zero


class JointVelocityGenerator:
    """Joint velocity reference via Ruckig's velocity interface (phase-synchronised)."""

    cartesian = False

    def __init__(self, lim: Limits, qd: np.ndarray, qdd: np.ndarray, accel_scale: float = 1.0) -> None:
        self.lim = lim
        self.otg = Ruckig(6, lim.dt)
        self.inp = InputParameter(6)
        self.out = OutputParameter(6)
        self.inp.control_interface = ControlInterface.Velocity
        self.inp.synchronization = Synchronization.Phase
        self.inp.current_position = [0.0] * 6
        self.inp.current_velocity = np.asarray(qd, dtype=float).tolist()
        self.inp.current_acceleration = np.clip(qdd, -lim.qdd_max, lim.qdd_max).tolist()
        self.inp.max_velocity = lim.qd_max.tolist()
        self.inp.max_acceleration = (lim.qdd_max * accel_scale).tolist()
        self.inp.max_jerk = (lim.qddd_max * accel_scale).tolist()
        self.target = np.full(6, np.nan)
        self.finished = False
        self.set_target(np.zeros(6))

    def set_target(self, qd: np.ndarray) -> None:
        if np.array_equal(qd, self.target):
            return
        self.target = np.array(qd, dtype=float)
        self.inp.target_velocity = self.target.tolist()
        self.inp.target_acceleration = [0.0] * 6
        self.finished = False

    def qd_next(self, q: np.ndarray) -> np.ndarray:
        res = self.otg.update(self.inp, self.out)
        self.out.pass_to_input(self.inp)
        if res == Result.Finished:
            self.finished = True
        return np.array(self.out.new_velocity)

    @property
    def at_rest(self) -> bool:
        return self.finished and not np.any(self.target)


class LowLevelGenerator:
    """Follows streamed joint position commands within the joint speed and acceleration limits.

    Velocity feed-forward (from successive commands) plus a square-root position law that can
    always brake in time: ``v = v_cmd + sign(e) min(K |e|, sqrt(2 a |e|))``, then the change of
    velocity per control period is bounded by the acceleration limit.
    """

    cartesian = False
    at_rest = False
    GAIN = 20.0  # 1/s

    def __init__(self, lim: Limits, q: np.ndarray, qd: np.ndarray) -> None:
        self.lim = lim
        self.target = np.array(q, dtype=float)
        self.vel = np.zeros(6)
        self.qd = np.array(qd, dtype=float)
        self._last: np.ndarray | None = None
        self._last_time = 0.0

    def command(self, q: np.ndarray, now: float) -> None:
        q = np.clip(np.asarray(q, dtype=float), self.lim.q_lower, self.lim.q_upper)
        vel = np.zeros(6)
        if self._last is not None and now - self._last_time > 1e-9:
            vel = np.clip((q - self._last) / (now - self._last_time), -0.9 * self.lim.qd_max, 0.9 * self.lim.qd_max)
            vel[(q <= self.lim.q_lower) | (q >= self.lim.q_upper)] = 0.0
        self._last, self._last_time = q, now
        self.target, self.vel = q, vel

    def qd_next(self, q: np.ndarray) -> np.ndarray:
        lim = self.lim
        e = self.target - q
        mag = np.minimum(self.GAIN * np.abs(e), np.sqrt(2.0 * lim.qdd_max * np.abs(e)))
        v = np.clip(self.vel + np.sign(e) * mag, -lim.qd_max, lim.qd_max)
        dv = np.clip(v - self.qd, -lim.qdd_max * lim.dt, lim.qdd_max * lim.dt)
        self.qd = self.qd + dv
        return self.qd.copy()

    def sync(self, qd: np.ndarray) -> None:
        """The arm's governor may have scaled the velocity: continue from what it applied."""
        self.qd[:] = qd
