"""Cubic polynomial baseline (the paper's "Polynomial Trajectory Generator").

Time scaling s(t) = 3 t^2 / T^2 - 2 t^3 / T^3 (rest to rest), applied to x and y separately, so
the nominal path is the straight segment from the start to the goal.  Wrapped in a controller
with the same step-wise shape as NeuCF: beacon states and the measured end-effector state in,
a Cartesian velocity command (feed-forward of the plan plus a proportional correction) out.

Behaviour (the decisions the paper leaves open):

- Target selection: at the first step with a present TARGET beacon, the one nearest to the
  end-effector (Euclidean, table frame; ties broken by the lower id).  A newly appearing target
  does not pre-empt the selected one.
- Durations: the first leg takes ``first_leg_s`` (the pace setter's single-reach time) where
  given, else T; a re-plan takes the time left of the overall budget (start + T - now), at least
  ``min_segment_s``.
- Re-planning: when the selected beacon disappears or its position differs from the planned
  goal by more than ``retarget_threshold_cm``, the nearest present target (to the current
  end-effector) becomes the goal and a new cubic is planned from the current position, rest to
  rest as the paper's (``replan_from="rest"``), or from the current velocity v0 as well
  (``replan_from="velocity"``, see :func:`cubic_with_initial_velocity`).  With no present target
  left the arm comes to a smooth stop and waits.
- Stop: a present STOP beacon latches a stop (removing the stop beacon does not resume).
  From the current velocity v0 (speed u0) the command follows v(tau) = v0 (1 - tau / Ts)^2 with
  Ts = max(``stop_time_s``, 2 u0 / a_max): the velocity keeps its direction and decreases
  monotonically to zero (no reversal), the deceleration (largest at tau = 0, 2 u0 / Ts) never
  exceeds a_max = ``stop_decel_cm_s2`` and the arm travels u0 Ts / 3 further along its current
  direction.  No position correction is added while stopping (it could pull backwards).
- Speed: every segment is planned with a peak speed of at most ``plan_speed_fraction`` x
  ``max_speed_cm_s`` (1.5 D / T for a rest-to-rest cubic); if the requested duration would need
  more, the duration is stretched (x1.05 steps for the general case, closed form D * 1.5 / v for
  rest to rest).  The commanded velocity (plan + correction) is clipped to ``max_speed_cm_s``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..beacons import BeaconKind, BeaconState
from ..control import ControlOutput, EndEffectorState, Pace, Phase, register_controller
from ..geometry import SPEED_LIMIT_CM_S

log = logging.getLogger(__name__)

Vec2 = tuple[float, float]
REPLAN_FROM = ("rest", "velocity")  # a re-plan starts at rest (the paper's cubic) or from the current velocity


def cubic_time_scaling(t: float | np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dt, d2s/dt2 of the rest-to-rest cubic, clamped to [0, T] (s = 0 before, 1 after)."""
    if T <= 0:
        raise ValueError(f"duration T must be > 0, got {T}")
    tc = np.clip(np.asarray(t, dtype=float), 0.0, T)
    u = tc / T
    s = 3 * u**2 - 2 * u**3
    ds = (6 * u - 6 * u**2) / T
    dds = (6 - 12 * u) / T**2
    inside = (np.asarray(t) >= 0) & (np.asarray(t) <= T)
    return s, np.where(inside, ds, 0.0), np.where(inside, dds, 0.0)


