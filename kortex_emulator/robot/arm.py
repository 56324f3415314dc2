"""``ArmSim``: the emulated Gen3-lite that the Kortex services drive.

State machine: IDLE (holding the reference) -> MOVING (one motion with an id) -> IDLE on its end;
``stop()`` aborts the motion (abort event, CONTROL_MANUAL_STOP) and decelerates (no id);
``estop()`` aborts, halts at once and enters FAULT until ``clear_faults()``; ``set_low_level(True)``
enters LOW_LEVEL, where only ``low_level_command`` moves the arm.

Behaviour choices (Kortex-like; document for the services):
- A new motion while one runs replaces it: the old one gets an abort event with sub-code
  SUB_ERROR_NONE and the message "replaced by motion N"; the new plan starts from the current
  reference state (position, velocity), so the arm does not jerk.
- A twist (or joint speeds) while a twist (joint speeds) runs updates its target and keeps the same
  motion id (no events). A zero twist when none runs does nothing and returns 0. A twist runs until
  stop() or a zero twist (then it decelerates and ends with an end event).
- Limits: a reach_pose / waypoint speed above the limit is refused (CONTROL_LARGE_SPEED); a twist
  or joint speed above the limit is scaled down to it, keeping its direction; joint targets outside
  the limits -> CONTROL_JOINT_POSITION_LIMIT; unreachable poses -> CONTROL_OUTSIDE_WORKSPACE; any
  motion while in fault -> ROBOT_IN_FAULT; high-level motions in low-level mode -> WRONG_SERVOING_MODE.
- A twist / joint-speed motion that would run a joint into its limit is aborted
  (CONTROL_JOINT_POSITION_LIMIT) early enough to brake before the limit; a twist that cannot follow
  its Cartesian reference (workspace boundary) is aborted with CONTROL_OUTSIDE_WORKSPACE.
- Safety: planned motions are time-scaled at planning time so the tool speed stays below
  ``speed_limit`` (Cartesian plans are slowed locally where joint speed limits bind); online
  references (twist, joint speeds, low level) go through a governor that scales the joint
  velocity of the next control block so the tool speed at its start and predicted end stays below
  0.98 ``speed_limit``.
- Online control: generators run every ``online_control_steps`` physics steps (default 8,
  125 Hz); in between, the reference joint velocity ramps linearly to the new value (no steps in
  the commanded velocity). Waypoint plans made by ``validate_waypoints`` are reused by
  ``play_waypoints`` for the same list from the same state.
- Speed: a state that tracks its reference exactly jumps along it (see :mod:`.dynamics`), so a
  planned motion costs O(1) per ``step(n)`` call and an online one O(1) per control block.
- Angles: joint angles in and out are degrees; inputs may be wrapped to [0, 360) (each maps to the
  unique equivalent inside the joint limits); outputs are continuous.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from .dynamics import JointDynamics
from .kinematics import IKError, Kinematics, pose_to_se3
from .model import (
    HOME_DEG,
    JOINT_ACCEL_LIMITS_DEG_S2,
    JOINT_SPEED_LIMITS_DEG_S,
    RETRACT_DEG,
    ZERO_DEG,
    build_model,
)
from .motion import (
    AngularWaypoint,
    CartesianWaypoint,
    JointVelocityGenerator,
    Limits,
    LowLevelGenerator,
    MotionError,
    PlannedMotion,
    TwistGenerator,
    plan_angular_waypoints,
    plan_cartesian_line,
    plan_cartesian_waypoints,
    plan_joint_motion,
)
from neucf_hw.geometry import CARTESIAN_ACCEL_M_S2, SPEED_LIMIT_M_S, TableFrame

from .planar import DEFAULT_TABLE, start_joints_deg
from .snapshot import ArmSnapshot
from .zones import ABORT_SUB_CODE, BRAKE_MARGIN_M, TRAJECTORY_INFO, ZoneGuard, brake_index, stop_distance, stop_time

log = logging.getLogger(__name__)

__all__ = ["RobotConfig", "MotionEvent", "MotionError", "IKError", "ArmSim", "DEFAULT_ACTIONS_DEG"]

#: Kortex default actions (name -> joint angles, degrees).
DEFAULT_ACTIONS_DEG = {"Retract": RETRACT_DEG.copy(), "Home": HOME_DEG.copy(), "Zero": ZERO_DEG.copy()}


@dataclass
class RobotConfig:
    speed_limit: float = SPEED_LIMIT_M_S  # m/s, tool linear speed, never exceeded
    #: deg/s, tool angular speed limit: Kinova's ROS simulation twist limit 0.85 rad/s.
    angular_speed_limit: float = 48.7
    linear_accel: float = CARTESIAN_ACCEL_M_S2  # m/s^2, twists, stops and Cartesian reaches
    angular_accel: float = 90.0  # deg/s^2 (our choice)
    jerk_factor: float = 10.0  # jerk limit = factor * acceleration limit (1/s)
    physics_dt: float = 0.001
    start_joints_deg: tuple | None = None  # None: the planar start pose (tool down at W (26, 4))
    table_to_base: TableFrame = field(default_factory=lambda: DEFAULT_TABLE)
    #: Joint speed of reach_joint_angles without a constraint (Kinova's ROS simulation: 0.5 rad/s).
    default_joint_speed_deg_s: float = 28.65
    joint_speed_limits_deg_s: tuple = tuple(JOINT_SPEED_LIMITS_DEG_S)
    joint_accel_limits_deg_s2: tuple = tuple(JOINT_ACCEL_LIMITS_DEG_S2)
    controller_omega: float = 60.0  # rad/s, PD bandwidth of the joint controller
    #: Online references (twists, joint speeds, low-level commands, stops) are recomputed every
    #: this many physics steps (8: 125 Hz); in between the reference velocity ramps linearly to
    #: the new value. 1 = every step.
    online_control_steps: int = 8


@dataclass(frozen=True)
class MotionEvent:
    kind: str  # "start" | "end" | "abort"
    motion_id: int
    abort_sub_code: str | None = None
    message: str = ""
    info: str | None = None  # a TrajectoryInfoType name, e.g. ENTERING_PROTECTION_ZONE


def _vec(values, n: int, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise MotionError("CONTROL_ACTUATOR_COUNT_MISMATCH" if n == 6 and "joint" in what else "INVALID_PARAM",
                          f"{what} needs {n} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise MotionError("INVALID_PARAM", f"{what} has non-finite values")
    return arr


@functools.lru_cache(maxsize=1024)
def _block_coefficients(dt: float, L: int, t0: int, m: int) -> np.ndarray:
    """Online control block of L steps, velocity after step j = qd0 + (j / L) dqd: the rows
    [q, qd after step t0+m; q, qd before it] = coefficients @ [q after step t0; qd0; dqd]."""
    s = dt * (m * t0 + 0.5 * m * (m + 1)) / L
    c_end = (t0 + m) / L
    coef = np.array([[1.0, dt * m, s], [0.0, 1.0, c_end],
                     [1.0, dt * (m - 1), s - dt * c_end], [0.0, 1.0, c_end - 1.0 / L]])
    coef.flags.writeable = False
    return coef


class ArmSim:
    """One emulated arm. Thread-safe: every public method takes the same lock."""

    SETTLE_Q = 1e-8
    SETTLE_QD = 1e-7
    TORQUE_STRIDE = 8  # fast path: torques checked every this many steps of a plan

    def __init__(self, config: RobotConfig | None = None) -> None:
        self.config = cfg = config if config is not None else RobotConfig()
        if cfg.speed_limit <= 0 or cfg.angular_speed_limit <= 0 or cfg.linear_accel <= 0:
            raise ValueError("speed/acceleration limits must be positive")
        self.model = build_model()
        self.kin = Kinematics(self.model)
        self.dt = cfg.physics_dt
        qd_max = np.radians(cfg.joint_speed_limits_deg_s)
        qdd_max = np.radians(cfg.joint_accel_limits_deg_s2)
        self.lim = Limits(
            dt=self.dt, q_lower=self.kin.lower.copy(), q_upper=self.kin.upper.copy(), qd_max=qd_max,
            qdd_max=qdd_max, qddd_max=qdd_max * cfg.jerk_factor,
            lin_v=cfg.speed_limit, lin_a=cfg.linear_accel, lin_j=cfg.linear_accel * cfg.jerk_factor,
            ang_v=np.radians(cfg.angular_speed_limit), ang_a=np.radians(cfg.angular_accel),
            ang_j=np.radians(cfg.angular_accel) * cfg.jerk_factor,
        )
        if cfg.start_joints_deg is None:
            q0 = np.radians(start_joints_deg(cfg.table_to_base))
        else:
            q0 = self._joint_target(cfg.start_joints_deg)
        self.dyn = JointDynamics(self.model, q0, self.dt, cfg.controller_omega)
        self.dyn.set_speed_limits(np.minimum(self.dyn.vmax, qd_max))
        #: Reference state [q, qd] (q_ref, qd_ref are views), compared with the physics state.
        self._x_ref = np.concatenate([q0, np.zeros(6)])
        self.q_ref = self._x_ref[:6]
        self.qd_ref = self._x_ref[6:]
        self.qdd_ref = np.zeros(6)
        self._lock = threading.RLock()
        self._listeners: list[Callable[[MotionEvent], None]] = []
        self._gen: object | None = None
        self._kind: str | None = None
        self._id: int | None = None
        self._next_id = 1
        self._steps = 0
        self.in_fault = False
        self.low_level = False
        self._brake_time = 1.0 / cfg.jerk_factor  # extra stopping time from the jerk limit
        #: Online generators (twist, joint speeds, low level, stops) run every ``_ctl_steps`` steps.
        self._ctl_steps = max(1, int(cfg.online_control_steps))
        self._ctl_dt = self._ctl_steps * self.dt
        self._ctl_lim = replace(self.lim, dt=self._ctl_dt)
        self._online_dqd = 4.0 * qdd_max * self._ctl_dt  # bound on online reference accelerations
        self._plan_cache: tuple | None = None  # (key, limits, plan) of the last validated waypoint list
        self.zone_guard = ZoneGuard()  # protection zones the tool is kept out of (see .zones)
        self._tick = 0  # steps done in the current online control block
        self._blk_len = self._ctl_steps
        self._blk_w = np.zeros((3, 6))  # rows: scratch (q), block start velocity, its change
        self._blk_qd0 = self._blk_w[1]  # reference velocity at the block start
        self._blk_dqd = self._blk_w[2]  # its change over the block
        self._zero = np.zeros(6)
        # Worst-case braking distance from full joint speed (used as a cheap pre-test).
        margin = qd_max**2 / (2 * qdd_max) + qd_max * (self._brake_time + self._ctl_dt) + 2e-3
        self._near_lo = (self.lim.q_lower + margin).tolist()
        self._near_hi = (self.lim.q_upper - margin).tolist()
        self._inv_qd_max = (1.0 / qd_max).tolist()
        self._inv_online_dqd = (1.0 / self._online_dqd).tolist()

    # -- properties --------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._steps * self.dt

    @property
    def busy(self) -> bool:
        return self._gen is not None and self._kind != "low_level"

    @property
    def active_motion_id(self) -> int | None:
        return self._id

    @property
    def joint_limits_deg(self) -> np.ndarray:
        return np.degrees(np.stack([self.lim.q_lower, self.lim.q_upper], axis=1))

    @property
    def joint_speed_limits_deg_s(self) -> np.ndarray:
        return np.degrees(self.lim.qd_max)

    @property
    def joint_accel_limits_deg_s2(self) -> np.ndarray:
        return np.degrees(self.lim.qdd_max)

    def set_speed_limit(self, value: float) -> None:
        """New tool linear speed limit (m/s) for motions commanded from now on; the running
        online motion's governor uses it at once."""
        v = float(value)
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"speed limit must be positive, got {value}")
        with self._lock:
            self.lim = replace(self.lim, lin_v=v)
            self._ctl_lim = replace(self._ctl_lim, lin_v=v)
            self.config.speed_limit = v
            self._plan_cache = None

    # -- state -------------------------------------------------------------------------------
    def joint_positions_deg(self) -> np.ndarray:
        return np.degrees(self.dyn.q)

    def joint_velocities_deg(self) -> np.ndarray:
        return np.degrees(self.dyn.qd)

    def joint_torques(self) -> np.ndarray:
        return np.array(self.dyn.tau)

    def snapshot(self) -> ArmSnapshot:
        """A copy of the state (see :mod:`.snapshot`), safe to read from any thread."""
        with self._lock:
            dyn = self.dyn
            return ArmSnapshot(self.time, dyn.q.copy(), dyn.qd.copy(), np.array(dyn.tau), self.q_ref.copy())

    def tool_pose(self) -> np.ndarray:
        with self._lock:
            return self.kin.tool_pose(self.dyn.q)

    def tool_twist(self) -> np.ndarray:
        with self._lock:
            tw = self.kin.jacobian(self.dyn.q) @ self.dyn.qd
        tw[3:] = np.degrees(tw[3:])
        return tw

    def tool_speed(self) -> float:
        with self._lock:
            return float(np.linalg.norm(self.kin.jacobian(self.dyn.q)[:3] @ self.dyn.qd))

    def commanded_tool_pose(self) -> np.ndarray:
        with self._lock:
            return self.kin.tool_pose(self.q_ref)

    def forward_kinematics(self, q_deg) -> np.ndarray:
        with self._lock:
            return self.kin.tool_pose(np.radians(_vec(q_deg, 6, "joint angles")))

    def inverse_kinematics(self, pose, guess_deg=None) -> np.ndarray:
        """Joint angles (deg) for a tool pose; raises IKError."""
        target = pose_to_se3(_vec(pose, 6, "pose"))
        guess = self.q_ref if guess_deg is None else self._joint_target(guess_deg, check=False)
        with self._lock:
            return np.degrees(self.kin.ik(target, guess=guess))

    # -- events ------------------------------------------------------------------------------
    def add_listener(self, fn: Callable[[MotionEvent], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[MotionEvent], None]) -> None:
        with self._lock:
            self._listeners.remove(fn)

    def _emit(self, kind: str, mid: int, sub: str | None = None, msg: str = "", info: str | None = None) -> None:
        ev = MotionEvent(kind, mid, sub, msg, info)
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:  # a broken listener must not break the physics
                log.exception("motion listener failed on %s", ev)

    # -- simulation --------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (n * physics_dt seconds).

        Fast path: while the state tracks its reference exactly (see :mod:`.dynamics`), a run of
        steps along a precomputed plan, or the rest of an online control block, is one jump to its
        end state; otherwise every step is simulated.
        """
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        with self._lock:
            dyn = self.dyn
            q_ref, qd_ref, qdd_ref, zero = self.q_ref, self.qd_ref, self.qdd_ref, self._zero
            i = 0
            while i < n:
                gen = self._gen
                if gen is None:
                    if np.abs(dyn.q - q_ref).max() < self.SETTLE_Q and np.abs(dyn.qd).max() < self.SETTLE_QD:
                        self._steps += n - i  # at rest: nothing moves
                        return
                    dyn.step(q_ref, zero, zero)
                    self._steps += 1
                    i += 1
                    continue
                if type(gen) is PlannedMotion:
                    k = gen.k
                    m = min(n - i, gen.n - k)
                    if gen.brake_at is not None:  # a protection zone ahead
                        if k >= gen.brake_at:
                            self._zone_brake(gen.brake_zone)
                            continue
                        m = min(m, gen.brake_at - k)
                    self._follow_plan(gen, k, m)
                    gen.k = k + m
                    self._steps += m
                    i += m
                    last = k + m - 1
                    q_ref[:] = gen.q[last]
                    qd_ref[:] = gen.qd[last]
                    qdd_ref[:] = gen.qdd[last]
                    if gen.k >= gen.n:
                        qd_ref[:] = 0.0
                        qdd_ref[:] = 0.0
                        self._finish()
                    continue
                # Online generator: a new joint velocity every control block; the reference
                # velocity ramps linearly to it over the block.
                if self._tick == 0:
                    qd_next = self._online_update(gen)
                    # A generator that ended or was replaced (abort -> stop) moves in one step.
                    self._blk_len = self._ctl_steps if self._gen is gen else 1
                    self._blk_qd0[:] = qd_ref
                    np.subtract(qd_next, qd_ref, out=self._blk_dqd)
                    np.multiply(self._blk_dqd, 1.0 / (self._blk_len * self.dt), out=qdd_ref)
                m = min(n - i, self._blk_len - self._tick)
                self._follow_block(m)
                self._steps += m
                i += m
                if self._tick >= self._blk_len:
                    self._tick = 0

    def _follow_plan(self, gen: PlannedMotion, k: int, m: int) -> None:
        """Physics for steps k .. k+m-1 of a planned motion."""
        dyn = self.dyn
        qn, qdn, qdd = gen.q_now, gen.qd_now, gen.qdd
        if dyn.on_reference(qn[k], qdn[k]):
            last = k + m - 1
            tau = dyn.reference_torque(qn[last], qdn[last], qdd[last])
            j = last - self.TORQUE_STRIDE
            while tau is not None and j >= k:
                if dyn.reference_torque(qn[j], qdn[j], qdd[j]) is None:
                    tau = None
                j -= self.TORQUE_STRIDE
            if tau is not None:
                dyn.jump(gen.q[last], gen.qd[last], tau)
                return
        step = dyn.step
        for j in range(k, k + m):
            step(qn[j], qdn[j], qdd[j])

    def _follow_block(self, m: int) -> None:
        """Reference and physics for the next ``m`` steps of the current online block: after step
        j of the block the reference velocity is qd0 + (j / L) dqd, and q integrates it."""
        dyn, dt, L, t0 = self.dyn, self.dt, self._blk_len, self._tick
        q_ref, qd_ref, qdd_ref = self.q_ref, self.qd_ref, self.qdd_ref
        self._tick = t0 + m
        if dyn.on_reference(q_ref, qd_ref):
            # End state and the state before the last step, as rows of C @ [q_ref; qd0; dqd].
            w = self._blk_w
            w[0] = q_ref
            r = np.dot(_block_coefficients(dt, L, t0, m), w)
            tau = dyn.reference_torque(r[2], r[3], qdd_ref)
            if tau is not None:
                dyn.jump(r[0], r[1], tau)
                self._x_ref[:] = dyn.x  # bit-identical reference and state
                return
        qd0, dqd = self._blk_qd0, self._blk_dqd
        for j in range(t0 + 1, t0 + m + 1):
            dyn.step(q_ref, qd_ref, qdd_ref)
            np.multiply(dqd, j / L, out=qd_ref)
            qd_ref += qd0
            q_ref += dt * qd_ref

    def _online_update(self, gen) -> np.ndarray:
        """Next reference joint velocity of an online generator, after the governors.

        Hot path (once per control block): reductions over 6-vectors run on Python lists, which
        is cheaper than numpy's per-call overhead at this size.
        """
        lim = self.lim
        q_ref, qd_ref = self.q_ref, self.qd_ref
        qd = gen.qd_next(q_ref)
        scale = 1.0
        # Governor 1: joint speeds.
        r = max([abs(a) * b for a, b in zip(qd.tolist(), self._inv_qd_max)])
        if r > 1.0:
            scale = 1.0 / r
            qd *= scale
        # Governor 2: tool linear speed at the start and (predicted) end of the control block;
        # within the block the reference velocity moves linearly from qd_ref to qd.
        jac = gen.jac if gen.cartesian else self.kin.jacobian(q_ref)
        vx, vy, vz = (jac[:3] @ qd).tolist()
        v = math.sqrt(vx * vx + vy * vy + vz * vz)
        vmax = 0.98 * lim.lin_v
        if v > 0.9 * vmax:
            q_end = q_ref + (0.5 * self._ctl_dt) * (qd_ref + qd)
            vx, vy, vz = (self.kin.jacobian(q_end)[:3] @ qd).tolist()
            v = max(v, math.sqrt(vx * vx + vy * vy + vz * vz))
        if v > vmax:
            qd *= vmax / v
            scale *= vmax / v
        if gen.cartesian:
            gen.commit(scale)
        # Bound the reference acceleration (keeps torques feasible); the speed limits still hold
        # since the old and the new velocity both satisfy them.
        dqd = qd - qd_ref
        big = max([abs(a) * b for a, b in zip(dqd.tolist(), self._inv_online_dqd)])
        if big > 1.0:
            qd = qd_ref + dqd / big
        kind = self._kind
        if kind == "low_level":
            gen.sync(qd)
            return qd
        if kind != "stop" and self._must_brake(gen, qd, scale):
            return qd_ref.copy()
        if gen.at_rest:
            self._finish()
            return np.zeros(6)
        return qd

    def _must_brake(self, gen, qd: np.ndarray, scale: float) -> bool:
        """Abort and brake an online motion heading into a joint limit, a protection zone or the
        workspace boundary (a twist its Cartesian reference cannot follow)."""
        lim, q = self.lim, self.q_ref
        if self._near_limits():
            dist = np.where(qd > 0, lim.q_upper - q, q - lim.q_lower)
            need = qd * qd / (2.0 * lim.qdd_max) + np.abs(qd) * (self._brake_time + self._ctl_dt) + 1e-3
            hit = (np.abs(qd) > 1e-9) & (dist < need)
            if hit.any():
                self._abort_and_stop("CONTROL_JOINT_POSITION_LIMIT",
                                     f"joint(s) {np.nonzero(hit)[0].tolist()} at their limit")
                return True
        if self.zone_guard.zones:
            zone = self._online_zone_hit(gen, qd, scale)
            if zone is not None:
                self._zone_brake(zone)
                return True
        if gen.cartesian:
            ex, ey, ez = gen.error[:3].tolist()
            if ex * ex + ey * ey + ez * ez > 1e-4:
                self._abort_and_stop("CONTROL_OUTSIDE_WORKSPACE", "twist reached the workspace boundary")
                return True
        return False

    def _near_limits(self) -> bool:
        """Cheap pre-test: could any joint reach its limit within the worst-case braking distance?"""
        for a, lo, hi in zip(self.q_ref.tolist(), self._near_lo, self._near_hi):
            if a < lo or a > hi:
                return True
        return False

    def _finish(self) -> None:
        mid = self._id
        self._gen, self._kind, self._id = None, None, None
        if mid is not None:
            self._emit("end", mid)

    def _abort_current(self, sub: str, msg: str, info: str | None = None) -> None:
        mid = self._id
        self._id = None
        if mid is not None:
            self._emit("abort", mid, sub, msg, info)

    def _stop_generator(self, cartesian: bool):
        if cartesian:
            return TwistGenerator(self.kin, self._ctl_lim, self.q_ref, self.qd_ref)
        return JointVelocityGenerator(self._ctl_lim, self.qd_ref, np.zeros(6))

    def _abort_and_stop(self, sub: str, msg: str, info: str | None = None) -> None:
        cart = bool(getattr(self._gen, "cartesian", False))
        self._abort_current(sub, msg, info)
        self._gen, self._kind = self._stop_generator(cart), "stop"
        self._tick = 0

    # -- protection zones (geometry and rules in .zones) ---------------------------------------
    def _zone_brake(self, zone_id: int) -> None:
        self._abort_and_stop(ABORT_SUB_CODE, f"protection zone {zone_id} reached", TRAJECTORY_INFO)
        self.zone_guard.report(zone_id, "REACHED")

    def _stop_distance(self, speed, qd_rows: np.ndarray, cartesian: bool):
        """Tool stopping distance from ``speed`` (m/s): Cartesian motions brake along their path at the
        linear limits; joint motions stop all joints together in the slowest joint's stopping time."""
        if cartesian:
            return stop_distance(speed, self.lim.lin_a, self.lim.lin_j)
        t = stop_time(np.atleast_2d(qd_rows), self.lim.qdd_max, self.lim.qddd_max).max(axis=1)
        return 0.5 * np.abs(speed) * (t if np.ndim(speed) else float(t[0]))

    def _online_zone_hit(self, gen, qd: np.ndarray, scale: float) -> int | None:
        """A zone the motion must brake for now: checked once per control block, so the tool may
        cover one more block before braking starts (``speed * ctl_dt``)."""
        if gen.cartesian:  # the Cartesian reference the twist moves along, at the governors' scale
            p, v = self.kin.tool_se3(self.q_ref).translation, gen.v[:3] * scale
        else:
            p, v = self.kin.tool_se3(self.q_ref).translation, self.kin.jacobian(self.q_ref)[:3] @ qd
        speed = float(np.linalg.norm(v))
        reach = self._stop_distance(speed, qd, gen.cartesian) + speed * self._ctl_dt + BRAKE_MARGIN_M
        return self.zone_guard.heading_into(p, v, float(reach))

    def _plan_zone_brake(self, plan: PlannedMotion, stride: int = 4) -> None:
        """Mark where ``plan`` must brake to stop before its first entry into a zone."""
        idx = np.unique(np.r_[np.arange(0, plan.n, stride), plan.n - 1])
        points = np.array([self.kin.tool_se3(plan.q_now[k]).translation for k in idx])
        entry = self.zone_guard.first_entry(points)
        if entry is None:
            return
        k, zone_id = entry
        rows = plan.qd_now[idx[:k + 1]]
        j = brake_index(points, stride * self.dt, k, lambda v: self._stop_distance(v, rows, plan.cartesian))
        plan.brake_at, plan.brake_zone = int(idx[j]), zone_id

    # -- commands ----------------------------------------------------------------------------
    def _check_ready(self, high_level: bool = True) -> None:
        if self.in_fault:
            raise MotionError("ROBOT_IN_FAULT", "the arm is in fault (emergency stop); clear faults first")
        if high_level and self.low_level:
            raise MotionError("WRONG_SERVOING_MODE", "the arm is in low-level servoing")

    def _start(self, gen, kind: str) -> int:
        self._tick = 0
        if type(gen) is PlannedMotion:
            gen.brake_at = gen.brake_zone = None
            if self.zone_guard.zones:
                self._plan_zone_brake(gen)
        mid = self._next_id
        self._next_id += 1
        self._abort_current("SUB_ERROR_NONE", f"replaced by motion {mid}")
        self._gen, self._kind, self._id = gen, kind, mid
        self._emit("start", mid)
        return mid

    def _joint_target(self, q_deg, check: bool = True) -> np.ndarray:
        q = _vec(q_deg, 6, "joint angles")
        q = (q + 180.0) % 360.0 - 180.0
        q = np.radians(q)
        if check:
            bad = np.nonzero((q < self.lim.q_lower - 1e-9) | (q > self.lim.q_upper + 1e-9))[0]
            if bad.size:
                raise MotionError("CONTROL_JOINT_POSITION_LIMIT",
                                  f"joint(s) {bad.tolist()} target outside the limits {np.round(self.joint_limits_deg[bad], 1).tolist()}")
        return q

    def _speed(self, value, limit: float, what: str) -> float:
        v = float(value)
        if not np.isfinite(v) or v <= 0:
            raise MotionError("CONTROL_INVALID_SPEED", f"{what} must be positive, got {value}")
        if v > limit * (1 + 1e-9):
            raise MotionError("CONTROL_LARGE_SPEED", f"{what} {v} above the limit {limit}")
        return v

    def _duration(self, value) -> float | None:
        if value is None or value == 0:
            return None
        d = float(value)
        if not np.isfinite(d) or d < 0:
            raise MotionError("CONTROL_INVALID_DURATION", f"duration must be >= 0, got {value}")
        return d

    def reach_joint_angles(self, q_deg, speed_deg_s=None, duration_s=None) -> int:
        """Joint-space reach (Ruckig); ``speed_deg_s`` caps every joint's speed; ``duration_s`` is met exactly."""
        with self._lock:
            self._check_ready()
            q1 = self._joint_target(q_deg)
            vmax = self.lim.qd_max.copy()
            if speed_deg_s is not None and speed_deg_s != 0:
                s = self._speed(speed_deg_s, float(np.degrees(self.lim.qd_max.min())), "joint speed (deg/s)")
                vmax = np.minimum(vmax, np.radians(s))
            elif duration_s in (None, 0):
                vmax = np.minimum(vmax, np.radians(self.config.default_joint_speed_deg_s))
            plan = plan_joint_motion(self.kin, self.lim, self.q_ref, self.qd_ref, self.qdd_ref, q1, vmax,
                                     self._duration(duration_s))
            return self._start(plan, "reach")

    def run_default_action(self, name: str) -> int:
        """"Retract" | "Home" | "Zero"."""
        if name not in DEFAULT_ACTIONS_DEG:
            raise ValueError(f"unknown default action {name!r}; known: {sorted(DEFAULT_ACTIONS_DEG)}")
        return self.reach_joint_angles(DEFAULT_ACTIONS_DEG[name])

    def reach_pose(self, pose, translation_speed=None, orientation_speed=None, duration_s=None) -> int:
        """Straight-line Cartesian reach. Speeds: m/s and deg/s (default: the limits)."""
        with self._lock:
            self._check_ready()
            target = pose_to_se3(_vec(pose, 6, "pose"))
            v = self.config.speed_limit if translation_speed in (None, 0) else self._speed(
                translation_speed, self.config.speed_limit, "translation speed (m/s)")
            w = self.config.angular_speed_limit if orientation_speed in (None, 0) else self._speed(
                orientation_speed, self.config.angular_speed_limit, "orientation speed (deg/s)")
            plan = plan_cartesian_line(self.kin, self.lim, self.q_ref, self.qd_ref, target, v, np.radians(w),
                                       self._duration(duration_s))
            return self._start(plan, "reach")

    def _parse_waypoints(self, waypoints: list, kind: str):
        if kind not in ("cartesian", "angular"):
            raise ValueError(f"kind must be 'cartesian' or 'angular', got {kind!r}")
        if not waypoints:
            raise MotionError("INVALID_PARAM", "empty waypoint list")
        out = []
        for w in waypoints:
            if kind == "cartesian":
                out.append(w if isinstance(w, CartesianWaypoint) else CartesianWaypoint(pose=w))
            else:
                out.append(w if isinstance(w, AngularWaypoint) else AngularWaypoint(angles_deg=w))
        return out

    def validate_waypoints(self, waypoints: list, kind: str = "cartesian",
                           use_optimal_blending: bool = False) -> list[tuple[int, str, str]]:
        """Problems as (index, sub_code name, message); empty list = valid.

        The plan made here is kept: ``play_waypoints`` with the same list from the same state
        (arm not moved, same limits; for angular lists the same ``use_optimal_blending``) starts
        it without planning again."""
        with self._lock:
            return self._check_waypoints(waypoints, kind, use_optimal_blending)[0]

    def _check_waypoints(self, waypoints: list, kind: str, blend: bool):
        """(problems, plan or None)."""
        problems: list[tuple[int, str, str]] = []
        try:
            wps = self._parse_waypoints(waypoints, kind)
        except MotionError as err:
            return [(-1, err.sub_code, err.message)], None
        guess = self.q_ref
        for i, w in enumerate(wps):
            try:
                if kind == "cartesian":
                    target = pose_to_se3(_vec(w.pose, 6, "pose"))
                    if w.blending_radius < 0:
                        raise MotionError("INVALID_PARAM", "negative blending radius")
                    if w.max_linear_speed is not None:
                        self._speed(w.max_linear_speed, self.config.speed_limit, "linear speed (m/s)")
                    if w.max_angular_speed is not None:
                        self._speed(w.max_angular_speed, self.config.angular_speed_limit, "angular speed (deg/s)")
                    guess = self.kin.ik(target, guess=guess)
                else:
                    guess = self._joint_target(w.angles_deg)
                    self._duration(w.duration_s)
            except (MotionError, IKError, ValueError) as err:
                sub = getattr(err, "sub_code", "INVALID_PARAM")
                problems.append((i, sub, getattr(err, "message", str(err))))
        if problems:
            return problems, None
        key = self._plan_key(wps, kind, blend)
        cache = self._plan_cache
        if cache is not None and cache[0] == key and cache[1] is self.lim:  # limits are replaced, not mutated
            return [], cache[2]
        try:
            plan = self._plan_waypoints(wps, kind, blend)
        except MotionError as err:
            return [(-1, err.sub_code, err.message)], None
        self._plan_cache = (key, self.lim, plan)
        return [], plan

    def _plan_key(self, wps, kind: str, blend: bool) -> tuple:
        """Everything a waypoint plan depends on (the cache key)."""
        if kind == "cartesian":
            items = tuple((tuple(float(v) for v in w.pose), float(w.blending_radius), w.max_linear_speed,
                           w.max_angular_speed) for w in wps)
            blend = False  # Cartesian lists blend by their radii
        else:
            items = tuple((tuple(float(v) for v in w.angles_deg), w.duration_s) for w in wps)
        return (kind, bool(blend), items, self._x_ref.tobytes(), self.qdd_ref.tobytes(),
                self.config.speed_limit, self.config.angular_speed_limit, self.config.default_joint_speed_deg_s)

    def _plan_waypoints(self, wps, kind: str, blend: bool) -> PlannedMotion:
        if np.any(np.abs(self.qd_ref) > 1e-9):
            raise MotionError("CONTROL_WRONG_STARTING_SPEED", "waypoint lists start from rest; stop first")
        if kind == "cartesian":
            targets = [pose_to_se3(_vec(w.pose, 6, "pose")) for w in wps]
            speeds = [
                (w.max_linear_speed or self.config.speed_limit, np.radians(w.max_angular_speed or self.config.angular_speed_limit))
                for w in wps
            ]
            radii = [w.blending_radius for w in wps]
            return plan_cartesian_waypoints(self.kin, self.lim, self.q_ref, targets, speeds, radii)
        targets = [self._joint_target(w.angles_deg) for w in wps]
        durations = [self._duration(w.duration_s) for w in wps]
        # The default joint speed applies to waypoints without a duration; a duration is met
        # within the hard limits (as reach_joint_angles does).
        default = np.minimum(self.lim.qd_max, np.radians(self.config.default_joint_speed_deg_s))
        speeds = [default if d is None else self.lim.qd_max for d in durations]
        return plan_angular_waypoints(self.kin, self.lim, self.q_ref, targets, durations, speeds, blend)

    def play_waypoints(self, waypoints: list, kind: str = "cartesian", use_optimal_blending: bool = False) -> int:
        """Cartesian waypoints blend by their ``blending_radius``; angular ones blend with
        ``use_optimal_blending``. Raises MotionError with the first problem. Plans once (or not at
        all after ``validate_waypoints`` of the same list from the same state)."""
        with self._lock:
            self._check_ready()
            problems, plan = self._check_waypoints(waypoints, kind, use_optimal_blending)
            if problems:
                i, sub, msg = problems[0]
                raise MotionError(sub, f"waypoint {i}: {msg}")
            self._plan_cache = None  # a started plan is consumed
            return self._start(plan, "reach")

    def set_twist(self, linear_m_s, angular_deg_s, frame: str = "base") -> int:
        """Tool twist; clamped to the linear / angular limits (direction kept)."""
        with self._lock:
            self._check_ready()
            lin = _vec(linear_m_s, 3, "linear velocity")
            ang = np.radians(_vec(angular_deg_s, 3, "angular velocity"))
            if frame == "tool":
                rot = self.kin.tool_se3(self.q_ref).rotation
                lin, ang = rot @ lin, rot @ ang
            elif frame != "base":
                raise ValueError(f"frame must be 'base' or 'tool', got {frame!r}")
            nl, na = np.linalg.norm(lin), np.linalg.norm(ang)
            if nl > self.lim.lin_v:
                lin *= self.lim.lin_v / nl
            if na > self.lim.ang_v:
                ang *= self.lim.ang_v / na
            twist = np.concatenate([lin, ang])
            if self._kind == "twist" and isinstance(self._gen, TwistGenerator):
                self._gen.set_target(twist)
                return self._id or 0
            if not np.any(twist):
                return 0
            gen = TwistGenerator(self.kin, self._ctl_lim, self.q_ref, self.qd_ref)
            gen.set_target(twist)
            return self._start(gen, "twist")

    def set_joint_speeds(self, speeds_deg_s) -> int:
        """Joint velocities (deg/s); scaled down uniformly if any exceeds its limit."""
        with self._lock:
            self._check_ready()
            qd = np.radians(_vec(speeds_deg_s, 6, "joint speeds"))
            r = float(np.max(np.abs(qd) / self.lim.qd_max))
            if r > 1.0:
                qd /= r
            if self._kind == "joint_speeds" and isinstance(self._gen, JointVelocityGenerator):
                self._gen.set_target(qd)
                return self._id or 0
            if not np.any(qd):
                return 0
            gen = JointVelocityGenerator(self._ctl_lim, self.qd_ref, np.zeros(6))
            gen.set_target(qd)
            return self._start(gen, "joint_speeds")

    def stop(self) -> None:
        """Decelerate to rest within the limits (Cartesian motions along their path)."""
        with self._lock:
            if self._gen is None or self._kind == "stop":
                return
            if self._kind == "low_level":
                self._gen, self._kind = self._stop_generator(False), "stop"
                self._tick = 0
                return
            self._abort_and_stop("CONTROL_MANUAL_STOP", "stopped")

    def estop(self) -> None:
        """Halt now; refuse motions until clear_faults()."""
        with self._lock:
            self._abort_current("ROBOT_IN_EMERGENCY_STOP", "emergency stop")
            self._gen, self._kind = None, None
            self.dyn.halt()
            self.q_ref[:] = self.dyn.q
            self.qd_ref[:] = 0.0
            self.qdd_ref[:] = 0.0
            self.in_fault = True
            self.low_level = False

    def clear_faults(self) -> None:
        with self._lock:
            self.in_fault = False

    def set_low_level(self, on: bool) -> None:
        with self._lock:
            if on:
                self._check_ready(high_level=False)
                if self.low_level:
                    return
                self._abort_current("LOW_LEVEL_SERVOING", "low-level servoing started")
                self._gen = LowLevelGenerator(self._ctl_lim, self.q_ref, self.qd_ref)
                self._kind, self._id = "low_level", None
                self.low_level = True
            elif self.low_level:
                self.low_level = False
                self._gen, self._kind = self._stop_generator(False), "stop"
                self._tick = 0

    def low_level_command(self, q_deg) -> None:
        """Joint position command (deg; wrapped angles are unwrapped near the reference)."""
        with self._lock:
            self._check_ready(high_level=False)
            if not self.low_level or not isinstance(self._gen, LowLevelGenerator):
                raise MotionError("WRONG_SERVOING_MODE", "low-level commands need low-level servoing")
            q = np.radians(_vec(q_deg, 6, "joint angles"))
            q = self.q_ref + (q - self.q_ref + np.pi) % (2 * np.pi) - np.pi
            self._gen.command(q, self.time)

    # -- planar helpers ------------------------------------------------------------------------
    def table_pose(self, x_cm: float, y_cm: float) -> np.ndarray:
        return self.config.table_to_base.pose(x_cm, y_cm)

    def tool_table_cm(self) -> tuple[float, float]:
        p = self.tool_pose()
        return self.config.table_to_base.to_table(p[0], p[1])
