"""Cartesian plans: straight-line reaches and lists of Cartesian waypoints.

A Cartesian plan has a nominal time law tau -> tool pose (Ruckig on the path parameters, at the
requested speeds), IK at knots every few millimetres (cubic spline in tau between them, refined
where the spline strays from the path), and a local time warp t(tau): where the nominal speed
would need joint speeds above the limits (near singularities, e.g. the wrist-down start pose),
d tau / d t = sigma(tau) < 1 slows the motion there and only there. sigma is the bound
0.97 qd_max / |dq/dtau| eroded and then smoothed over WARP_WINDOW, so it stays below the bound
and changes slowly (bounded extra acceleration). The tool path is the same; the tool speed is
sigma times the nominal one, so it never exceeds it. Units: rad, rad/s, m, m/s, SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin
from ruckig import Trajectory

from .kinematics import IKError, Kinematics
from .motion_types import Limits, MotionError, PlannedMotion
from .sampling import finite_differences, rest_to_rest
from .spline import ClampedSpline, box_filter, min_filter

__all__ = ["plan_cartesian_line", "plan_cartesian_waypoints"]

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
    traj = rest_to_rest(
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


def _path_spline(kin: Kinematics, lim: Limits, q0: np.ndarray, dq0: np.ndarray, poses: PoseFn,
                 taus: np.ndarray) -> tuple[ClampedSpline, np.ndarray]:
    """Joint-space cubic spline q(tau) through IK knots, refined until it follows the Cartesian
    path within PATH_TOL at every knot midpoint. ``dq0``: dq/dtau at the start (the path's own,
    not necessarily the current joint velocity); the path ends at rest."""
    pos, rots = poses(taus)
    qk = _ik_knots(kin, lim, q0, pos, rots)
    for _ in range(4):
        spline = ClampedSpline(taus, qk, np.asarray(dq0, dtype=float), np.zeros(6))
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


def _warp_and_sample(spline: ClampedSpline, q_end: np.ndarray, lim: Limits, q0: np.ndarray, qd0: np.ndarray, duration: float,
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
            sigma = box_filter(box_filter(min_filter(bound, w), w), w)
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
        qd, qdd = finite_differences(q, q0, qd0, dt)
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
    traj = rest_to_rest([0.0], [1.0], [per_u(v_lin, v_ang)], [per_u(lim.lin_a, lim.ang_a)],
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


