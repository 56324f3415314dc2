"""Reference generators: every motion is planned with Ruckig.

Two kinds of generator feed the joint controller one reference per physics step:

* :class:`PlannedMotion`: precomputed arrays (q, qd, qdd) at every step, built at command time so
  that every refusal (limits, workspace, speed) happens before the arm moves. Joint-space reaches
  are Ruckig position trajectories in joint space; Cartesian reaches are Ruckig trajectories of the
  path parameters (distance along the straight line, angle about the fixed rotation axis) followed
  by IK at every step. Waypoint lists superpose per-segment rest-to-rest trajectories, each starting
  ``overlap`` seconds before the previous ends (blending; no overlap = stop at each waypoint).
* online generators (:class:`TwistGenerator`, :class:`JointVelocityGenerator`,
  :class:`LowLevelGenerator`): a joint velocity per step, from Ruckig's online velocity (or
  position) interface; the arm integrates it after its safety governor.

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


def _sample(traj: Trajectory, dt: float, t0: float = 0.0, n: int | None = None):
    """Position/velocity/acceleration at t = t0 + k dt (k = 1..n), held at the end."""
    dur = traj.duration
    if n is None:
        n = max(1, math.ceil(dur / dt - 1e-9))
    p = np.empty((n, traj.degrees_of_freedom))
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    for k in range(n):
        t = t0 + (k + 1) * dt
        if t >= dur:
            p[k:] = traj.at_time(dur)[0]
            break
        if t <= 0.0:
            p[k] = traj.at_time(0.0)[0]
            continue
        pk, vk, ak = traj.at_time(t)
        p[k], v[k], a[k] = pk, vk, ak
    return p, v, a


def _finite_diff(q: np.ndarray, q0: np.ndarray, qd0: np.ndarray, dt: float):
    """Backward differences, consistent with semi-implicit Euler: q_k = q_{k-1} + dt qd_k."""
    qd = np.diff(q, axis=0, prepend=q0[None, :]) / dt
    qdd = np.diff(qd, axis=0, prepend=qd0[None, :]) / dt
    return qd, qdd


def _track_path(kin: Kinematics, lim: Limits, q0: np.ndarray, poses: Callable[[int], pin.SE3], n: int) -> np.ndarray:
    """IK at every sample, warm-started by linear extrapolation. Raises MotionError."""
    out = np.empty((n, 6))
    prev2, prev = q0.copy(), q0.copy()
    for k in range(n):
        guess = 2.0 * prev - prev2
        q, res = kin.track(poses(k), guess)
        if res > 1e-6:
            q, res = kin.track(poses(k), prev, iters=20)
        if res > 1e-5 or not np.all(np.isfinite(q)):
            raise MotionError(
                "CONTROL_OUTSIDE_WORKSPACE", f"straight-line path leaves the workspace at {100 * k / n:.0f}% of its length"
            )
        if np.any(q < lim.q_lower - 1e-9) or np.any(q > lim.q_upper + 1e-9):
            bad = np.nonzero((q < lim.q_lower) | (q > lim.q_upper))[0].tolist()
            raise MotionError(
                "CONTROL_JOINT_POSITION_LIMIT", f"straight-line path needs joint(s) {bad} beyond their limits at {100 * k / n:.0f}%"
            )
        out[k] = q
        prev2, prev = prev, q
    return out


def _max_tool_speed(kin: Kinematics, q: np.ndarray, qd: np.ndarray, stride: int = 1) -> float:
    best = 0.0
    for k in range(0, len(q), stride):
        jac = kin.jacobian(q[k])
        best = max(best, float(np.linalg.norm(jac[:3] @ qd[k])))
    return best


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
        q = _sample(traj, lim.dt)[0]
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

@dataclass
class _Segment:
    p0: np.ndarray
    r0: np.ndarray
    u: np.ndarray  # unit translation direction (base)
    axis: np.ndarray  # unit rotation axis in the frame of r0
    traj: Trajectory
    start: float = 0.0


def _line_segment(
    t0: pin.SE3, t1: pin.SE3, v_lin: float, v_ang: float, lim: Limits, scale: float,
    v0: tuple[float, float] = (0.0, 0.0), duration: float | None = None,
) -> _Segment:
    d = t1.translation - t0.translation
    length = float(np.linalg.norm(d))
    rv = pin.log3(t0.rotation.T @ t1.rotation)
    angle = float(np.linalg.norm(rv))
    u = d / length if length > 1e-12 else np.zeros(3)
    axis = rv / angle if angle > 1e-12 else np.zeros(3)
    traj = _ruckig_rest_to_rest(
        [0.0, 0.0], [length, angle],
        [max(v_lin * scale, 1e-6), max(v_ang * scale, 1e-6)],
        [lim.lin_a * scale**2, lim.ang_a * scale**2], [lim.lin_j * scale**3, lim.ang_j * scale**3],
        v0=v0, min_duration=duration, phase=False,
    )
    return _Segment(t0.translation.copy(), t0.rotation.copy(), u, axis, traj)


def _segments_pose_fn(segs: list[_Segment], dt: float) -> tuple[Callable[[int], pin.SE3], int]:
    end = max(s.start + s.traj.duration for s in segs)
    n = max(1, math.ceil(end / dt - 1e-9))
    p_start, r_start = segs[0].p0, segs[0].r0

    def pose(k: int) -> pin.SE3:
        t = min((k + 1) * dt, end)
        p = p_start.copy()
        rot = r_start.copy()
        for s in segs:
            tau = t - s.start
            if tau <= 0.0:
                break
            dist, ang = s.traj.at_time(min(tau, s.traj.duration))[0]
            p += dist * s.u
            if ang != 0.0:
                rot = rot @ pin.exp3(ang * s.axis)
        return pin.SE3(rot, p)

    return pose, n


def plan_cartesian_line(
    kin: Kinematics, lim: Limits, q0: np.ndarray, qd0: np.ndarray, target: pin.SE3,
    v_lin: float, v_ang: float, duration: float | None = None,
) -> PlannedMotion:
    """Straight tool path to ``target``; the tool moves at most ``v_lin`` m/s and ``v_ang`` rad/s.

    The path is one parameter u in [0, 1]: position ``p0 + u (p1 - p0)``, orientation
    ``R0 exp(u log(R0^T R1))``. IK runs along the path at <= 1 mm / 0.5 deg spacing (a cubic spline
    in u between), Ruckig plans u(t) with the linear/angular limits mapped onto u and scaled down
    where the joint speed limits need it. Speeds are planned with a 0.5 % margin below the limits.
    """
    from scipy.interpolate import CubicSpline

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
    # Limits of u (1/s, 1/s^2, 1/s^3).
    def per_u(lin: float, ang: float) -> float:
        return min(lin / length if length > 1e-9 else np.inf, ang / angle if angle > 1e-9 else np.inf)

    u_v, u_a, u_j = per_u(v_lin, v_ang), per_u(lim.lin_a, lim.ang_a), per_u(lim.lin_j, lim.ang_j)
    # Geometric pass: IK along the path.
    n_geo = int(max(20, math.ceil(length / 1e-3), math.ceil(angle / np.radians(0.5))))
    us = np.linspace(0.0, 1.0, n_geo + 1)

    def pose_at(u: float) -> pin.SE3:
        return pin.SE3(start.rotation @ pin.exp3(u * rv), start.translation + u * d)

    q_geo = np.vstack([q0[None, :], _track_path(kin, lim, q0, lambda k: pose_at(us[k + 1]), n_geo)])
    spline = CubicSpline(us, q_geo, axis=0)
    dq_du = np.abs(spline(us, 1)).max(axis=0)
    need = float(np.max(dq_du * u_v / lim.qd_max))
    scale = 1.0 if need <= 0.97 else 0.97 / need
    tw = kin.jacobian(q0) @ qd0
    ud0 = float(tw[:3] @ d) / length**2 if length > 1e-9 else float((start.rotation.T @ tw[3:]) @ rv) / angle**2
    for _ in range(3):
        traj = _ruckig_rest_to_rest([0.0], [1.0], [u_v * scale], [u_a * scale**2], [u_j * scale**3],
                                    v0=[ud0], min_duration=duration, phase=False)
        if duration is not None and traj.duration > duration + lim.dt:
            raise MotionError(
                "CONTROL_LARGE_SPEED",
                f"duration {duration:.3f} s is too short (needs {traj.duration:.3f} s within the speed limits)",
            )
        u, _, _ = _sample(traj, lim.dt)
        u = np.clip(u[:, 0], 0.0, 1.0)
        q = spline(u)
        q[-1] = q_geo[-1]
        qd, qdd = _finite_diff(q, q0, qd0, lim.dt)
        ratio = float(np.max(np.abs(qd) / lim.qd_max))
        if ratio <= 1.0:
            return PlannedMotion(q, qd, qdd, True, q0, qd0)
        if duration is not None:
            raise MotionError("CONTROL_LARGE_SPEED", f"duration {duration:.3f} s needs joint speeds {ratio:.2f}x the limit")
        scale *= 0.95 / ratio
    raise MotionError("CONTROL_OUTSIDE_WORKSPACE", "path passes too close to a singularity")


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


def _overlaps_ok(check: Callable[[list[float]], bool], base: list[float]) -> list[float]:
    ov = list(base)
    for _ in range(5):
        if check(ov):
            return ov
        ov = [o * 0.5 for o in ov]
    return [0.0] * len(base)


def plan_cartesian_waypoints(
    kin: Kinematics, lim: Limits, q0: np.ndarray, targets: list[pin.SE3], speeds: list[tuple[float, float]],
    blend_radii: list[float],
) -> PlannedMotion:
    """Straight segments through the targets; a waypoint's blending radius rounds the corner.
    Time-scaled (all segments alike) where the joint speed limits need it."""
    poses = [kin.tool_se3(q0)] + targets
    speeds = [(min(v, 0.995 * lim.lin_v), min(w, 0.995 * lim.ang_v)) for v, w in speeds]
    scale = 1.0
    for _ in range(4):
        segs = [_line_segment(poses[i], poses[i + 1], *speeds[i], lim, scale) for i in range(len(targets))]
        base = []
        for i in range(len(segs) - 1):
            v = max(speeds[i][0] * scale, 1e-6)
            base.append(min(blend_radii[i] / v, segs[i].traj.duration / 2, segs[i + 1].traj.duration / 2))

        def place(ov: list[float]) -> None:
            t = 0.0
            for i, s in enumerate(segs):
                s.start = t
                t += s.traj.duration - (ov[i] if i < len(ov) else 0.0)

        def check(ov: list[float]) -> bool:
            place(ov)
            pose, n = _segments_pose_fn(segs, lim.dt)
            pts = np.array([pose(k).translation for k in range(0, n, 5)])
            if len(pts) < 2:
                return True
            return float(np.max(np.linalg.norm(np.diff(pts, axis=0), axis=1))) / (5 * lim.dt) <= 0.99 * lim.lin_v

        place(_overlaps_ok(check, base))
        pose, n = _segments_pose_fn(segs, lim.dt)
        q = _track_path(kin, lim, q0, pose, n)
        qd, qdd = _finite_diff(q, q0, np.zeros(6), lim.dt)
        ratio = float(np.max(np.abs(qd) / lim.qd_max))
        if ratio <= 1.0:
            return PlannedMotion(q, qd, qdd, True, q0, np.zeros(6))
        scale *= 0.95 / ratio
    raise MotionError("CONTROL_OUTSIDE_WORKSPACE", "waypoint path passes too close to a singularity")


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

        def build(ov: list[float]):
            t, st = 0.0, []
            for i, tr in enumerate(trajs):
                st.append(t)
                t += tr.duration - (ov[i] if i < len(ov) else 0.0)
            n = max(1, math.ceil(max(s + tr.duration for s, tr in zip(st, trajs)) / lim.dt - 1e-9))
            q = np.tile(q0, (n, 1))
            for i, (s, tr) in enumerate(zip(st, trajs)):
                q += _sample(tr, lim.dt, t0=-s, n=n)[0] - starts[i]
            qd, qdd = _finite_diff(q, q0, np.zeros(6), lim.dt)  # integrator-consistent
            return q, qd, qdd

        def check(ov: list[float]) -> bool:
            q, qd, _ = build(ov)
            return bool(np.all(np.abs(qd) <= lim.qd_max)) and _max_tool_speed(kin, q, qd, 5) <= 0.98 * lim.lin_v

        q, qd, qdd = build(_overlaps_ok(check, base))
        vt = _max_tool_speed(kin, q, qd, 5)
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
        self.finished = False
        self.v = tw.copy()
        self.error = np.zeros(6)
        self._e_lin, self._e_rot = self.error[:3], self.error[3:]
        self.jac = kin.jacobian(q)
        self.set_target(np.zeros(6))

    def set_target(self, twist: np.ndarray) -> None:
        """``twist``: (6,) linear m/s, angular rad/s, base frame, already within the limits."""
        if np.array_equal(twist, self.target):
            return
        self.target = np.array(twist, dtype=float)
        cur = np.array(self.inp.current_velocity)
        dv = self.target - cur
        lim = self.lim
        amax = np.empty(6)
        jmax = np.empty(6)
        for sl, a, j in ((slice(0, 3), lim.lin_a, lim.lin_j), (slice(3, 6), lim.ang_a, lim.ang_j)):
            n = np.linalg.norm(dv[sl])
            frac = np.abs(dv[sl]) / n if n > 1e-12 else np.ones(3)
            amax[sl] = np.maximum(a * frac, 1e-3 * a)
            jmax[sl] = np.maximum(j * frac, 1e-3 * j)
        # keep the current acceleration: a stream of changing twists (40 Hz) must not restart
        # from zero acceleration each time, or the arm accelerates far below its limit
        self.inp.max_acceleration = amax.tolist()
        self.inp.max_jerk = jmax.tolist()
        self.inp.target_velocity = self.target.tolist()
        self.inp.target_acceleration = [0.0] * 6
        self.finished = False
        self._target_zero = not self.target.any()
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
