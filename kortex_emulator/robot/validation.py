"""Command validation: every refusal of a command's values, with the Kortex sub-code it answers,
and the clamping of online commands (twists, joint speeds) to their limits, direction kept.

Joint angles in are degrees and may be wrapped to [0, 360): each maps to the unique equivalent in
[-180, 180) (inside the joint limits, or refused with CONTROL_JOINT_POSITION_LIMIT). Speeds must
be positive and at most their limit (CONTROL_INVALID_SPEED, CONTROL_LARGE_SPEED); durations >= 0,
where 0 or None means "no duration" (CONTROL_INVALID_DURATION). Waypoint lists are checked one
waypoint at a time, so that ``validate_waypoints`` can report every problem.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from .kinematics import IKError, Kinematics, pose_to_se3
from .motion_types import Limits, MotionError
from .robot_config import RobotConfig

__all__ = [
    "CartesianWaypoint",
    "AngularWaypoint",
    "WaypointProblem",
    "vector",
    "joint_limits_deg",
    "joint_target",
    "checked_speed",
    "optional_duration",
    "reach_joint_speeds",
    "reach_pose_speeds",
    "clamped_twist",
    "clamped_joint_speeds",
    "parse_waypoints",
    "waypoint_problems",
]

WAYPOINT_KINDS = ("cartesian", "angular")

#: One problem of a waypoint list: (waypoint index, or -1 for the whole list; sub-code name; message).
WaypointProblem = tuple[int, str, str]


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


Waypoint = Union[CartesianWaypoint, AngularWaypoint]


def vector(values, n: int, what: str) -> np.ndarray:
    """``values`` as n finite floats (CONTROL_ACTUATOR_COUNT_MISMATCH for a wrong joint count)."""
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise MotionError("CONTROL_ACTUATOR_COUNT_MISMATCH" if n == 6 and "joint" in what else "INVALID_PARAM",
                          f"{what} needs {n} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise MotionError("INVALID_PARAM", f"{what} has non-finite values")
    return arr


def joint_limits_deg(lim: Limits) -> np.ndarray:
    """(6, 2) lower and upper joint limits, degrees."""
    return np.degrees(np.stack([lim.q_lower, lim.q_upper], axis=1))


def joint_target(lim: Limits, q_deg, check: bool = True) -> np.ndarray:
    """Joint angles (deg, possibly wrapped) as radians in [-pi, pi); ``check``: inside the limits."""
    q = vector(q_deg, 6, "joint angles")
    q = (q + 180.0) % 360.0 - 180.0
    q = np.radians(q)
    if check:
        bad = np.nonzero((q < lim.q_lower - 1e-9) | (q > lim.q_upper + 1e-9))[0]
        if bad.size:
            raise MotionError("CONTROL_JOINT_POSITION_LIMIT",
                              f"joint(s) {bad.tolist()} target outside the limits {np.round(joint_limits_deg(lim)[bad], 1).tolist()}")
    return q


def checked_speed(value, limit: float, what: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise MotionError("CONTROL_INVALID_SPEED", f"{what} must be positive, got {value}")
    if v > limit * (1 + 1e-9):
        raise MotionError("CONTROL_LARGE_SPEED", f"{what} {v} above the limit {limit}")
    return v


def optional_duration(value) -> float | None:
    """A duration in seconds, or None for none (None or 0)."""
    if value is None or value == 0:
        return None
    d = float(value)
    if not np.isfinite(d) or d < 0:
        raise MotionError("CONTROL_INVALID_DURATION", f"duration must be >= 0, got {value}")
    return d


def reach_joint_speeds(lim: Limits, cfg: RobotConfig, speed_deg_s, duration_s) -> np.ndarray:
    """Joint speed caps (rad/s) of a joint reach: ``speed_deg_s`` for every joint if given, else
    the default joint speed unless a duration is given (then the hard limits)."""
    vmax = lim.qd_max.copy()
    if speed_deg_s is not None and speed_deg_s != 0:
        s = checked_speed(speed_deg_s, float(np.degrees(lim.qd_max.min())), "joint speed (deg/s)")
        vmax = np.minimum(vmax, np.radians(s))
    elif duration_s in (None, 0):
        vmax = np.minimum(vmax, np.radians(cfg.default_joint_speed_deg_s))
    return vmax


def reach_pose_speeds(cfg: RobotConfig, translation_speed, orientation_speed) -> tuple[float, float]:
    """(m/s, deg/s) of a Cartesian reach: the given speeds, checked, or the limits."""
    v = cfg.speed_limit if translation_speed in (None, 0) else checked_speed(
        translation_speed, cfg.speed_limit, "translation speed (m/s)")
    w = cfg.angular_speed_limit if orientation_speed in (None, 0) else checked_speed(
        orientation_speed, cfg.angular_speed_limit, "orientation speed (deg/s)")
    return v, w


def clamped_twist(kin: Kinematics, lim: Limits, q_ref: np.ndarray, linear_m_s, angular_deg_s,
                  frame: str) -> np.ndarray:
    """(6,) base-frame twist (m/s, rad/s) of a twist command in ``frame`` ("base" | "tool", the
    tool frame at ``q_ref``), each part scaled down to its limit."""
    lin = vector(linear_m_s, 3, "linear velocity")
    ang = np.radians(vector(angular_deg_s, 3, "angular velocity"))
    if frame == "tool":
        rot = kin.tool_se3(q_ref).rotation
        lin, ang = rot @ lin, rot @ ang
    elif frame != "base":
        raise ValueError(f"frame must be 'base' or 'tool', got {frame!r}")
    nl, na = np.linalg.norm(lin), np.linalg.norm(ang)
    if nl > lim.lin_v:
        lin *= lim.lin_v / nl
    if na > lim.ang_v:
        ang *= lim.ang_v / na
    return np.concatenate([lin, ang])


def clamped_joint_speeds(lim: Limits, speeds_deg_s) -> np.ndarray:
    """Joint velocities (rad/s) of a joint-speed command, scaled down uniformly to the limits."""
    qd = np.radians(vector(speeds_deg_s, 6, "joint speeds"))
    r = float(np.max(np.abs(qd) / lim.qd_max))
    if r > 1.0:
        qd /= r
    return qd


def parse_waypoints(waypoints: list, kind: str) -> list[Waypoint]:
    """Waypoint objects of ``kind`` ("cartesian" | "angular"); bare poses / angle lists are wrapped."""
    if kind not in WAYPOINT_KINDS:
        raise ValueError(f"kind must be 'cartesian' or 'angular', got {kind!r}")
    if not waypoints:
        raise MotionError("INVALID_PARAM", "empty waypoint list")
    out: list[Waypoint] = []
    for w in waypoints:
        if kind == "cartesian":
            out.append(w if isinstance(w, CartesianWaypoint) else CartesianWaypoint(pose=w))
        else:
            out.append(w if isinstance(w, AngularWaypoint) else AngularWaypoint(angles_deg=w))
    return out


def waypoint_problems(kin: Kinematics, lim: Limits, cfg: RobotConfig, q_start: np.ndarray,
                      wps: list[Waypoint], kind: str) -> list[WaypointProblem]:
    """Every waypoint's problem (values, limits, reachability; each pose's IK starts from the
    previous waypoint's solution, the first from ``q_start``); empty = all valid."""
    problems: list[WaypointProblem] = []
    guess = q_start
    for i, w in enumerate(wps):
        try:
            if isinstance(w, CartesianWaypoint):
                target = pose_to_se3(vector(w.pose, 6, "pose"))
                if not (math.isfinite(w.blending_radius) and w.blending_radius >= 0):  # NaN crashed the planner
                    raise MotionError("INVALID_PARAM", f"blending radius {w.blending_radius} m must be a finite "
                                                       f"length >= 0")
                if w.max_linear_speed is not None:
                    checked_speed(w.max_linear_speed, cfg.speed_limit, "linear speed (m/s)")
                if w.max_angular_speed is not None:
                    checked_speed(w.max_angular_speed, cfg.angular_speed_limit, "angular speed (deg/s)")
                guess = kin.ik(target, guess=guess)
            else:
                guess = joint_target(lim, w.angles_deg)
                optional_duration(w.duration_s)
        except (MotionError, IKError) as err:
            problems.append((i, err.sub_code, err.message))
        except ValueError as err:  # a value numpy cannot read
            problems.append((i, "INVALID_PARAM", str(err)))
    return problems
