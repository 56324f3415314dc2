"""When a motion must be aborted and braked, and how far the tool travels while braking.

Online motions (twists, joint speeds) are checked once per control block: a joint heading into its
limit (braked early enough to stop before it), a protection zone ahead within the stopping
distance (plus one more block), and a twist whose Cartesian reference the joints cannot follow
(the workspace boundary). Planned motions are checked when they start: the row from which the
plan must brake to stop before its first entry into a zone (see :mod:`.zones`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import Kinematics
from .motion_types import Limits, OnlineGenerator, PlannedMotion
from .online import TwistGenerator
from .zones import ABORT_SUB_CODE, BRAKE_MARGIN_M, TRAJECTORY_INFO, ZoneGuard, brake_index, stop_distance, stop_time

__all__ = ["Brake", "BrakeGuard", "zone_brake"]

JOINT_LIMIT_MARGIN_RAD = 1e-3  # a joint brakes this much before its stopping distance reaches the limit
TRACKING_ERROR_M2 = 1e-4  # squared tool position error (1 cm) at which a twist has left the workspace


@dataclass(frozen=True)
class Brake:
    """Why a motion is aborted and braked: the abort's sub-code, message and trajectory info,
    and the protection zone it brakes for (reported REACHED), if any."""

    sub_code: str
    message: str
    info: str | None = None
    zone_id: int | None = None


def zone_brake(zone_id: int) -> Brake:
    return Brake(ABORT_SUB_CODE, f"protection zone {zone_id} reached", TRAJECTORY_INFO, zone_id)


class BrakeGuard:
    def __init__(self, kin: Kinematics, lim: Limits, ctl_dt: float, brake_time: float, zone_guard: ZoneGuard) -> None:
        """``lim``: the physics-step limits; ``brake_time``: the extra stopping time from the jerk
        limit (s); ``zone_guard``: the protection zones the tool is kept out of."""
        self.kin, self.ctl_dt, self.brake_time, self.zone_guard = kin, ctl_dt, brake_time, zone_guard
        qd_max, qdd_max = lim.qd_max, lim.qdd_max
        # Worst-case braking distance from full joint speed (used as a cheap pre-test).
        margin = qd_max**2 / (2 * qdd_max) + qd_max * (self.brake_time + self.ctl_dt) + 2e-3
        self._near_lo = (lim.q_lower + margin).tolist()
        self._near_hi = (lim.q_upper - margin).tolist()

    def online_brake(self, gen: OnlineGenerator, lim: Limits, q_ref: np.ndarray, qd: np.ndarray,
                     scale: float) -> Brake | None:
        """Why the online motion heading from ``q_ref`` at ``qd`` (after the governor's ``scale``)
        must brake now, or None."""
        if self._near_limits(q_ref):
            dist = np.where(qd > 0, lim.q_upper - q_ref, q_ref - lim.q_lower)
            need = (qd * qd / (2.0 * lim.qdd_max) + np.abs(qd) * (self.brake_time + self.ctl_dt)
                    + JOINT_LIMIT_MARGIN_RAD)
            hit = (np.abs(qd) > 1e-9) & (dist < need)
            if hit.any():
                return Brake("CONTROL_JOINT_POSITION_LIMIT", f"joint(s) {np.nonzero(hit)[0].tolist()} at their limit")
        if self.zone_guard.zones:
            zone = self._online_zone_hit(gen, lim, q_ref, qd, scale)
            if zone is not None:
                return zone_brake(zone)
        if isinstance(gen, TwistGenerator):
            ex, ey, ez = gen.error[:3].tolist()
            if ex * ex + ey * ey + ez * ez > TRACKING_ERROR_M2:
                return Brake("CONTROL_OUTSIDE_WORKSPACE", "twist reached the workspace boundary")
        return None

    def _near_limits(self, q_ref: np.ndarray) -> bool:
        """Cheap pre-test: could any joint reach its limit within the worst-case braking distance?"""
        for a, lo, hi in zip(q_ref.tolist(), self._near_lo, self._near_hi):
            if a < lo or a > hi:
                return True
        return False

    def stop_distance(self, lim: Limits, speed, qd_rows: np.ndarray, cartesian: bool):
        """Tool stopping distance from ``speed`` (m/s): Cartesian motions brake along their path at the
        linear limits; joint motions stop all joints together in the slowest joint's stopping time."""
        if cartesian:
            return stop_distance(speed, lim.lin_a, lim.lin_j)
        t = stop_time(np.atleast_2d(qd_rows), lim.qdd_max, lim.qddd_max).max(axis=1)
        return 0.5 * np.abs(speed) * (t if np.ndim(speed) else float(t[0]))

    def _online_zone_hit(self, gen: OnlineGenerator, lim: Limits, q_ref: np.ndarray, qd: np.ndarray,
                         scale: float) -> int | None:
        """A zone the motion must brake for now: checked once per control block, so the tool may
        cover one more block before braking starts (``speed * ctl_dt``)."""
        if isinstance(gen, TwistGenerator):  # the Cartesian reference the twist moves along, at the governor's scale
            p, v = self.kin.tool_se3(q_ref).translation, gen.v[:3] * scale
        else:
            p, v = self.kin.tool_se3(q_ref).translation, self.kin.jacobian(q_ref)[:3] @ qd
        speed = float(np.linalg.norm(v))
        reach = self.stop_distance(lim, speed, qd, gen.cartesian) + speed * self.ctl_dt + BRAKE_MARGIN_M
        return self.zone_guard.heading_into(p, v, float(reach))

    def mark_plan(self, plan: PlannedMotion, lim: Limits, stride: int = 4) -> None:
        """Set ``plan.zone_stop``: where ``plan`` must brake to stop before its first entry into a
        zone (``lim``: the physics-step limits)."""
        plan.zone_stop = None
        if not self.zone_guard.zones:
            return
        idx = np.unique(np.r_[np.arange(0, plan.n, stride), plan.n - 1])
        points = np.array([self.kin.tool_se3(plan.q_now[k]).translation for k in idx])
        entry = self.zone_guard.first_entry(points)
        if entry is None:
            return
        k, zone_id = entry
        rows = plan.qd_now[idx[:k + 1]]
        j = brake_index(points, stride * lim.dt, k, lambda v: self.stop_distance(lim, v, rows, plan.cartesian))
        plan.zone_stop = (int(idx[j]), zone_id)
