"""The emulated Gen3-lite: model, kinematics, dynamics, motion generation and ``ArmSim``."""

from .arm import DEFAULT_ACTIONS_DEG, ArmSim, MotionEvent, RobotConfig
from .kinematics import IKError
from .motion import AngularWaypoint, CartesianWaypoint, MotionError
from .planar import DEFAULT_TABLE, TableFrame, base_to_table, reachable, start_joints_deg, table_to_base

__all__ = [
    "ArmSim",
    "RobotConfig",
    "MotionEvent",
    "MotionError",
    "IKError",
    "CartesianWaypoint",
    "AngularWaypoint",
    "DEFAULT_ACTIONS_DEG",
    "DEFAULT_TABLE",
    "TableFrame",
    "table_to_base",
    "base_to_table",
    "reachable",
    "start_joints_deg",
]