@dataclass(frozen=True)
class CubicSegment:
    """p(tau) = p0 + v0 tau + a2 tau^2 + a3 tau^3 per axis on [0, T], then held at the goal.

    p(0) = p0, p'(0) = v0, p(T) = pf, p'(T) = 0 give
    a2 = 3 (pf - p0) / T^2 - 2 v0 / T  and  a3 = -2 (pf - p0) / T^3 + v0 / T^2.
    With v0 = 0 this is p0 + (pf - p0) s(tau), the paper's time scaling.
    """

    t0: float
    T: float
    p0: np.ndarray
    v0: np.ndarray
    pf: np.ndarray

    @property
    def a2(self) -> np.ndarray:
        return 3 * (self.pf - self.p0) / self.T**2 - 2 * self.v0 / self.T

    @property
    def a3(self) -> np.ndarray:
        return -2 * (self.pf - self.p0) / self.T**3 + self.v0 / self.T**2

    @property
    def t_end(self) -> float:
        return self.t0 + self.T

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        tau = t - self.t0
        if tau >= self.T:
            return self.pf.copy(), np.zeros(2)
        tau = max(tau, 0.0)
        p = self.p0 + self.v0 * tau + self.a2 * tau**2 + self.a3 * tau**3
        v = self.v0 + 2 * self.a2 * tau + 3 * self.a3 * tau**2
        return p, v

    def peak_speed(self, n: int = 201) -> float:
        tau = np.linspace(0.0, self.T, n)[:, None]
        v = self.v0 + 2 * self.a2 * tau + 3 * self.a3 * tau**2
        return float(np.max(np.linalg.norm(v, axis=1)))


def cubic_with_initial_velocity(
    t0: float, p0: Sequence[float], v0: Sequence[float], pf: Sequence[float], T: float,
    max_speed: float = math.inf,
) -> CubicSegment:
    """Plan a cubic segment, stretching T until its peak speed is <= max_speed."""
    if T <= 0:
        raise ValueError(f"segment duration must be > 0, got {T}")
    p0a, v0a, pfa = (np.asarray(a, dtype=float).reshape(2) for a in (p0, v0, pf))
    if np.linalg.norm(v0a) > max_speed:
        raise ValueError(f"initial speed {np.linalg.norm(v0a):.3f} above the limit {max_speed}")
    if not np.any(v0a):
        # Rest to rest: peak speed 1.5 D / T, so the stretch is closed form.
        dist = float(np.linalg.norm(pfa - p0a))
        T = max(T, 1.5 * dist / max_speed) if math.isfinite(max_speed) else T
        return CubicSegment(t0, T, p0a, v0a, pfa)
    seg = CubicSegment(t0, T, p0a, v0a, pfa)
    for _ in range(200):
        if seg.peak_speed() <= max_speed * (1 + 1e-9):
            break
        seg = CubicSegment(t0, seg.T * 1.05, p0a, v0a, pfa)
    return seg


@dataclass(frozen=True)
class StopProfile:
    """v(tau) = v0 (1 - tau/Ts)^2 on [0, Ts]: monotone deceleration to rest along v0."""

    t0: float
    Ts: float
    p0: np.ndarray
    v0: np.ndarray

    @classmethod
    def plan(cls, t0: float, p0: np.ndarray, v0: np.ndarray, max_decel: float,
             min_time: float = 0.0) -> "StopProfile":
        if max_decel <= 0:
            raise ValueError(f"stop deceleration must be > 0, got {max_decel}")
        speed = float(np.linalg.norm(v0))
        Ts = max(min_time, 2 * speed / max_decel) if speed > 0 else 0.0
        return cls(t0, Ts, np.asarray(p0, float), np.asarray(v0, float))

    @property
    def t_end(self) -> float:
        return self.t0 + self.Ts

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self.Ts <= 0:
            return self.p0.copy(), np.zeros(2)
        tau = min(max(t - self.t0, 0.0), self.Ts)
        w = 1 - tau / self.Ts
        p = self.p0 + self.v0 * self.Ts / 3 * (1 - w**3)
        return p, self.v0 * w**2


def _nearest_target(beacons: Sequence[BeaconState], pos: np.ndarray) -> Optional[BeaconState]:
    cands = [b for b in beacons if b.present and b.kind is BeaconKind.TARGET]
    if not cands:
        return None
    return min(cands, key=lambda b: (float(np.hypot(*(np.asarray(b.table_cm) - pos))), b.id))


