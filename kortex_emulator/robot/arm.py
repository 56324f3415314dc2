"""``ArmSim``: the emulated Gen3-lite that the Kortex services drive.

State machine: IDLE (holding the reference) -> one :class:`.MotionKind` running with a motion id ->
IDLE on its end; ``stop()`` aborts the motion (abort event, CONTROL_MANUAL_STOP) and decelerates
(STOPPING, no id); ``estop()`` aborts, halts at once and enters FAULT until ``clear_faults()``;
``set_low_level(True)`` enters LOW_LEVEL, where only ``low_level_command`` moves the arm.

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
- Angles: joint angles in and out are degrees; inputs may be wrapped to [0, 360) (each maps to the
  unique equivalent inside the joint limits); outputs are continuous.

Where the parts live: command checks in :mod:`.validation`, planners in :mod:`.joint_plans` and
:mod:`.cartesian_plans`, waypoint plans and their cache in :mod:`.plan_cache`, online generators in
:mod:`.online`, their governor in :mod:`.governor`, abort-and-brake decisions in :mod:`.braking`,
the physics following the reference (and its fast path) in :mod:`.following`.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, replace
from typing import Callable, Literal, Union

import numpy as np

from .braking import Brake, BrakeGuard, zone_brake
from .cartesian_plans import plan_cartesian_line
from .dynamics import JointDynamics
from .following import OnlineBlock, ReferenceState, follow_plan
from .governor import SpeedGovernor
from .joint_plans import plan_joint_motion
from .kinematics import IKError, Kinematics, pose_to_se3
from .model import build_model
from .motion_types import MotionError, MotionKind, OnlineGenerator, PlannedMotion
from .online import JointVelocityGenerator, LowLevelGenerator, TwistGenerator, braking_generator
from .plan_cache import WaypointPlanCache, plan_key, plan_waypoints
from .planar import start_joints_deg
from .robot_config import RobotConfig, build_limits
from .snapshot import ArmSnapshot
from .validation import (
    Waypoint,
    WaypointProblem,
    clamped_joint_speeds,
    clamped_twist,
    joint_limits_deg,
    joint_target,
    optional_duration,
    parse_waypoints,
    reach_joint_speeds,
    reach_pose_speeds,
    vector,
    waypoint_problems,
)
from .zones import ZoneGuard

log = logging.getLogger(__name__)

__all__ = ["RobotConfig", "MotionEvent", "MotionError", "IKError", "ArmSim"]

EventKind = Literal["start", "end", "abort"]
ActiveGenerator = Union[PlannedMotion, OnlineGenerator]


@dataclass(frozen=True)
class MotionEvent:
    kind: EventKind
    motion_id: int
    abort_sub_code: str | None = None
    message: str = ""
    info: str | None = None  # a TrajectoryInfoType name, e.g. ENTERING_PROTECTION_ZONE


class ArmSim:
    """One emulated arm. Thread-safe: every public method holds the arm's lock.

    ``lock``: pass the owner's lock (``EmulatorCore`` passes its own) so that the arm and its
    owner share one lock: a thread holding it may call any method, and no lock order between
    the two can be inverted. Listeners are called with the lock held; they must not wait for
    another thread that needs it (the core's listener only queues the event)."""

    SETTLE_Q = 1e-8
    SETTLE_QD = 1e-7

    def __init__(self, config: RobotConfig | None = None, lock: threading.RLock | None = None) -> None:
        self.config = cfg = config if config is not None else RobotConfig()
        self.model = build_model()
        self.kin = Kinematics(self.model)
        self.dt = cfg.physics_dt
        self.lim = build_limits(cfg, self.kin.lower, self.kin.upper)
        if cfg.start_joints_deg is None:
            q0 = np.radians(start_joints_deg(cfg.table_to_base))
        else:
            q0 = joint_target(self.lim, cfg.start_joints_deg)
        self.dyn = JointDynamics(self.model, q0, self.dt, cfg.controller_omega)
        self.dyn.set_speed_limits(np.minimum(self.dyn.vmax, self.lim.qd_max))
        self.ref = ReferenceState(q0)
        self.q_ref, self.qd_ref, self.qdd_ref = self.ref.q, self.ref.qd, self.ref.qdd
        self._lock = lock if lock is not None else threading.RLock()
        self._listeners: list[Callable[[MotionEvent], None]] = []
        self._gen: ActiveGenerator | None = None
        self._kind: MotionKind | None = None
        self._id: int | None = None
        self._next_id = 1
        self._steps = 0
        self.in_fault = False
        self.low_level = False
        #: Online generators (twist, joint speeds, low level, stops) run every ``_ctl_steps`` steps.
        self._ctl_steps = max(1, int(cfg.online_control_steps))
        ctl_dt = self._ctl_steps * self.dt
        self._ctl_lim = replace(self.lim, dt=ctl_dt)
        self._plan_cache = WaypointPlanCache()
        self.zone_guard = ZoneGuard()  # protection zones the tool is kept out of (see .zones)
        self._governor = SpeedGovernor(self.kin, self.lim, ctl_dt)
        self._brakes = BrakeGuard(self.kin, self.lim, ctl_dt, 1.0 / cfg.jerk_factor, self.zone_guard)
        self._block = OnlineBlock(self.dyn, self.ref, self.dt, self._ctl_steps)
        self._zero = np.zeros(6)

    # -- properties --------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._steps * self.dt

    @property
    def busy(self) -> bool:
        return self._gen is not None and self._kind is not MotionKind.LOW_LEVEL

    @property
    def active_motion_id(self) -> int | None:
        return self._id

    @property
    def motion_kind(self) -> MotionKind | None:
        """What runs now (None: idle)."""
        return self._kind

    @property
    def joint_limits_deg(self) -> np.ndarray:
        return joint_limits_deg(self.lim)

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
            self._plan_cache.clear()

    # -- state -------------------------------------------------------------------------------
    def joint_positions_deg(self) -> np.ndarray:
        return np.degrees(self.dyn.q)

    def joint_velocities_deg(self) -> np.ndarray:
        return np.degrees(self.dyn.qd)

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

    def forward_kinematics(self, q_deg) -> np.ndarray:
        with self._lock:
            return self.kin.tool_pose(np.radians(vector(q_deg, 6, "joint angles")))

    def inverse_kinematics(self, pose, guess_deg=None) -> np.ndarray:
        """Joint angles (deg) for a tool pose; raises IKError."""
        target = pose_to_se3(vector(pose, 6, "pose"))
        guess = self.q_ref if guess_deg is None else joint_target(self.lim, guess_deg, check=False)
        with self._lock:
            return np.degrees(self.kin.ik(target, guess=guess))

    # -- events ------------------------------------------------------------------------------
    def add_listener(self, fn: Callable[[MotionEvent], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def _emit(self, kind: EventKind, mid: int, sub: str | None = None, msg: str = "", info: str | None = None) -> None:
        ev = MotionEvent(kind, mid, sub, msg, info)
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:  # a broken listener must not break the physics
                log.exception("motion listener failed on %s", ev)

    # -- simulation --------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (n * physics_dt seconds); see :mod:`.following` for the fast path."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        with self._lock:
            i = 0
            while i < n:
                gen = self._gen
                if gen is None:
                    i += self._hold(n - i)
                elif isinstance(gen, PlannedMotion):
                    i += self._step_plan(gen, n - i)
                else:
                    i += self._step_online(gen, n - i)

    def _hold(self, left: int) -> int:
        """Idle: hold the reference; all ``left`` steps at once when at rest on it. Steps done."""
        dyn, q_ref, zero = self.dyn, self.q_ref, self._zero
        if np.abs(dyn.q - q_ref).max() < self.SETTLE_Q and np.abs(dyn.qd).max() < self.SETTLE_QD:
            self._steps += left  # at rest: nothing moves
            return left
        dyn.step(q_ref, zero, zero)
        self._steps += 1
        return 1

    def _step_plan(self, plan: PlannedMotion, left: int) -> int:
        """Follow the plan for up to ``left`` steps, to its end or to where it brakes for a zone."""
        k = plan.k
        m = min(left, plan.n - k)
        if plan.zone_stop is not None:  # a protection zone ahead
            brake_row, zone_id = plan.zone_stop
            if k >= brake_row:
                self._brake(zone_brake(zone_id))
                return 0
            m = min(m, brake_row - k)
        follow_plan(self.dyn, plan, k, m)
        plan.k = k + m
        self._steps += m
        last = k + m - 1
        self.q_ref[:] = plan.q[last]
        self.qd_ref[:] = plan.qd[last]
        self.qdd_ref[:] = plan.qdd[last]
        if plan.k >= plan.n:
            self.qd_ref[:] = 0.0
            self.qdd_ref[:] = 0.0
            self._finish()
        return m

    def _step_online(self, gen: OnlineGenerator, left: int) -> int:
        """Up to ``left`` steps of the online block; a new joint velocity when a block is due."""
        block = self._block
        if block.tick == 0:
            qd_next = self._online_update(gen)
            # A generator that ended or was replaced (abort -> stop) moves in one step.
            block.begin(self._ctl_steps if self._gen is gen else 1, qd_next)
        m = min(left, block.length - block.tick)
        block.follow(m)
        self._steps += m
        if block.tick >= block.length:
            block.tick = 0
        return m

    def _online_update(self, gen: OnlineGenerator) -> np.ndarray:
        """Next reference joint velocity of an online generator, after the governor and the brakes."""
        q_ref, qd_ref = self.q_ref, self.qd_ref
        qd = gen.qd_next(q_ref)
        qd, scale = self._governor.limit_speeds(gen, self.lim, q_ref, qd_ref, qd)
        gen.commit(scale)
        qd = self._governor.limit_acceleration(qd_ref, qd)
        gen.sync(qd)
        if self._kind is not None and self._kind.guarded:
            brake = self._brakes.online_brake(gen, self.lim, q_ref, qd, scale)
            if brake is not None:
                self._brake(brake)
                return qd_ref.copy()
        if gen.at_rest:
            self._finish()
            return np.zeros(6)
        return qd

    # -- transitions -------------------------------------------------------------------------
    def _start(self, gen: ActiveGenerator, kind: MotionKind) -> int:
        self._block.tick = 0
        if isinstance(gen, PlannedMotion):
            self._brakes.mark_plan(gen, self.lim)
        mid = self._next_id
        self._next_id += 1
        self._abort_current("SUB_ERROR_NONE", f"replaced by motion {mid}")
        self._gen, self._kind, self._id = gen, kind, mid
        self._emit("start", mid)
        return mid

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

    def _begin_stopping(self, cartesian: bool) -> None:
        self._gen = braking_generator(self.kin, self._ctl_lim, self.q_ref, self.qd_ref, cartesian)
        self._kind = MotionKind.STOPPING
        self._block.tick = 0

    def _abort_and_stop(self, sub: str, msg: str, info: str | None = None) -> None:
        cartesian = self._gen is not None and self._gen.cartesian
        self._abort_current(sub, msg, info)
        self._begin_stopping(cartesian)

    def _brake(self, brake: Brake) -> None:
        self._abort_and_stop(brake.sub_code, brake.message, brake.info)
        if brake.zone_id is not None:
            self.zone_guard.report(brake.zone_id, "REACHED")

    def _check_ready(self, high_level: bool = True) -> None:
        if self.in_fault:
            raise MotionError("ROBOT_IN_FAULT", "the arm is in fault (emergency stop); clear faults first")
        if high_level and self.low_level:
            raise MotionError("WRONG_SERVOING_MODE", "the arm is in low-level servoing")

    # -- planned motions ---------------------------------------------------------------------
    def reach_joint_angles(self, q_deg, speed_deg_s=None, duration_s=None) -> int:
        """Joint-space reach (Ruckig); ``speed_deg_s`` caps every joint's speed; ``duration_s`` is met exactly."""
        with self._lock:
            self._check_ready()
            q1 = joint_target(self.lim, q_deg)
            vmax = reach_joint_speeds(self.lim, self.config, speed_deg_s, duration_s)
            plan = plan_joint_motion(self.kin, self.lim, self.q_ref, self.qd_ref, self.qdd_ref, q1, vmax,
                                     optional_duration(duration_s))
            return self._start(plan, MotionKind.JOINT_REACH)

    def reach_pose(self, pose, translation_speed=None, orientation_speed=None, duration_s=None) -> int:
        """Straight-line Cartesian reach. Speeds: m/s and deg/s (default: the limits)."""
        with self._lock:
            self._check_ready()
            target = pose_to_se3(vector(pose, 6, "pose"))
            v, w = reach_pose_speeds(self.config, translation_speed, orientation_speed)
            plan = plan_cartesian_line(self.kin, self.lim, self.q_ref, self.qd_ref, target, v, np.radians(w),
                                       optional_duration(duration_s))
            return self._start(plan, MotionKind.CARTESIAN_REACH)

    def validate_waypoints(self, waypoints: list, kind: str = "cartesian",
                           use_optimal_blending: bool = False) -> list[WaypointProblem]:
        """Problems as (index, sub_code name, message); empty list = valid.

        The plan made here is kept: ``play_waypoints`` with the same list from the same state
        (arm not moved, same limits; for angular lists the same ``use_optimal_blending``) starts
        it without planning again."""
        with self._lock:
            return self._check_waypoints(waypoints, kind, use_optimal_blending)[0]

    def play_waypoints(self, waypoints: list, kind: str = "cartesian", use_optimal_blending: bool = False) -> int:
        """Cartesian waypoints blend by their ``blending_radius``; angular ones blend with
        ``use_optimal_blending``. Raises MotionError with the first problem. Plans once (or not at
        all after ``validate_waypoints`` of the same list from the same state)."""
        with self._lock:
            self._check_ready()
            problems, plan = self._check_waypoints(waypoints, kind, use_optimal_blending)
            if plan is None:
                i, sub, msg = problems[0]
                raise MotionError(sub, f"waypoint {i}: {msg}")
            self._plan_cache.clear()  # a started plan is consumed
            return self._start(plan, MotionKind.WAYPOINTS)

    def _check_waypoints(self, waypoints: list, kind: str,
                         blend: bool) -> tuple[list[WaypointProblem], PlannedMotion | None]:
        """(problems, plan or None): the checks of :mod:`.validation`, then the cached or a new plan."""
        try:
            wps = parse_waypoints(waypoints, kind)
        except MotionError as err:
            return [(-1, err.sub_code, err.message)], None
        problems = waypoint_problems(self.kin, self.lim, self.config, self.q_ref, wps, kind)
        if problems:
            return problems, None
        key = plan_key(wps, kind, blend, self.ref.x, self.qdd_ref, self.config)
        plan = self._plan_cache.lookup(key, self.lim)
        if plan is not None:
            return [], plan
        try:
            plan = self._plan_waypoints(wps, kind, blend)
        except MotionError as err:
            return [(-1, err.sub_code, err.message)], None
        self._plan_cache.store(key, self.lim, plan)
        return [], plan

    def _plan_waypoints(self, wps: list[Waypoint], kind: str, blend: bool) -> PlannedMotion:
        return plan_waypoints(self.kin, self.lim, self.config, self.q_ref, self.qd_ref, wps, kind, blend)

    # -- online motions ----------------------------------------------------------------------
    def set_twist(self, linear_m_s, angular_deg_s, frame: str = "base") -> int:
        """Tool twist; clamped to the linear / angular limits (direction kept)."""
        with self._lock:
            self._check_ready()
            twist = clamped_twist(self.kin, self.lim, self.q_ref, linear_m_s, angular_deg_s, frame)
            if self._kind is MotionKind.TWIST and isinstance(self._gen, TwistGenerator):
                self._gen.set_target(twist)
                return self._id or 0
            if not np.any(twist):
                return 0
            gen = TwistGenerator(self.kin, self._ctl_lim, self.q_ref, self.qd_ref)
            gen.set_target(twist)
            return self._start(gen, MotionKind.TWIST)

    def set_joint_speeds(self, speeds_deg_s) -> int:
        """Joint velocities (deg/s); scaled down uniformly if any exceeds its limit."""
        with self._lock:
            self._check_ready()
            qd = clamped_joint_speeds(self.lim, speeds_deg_s)
            if self._kind is MotionKind.JOINT_SPEEDS and isinstance(self._gen, JointVelocityGenerator):
                self._gen.set_target(qd)
                return self._id or 0
            if not np.any(qd):
                return 0
            gen = JointVelocityGenerator(self._ctl_lim, self.qd_ref, np.zeros(6))
            gen.set_target(qd)
            return self._start(gen, MotionKind.JOINT_SPEEDS)

    def stop(self) -> None:
        """Decelerate to rest within the limits (Cartesian motions along their path)."""
        with self._lock:
            if self._gen is None or self._kind is MotionKind.STOPPING:
                return
            if self._kind is MotionKind.LOW_LEVEL:
                self._begin_stopping(False)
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
                self._kind, self._id = MotionKind.LOW_LEVEL, None
                self.low_level = True
            elif self.low_level:
                self.low_level = False
                self._begin_stopping(False)

    def low_level_command(self, q_deg) -> None:
        """Joint position command (deg; wrapped angles are unwrapped near the reference)."""
        with self._lock:
            self._check_ready(high_level=False)
            if not self.low_level or not isinstance(self._gen, LowLevelGenerator):
                raise MotionError("WRONG_SERVOING_MODE", "low-level commands need low-level servoing")
            q = np.radians(vector(q_deg, 6, "joint angles"))
            q = self.q_ref + (q - self.q_ref + np.pi) % (2 * np.pi) - np.pi
            self._gen.command(q, self.time)
