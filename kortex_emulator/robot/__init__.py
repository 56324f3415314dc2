"""The emulated Gen3-lite: model, kinematics, dynamics, motion generation and ``ArmSim``."""

from .arm import ArmSim, MotionEvent, RobotConfig
from .kinematics import IKError
from .motion_types import MotionError, MotionKind
from .planar import DEFAULT_TABLE, TableFrame, base_to_table, reachable, start_joints_deg, table_to_base
from .validation import AngularWaypoint, CartesianWaypoint

__all__ = [
    "ArmSim",
    "RobotConfig",
    "MotionEvent",
    "MotionError",
    "MotionKind",
    "IKError",
    "CartesianWaypoint",
    "AngularWaypoint",
    "DEFAULT_TABLE",
    "TableFrame",
    "table_to_base",
    "base_to_table",
    "reachable",
    "start_joints_deg",
]