class PolynomialController:
    """Step-wise cubic baseline; see the module docstring for the behaviour."""

    def __init__(
        self,
        duration_s: float,
        *,
        max_speed_cm_s: float = SPEED_LIMIT_CM_S,
        plan_speed_fraction: float = 0.9,
        stop_decel_cm_s2: float = 25.0,
        stop_time_s: float = 2.0,
        position_gain_per_s: float = 1.0,
        reach_tolerance_cm: float = 0.5,
        retarget_threshold_cm: float = 2.0,
        min_segment_s: float = 1.0,
        first_leg_s: Optional[float] = None,
        replan_from: str = "rest",
    ) -> None:
        for name, val in (("duration_s", duration_s), ("max_speed_cm_s", max_speed_cm_s),
                          ("stop_decel_cm_s2", stop_decel_cm_s2), ("reach_tolerance_cm", reach_tolerance_cm),
                          ("retarget_threshold_cm", retarget_threshold_cm), ("min_segment_s", min_segment_s)):
            if not (val > 0 and math.isfinite(val)):
                raise ValueError(f"{name} must be a finite number > 0, got {val}")
        if not 0 < plan_speed_fraction <= 1:
            raise ValueError(f"plan_speed_fraction must be in (0, 1], got {plan_speed_fraction}")
        if first_leg_s is not None and not (first_leg_s > 0 and math.isfinite(first_leg_s)):
            raise ValueError(f"first_leg_s must be a finite number > 0, got {first_leg_s}")
        if replan_from not in REPLAN_FROM:
            raise ValueError(f"replan_from must be one of {REPLAN_FROM}, got {replan_from!r}")
        self.first_leg_s = None if first_leg_s is None else float(first_leg_s)
        self.replan_from = replan_from
        if position_gain_per_s < 0:
            raise ValueError(f"position_gain_per_s must be >= 0, got {position_gain_per_s}")
        self.duration_s = float(duration_s)
        self.max_speed = float(max_speed_cm_s)
        self.plan_speed = plan_speed_fraction * self.max_speed
        self.stop_decel = float(stop_decel_cm_s2)
        if not stop_time_s >= 0:
            raise ValueError(f"stop_time_s must be >= 0, got {stop_time_s}")
        self.stop_time = float(stop_time_s)
        self.kp = float(position_gain_per_s)
        self.tol = float(reach_tolerance_cm)
        self.retarget_threshold = float(retarget_threshold_cm)
        self.min_segment = float(min_segment_s)
        self.reset()

    def reset(self) -> None:
        self._start_t: Optional[float] = None
        self._segment: Optional[CubicSegment] = None
        self._stop: Optional[StopProfile] = None
        self._stop_latched = False
        self._target_id: Optional[int] = None
        self._target_cm: Optional[np.ndarray] = None
        self._last_cmd = np.zeros(2)
        self._reached = False

    # -- helpers -----------------------------------------------------------------------------
    def _velocity_state(self, ee_velocity: Optional[Sequence[float]]) -> np.ndarray:
        v = self._last_cmd if ee_velocity is None else np.asarray(ee_velocity, float).reshape(2)
        speed = float(np.linalg.norm(v))
        return v * (self.plan_speed / speed) if speed > self.plan_speed else v.copy()

    def _plan_to(self, t: float, p: np.ndarray, v: np.ndarray, goal: BeaconState) -> None:
        assert self._start_t is not None
        if self._segment is None and self.first_leg_s is not None and t == self._start_t:
            T = self.first_leg_s  # the first leg: the single reach's duration
        else:
            T = max(self._start_t + self.duration_s - t, self.min_segment)
        self._segment = cubic_with_initial_velocity(t, p, v, goal.table_cm, T, self.plan_speed)
        if self._segment.T > T + 1e-9:
            log.info("cubic segment to beacon %d stretched from %.2f s to %.2f s (speed limit)",
                     goal.id, T, self._segment.T)
        self._target_id, self._target_cm = goal.id, np.asarray(goal.table_cm, float)
        self._reached = False

    def _begin_stop(self, t: float, p: np.ndarray, v: np.ndarray) -> None:
        self._stop = StopProfile.plan(t, p, v, self.stop_decel, self.stop_time)
        self._segment = None

    def _out(self, vel: np.ndarray, ref: np.ndarray, phase: Phase) -> ControlOutput:
        speed = float(np.linalg.norm(vel))
        if speed > self.max_speed:
            vel = vel * (self.max_speed / speed)
        self._last_cmd = np.asarray(vel, float)
        tgt = None if self._target_cm is None else (float(self._target_cm[0]), float(self._target_cm[1]))
        return ControlOutput((float(vel[0]), float(vel[1])), (float(ref[0]), float(ref[1])), phase,
                             self._target_id, tgt)

    # -- main step ---------------------------------------------------------------------------
    def set_expected_outcome(self, beacon_id: int, value: float) -> None:
        """The baseline picks the nearest target: expected outcomes do not enter it."""

    def step(self, beacons: Sequence[BeaconState], ee: EndEffectorState, t: float) -> ControlOutput:
        pos = np.asarray(ee.position_cm, float).reshape(2)
        ee_velocity_cm_s = ee.velocity_cm_s
        present_stop = any(b.present and b.kind is BeaconKind.STOP for b in beacons)

        if present_stop and not self._stop_latched:
            self._stop_latched = True
            log.info("stop beacon seen at t=%.3f s", t)
            self._begin_stop(t, pos, self._velocity_state(ee_velocity_cm_s))

        if self._stop is not None:
            ref, vel = self._stop.state(t)
            if t >= self._stop.t_end:
                phase = Phase.STOPPED if self._stop_latched else Phase.WAITING
                if not self._stop_latched:  # target lost: ready to take a new one
                    self._stop = None
                    self._target_id = self._target_cm = None
                return self._out(np.zeros(2), ref, phase)
            return self._out(vel, ref, Phase.STOPPING)

        if self._stop_latched:  # stop before any motion
            return self._out(np.zeros(2), pos, Phase.STOPPED)

        by_id = {b.id: b for b in beacons}
        if self._segment is None:
            goal = _nearest_target(beacons, pos)
            if goal is None:
                return self._out(np.zeros(2), pos, Phase.WAITING)
            if self._start_t is None:
                self._start_t = t
            self._plan_to(t, pos, self._velocity_state(ee_velocity_cm_s), goal)
            log.info("cubic plan to beacon %d at %s, T=%.2f s", goal.id, goal.table_cm, self._segment.T)
        else:
            cur = by_id.get(self._target_id) if self._target_id is not None else None
            lost = cur is None or not cur.present or cur.kind is not BeaconKind.TARGET
            moved = (not lost and self._target_cm is not None and
                     float(np.hypot(*(np.asarray(cur.table_cm) - self._target_cm))) > self.retarget_threshold)
            if lost or moved:
                goal = _nearest_target(beacons, pos)
                v = self._velocity_state(ee_velocity_cm_s)
                if goal is None:
                    log.info("target %s lost at t=%.3f s, no other target: stopping", self._target_id, t)
                    self._begin_stop(t, pos, v)
                    ref, vel = self._stop.state(t)
                    return self._out(vel, ref, Phase.STOPPING)
                log.info("re-planning at t=%.3f s: beacon %s -> %d", t, self._target_id, goal.id)
                self._plan_to(t, pos, v if self.replan_from == "velocity" else np.zeros(2), goal)

        seg = self._segment
        assert seg is not None
        ref, vff = seg.state(t)
        err = ref - pos
        if t >= seg.t_end:
            if self._reached or float(np.linalg.norm(err)) <= self.tol:
                self._reached = True
                return self._out(np.zeros(2), ref, Phase.REACHED)
            return self._out(self.kp * err, ref, Phase.MOVING)
        return self._out(vff + self.kp * err, ref, Phase.MOVING)


def _make(seed: int, pace: Pace, params: object) -> PolynomialController:
    """The baseline runs in the pace setter's operating time (4 s when none is given), its first
    leg in the pace setter's single-reach time; a re-plan is rest to rest, as the paper's cubic
    (``params="velocity"`` re-plans from the current velocity instead)."""
    replan = params if params in REPLAN_FROM else "rest"
    return PolynomialController(duration_s=pace.duration_s or 4.0, first_leg_s=pace.first_leg_s, replan_from=replan)


register_controller("polynomial", _make)
