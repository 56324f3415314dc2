"""Waypoint plans: planning a checked list from the arm's reference state, and the plan of the
last validated list, which ``play_waypoints`` reuses for the same list from the same state (arm
not moved, same limits; for angular lists the same ``use_optimal_blending``)."""

from __future__ import annotations

from typing import cast

import numpy as np

from .cartesian_plans import plan_cartesian_waypoints
from .joint_plans import plan_angular_waypoints
from .kinematics import Kinematics, pose_to_se3
from .motion_types import Limits, MotionError, PlannedMotion
from .robot_config import RobotConfig
from .validation import AngularWaypoint, CartesianWaypoint, Waypoint, joint_target, optional_duration, vector

__all__ = ["plan_key", "plan_waypoints", "WaypointPlanCache"]


def plan_key(wps: list[Waypoint], kind: str, blend: bool, x_ref: np.ndarray, qdd_ref: np.ndarray,
             cfg: RobotConfig) -> tuple:
    """Everything a waypoint plan depends on besides the limits object (the cache key)."""
    if kind == "cartesian":
        cart = cast(list[CartesianWaypoint], wps)
        items: tuple = tuple((tuple(float(v) for v in w.pose), float(w.blending_radius), w.max_linear_speed,
                       w.max_angular_speed) for w in cart)
        blend = False  # Cartesian lists blend by their radii
    else:
        ang = cast(list[AngularWaypoint], wps)
        items = tuple((tuple(float(v) for v in w.angles_deg), w.duration_s) for w in ang)
    return (kind, bool(blend), items, x_ref.tobytes(), qdd_ref.tobytes(),
            cfg.speed_limit, cfg.angular_speed_limit, cfg.default_joint_speed_deg_s)


def plan_waypoints(kin: Kinematics, lim: Limits, cfg: RobotConfig, q_ref: np.ndarray, qd_ref: np.ndarray,
                   wps: list[Waypoint], kind: str, blend: bool) -> PlannedMotion:
    """The plan of a checked list (see :mod:`.validation`) from the reference state, at rest."""
    if np.any(np.abs(qd_ref) > 1e-9):
        raise MotionError("CONTROL_WRONG_STARTING_SPEED", "waypoint lists start from rest; stop first")
    if kind == "cartesian":
        cart = cast(list[CartesianWaypoint], wps)
        targets = [pose_to_se3(vector(w.pose, 6, "pose")) for w in cart]
        speeds = [
            (w.max_linear_speed or cfg.speed_limit, np.radians(w.max_angular_speed or cfg.angular_speed_limit))
            for w in cart
        ]
        radii = [w.blending_radius for w in cart]
        return plan_cartesian_waypoints(kin, lim, q_ref, targets, speeds, radii)
    ang = cast(list[AngularWaypoint], wps)
    joints = [joint_target(lim, w.angles_deg) for w in ang]
    durations = [optional_duration(w.duration_s) for w in ang]
    # The default joint speed applies to waypoints without a duration; a duration is met
    # within the hard limits (as reach_joint_angles does).
    default = np.minimum(lim.qd_max, np.radians(cfg.default_joint_speed_deg_s))
    joint_speeds = [default if d is None else lim.qd_max for d in durations]
    return plan_angular_waypoints(kin, lim, q_ref, joints, durations, joint_speeds, blend)


class WaypointPlanCache:
    """The last validated list's plan, under its key and the limits object it was made with
    (limits are replaced, never mutated, so identity means "same limits")."""

    def __init__(self) -> None:
        self._entry: tuple[tuple, Limits, PlannedMotion] | None = None

    def lookup(self, key: tuple, lim: Limits) -> PlannedMotion | None:
        entry = self._entry
        if entry is not None and entry[0] == key and entry[1] is lim:
            return entry[2]
        return None

    def store(self, key: tuple, lim: Limits, plan: PlannedMotion) -> None:
        self._entry = (key, lim, plan)

    def clear(self) -> None:
        self._entry = None
