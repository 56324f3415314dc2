"""``RobotConfig``: the emulated arm's parameters, and the motion limits derived from them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from neucf_hw.geometry import CARTESIAN_ACCEL_M_S2, SPEED_LIMIT_M_S, TableFrame

from .model import JOINT_ACCEL_LIMITS_DEG_S2, JOINT_SPEED_LIMITS_DEG_S
from .motion_types import Limits
from .planar import DEFAULT_TABLE

__all__ = ["RobotConfig", "build_limits"]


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


def build_limits(cfg: RobotConfig, q_lower: np.ndarray, q_upper: np.ndarray) -> Limits:
    """The limits of planned motions (``dt`` = the physics step); raises ValueError on a
    non-positive speed or acceleration limit."""
    if cfg.speed_limit <= 0 or cfg.angular_speed_limit <= 0 or cfg.linear_accel <= 0:
        raise ValueError("speed/acceleration limits must be positive")
    qd_max = np.radians(cfg.joint_speed_limits_deg_s)
    qdd_max = np.radians(cfg.joint_accel_limits_deg_s2)
    return Limits(
        dt=cfg.physics_dt, q_lower=q_lower.copy(), q_upper=q_upper.copy(), qd_max=qd_max,
        qdd_max=qdd_max, qddd_max=qdd_max * cfg.jerk_factor,
        lin_v=cfg.speed_limit, lin_a=cfg.linear_accel, lin_j=cfg.linear_accel * cfg.jerk_factor,
        ang_v=np.radians(cfg.angular_speed_limit), ang_a=np.radians(cfg.angular_accel),
        ang_j=np.radians(cfg.angular_accel) * cfg.jerk_factor,
    )
