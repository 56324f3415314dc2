"""Test helpers on ArmSim's public API: tool-down poses on the table plane, the tool's position
in the table frame W (through the arm's ``RobotConfig.table_to_base``) and Kortex's default
actions as joint reaches."""
from __future__ import annotations

import numpy as np

from kortex_emulator.robot import ArmSim
from kortex_emulator.robot.model import HOME_DEG, RETRACT_DEG, ZERO_DEG

#: Kortex default actions (name -> joint angles, degrees).
DEFAULT_ACTIONS_DEG = {"Retract": RETRACT_DEG.copy(), "Home": HOME_DEG.copy(), "Zero": ZERO_DEG.copy()}


def table_pose(arm: ArmSim, x_cm: float, y_cm: float) -> np.ndarray:
    """The tool-down base-frame pose above the table point (x_cm, y_cm) of W."""
    return arm.config.table_to_base.pose(x_cm, y_cm)


def tool_table_cm(arm: ArmSim) -> tuple[float, float]:
    """The tool position projected into W (cm)."""
    p = arm.tool_pose()
    return arm.config.table_to_base.to_table(p[0], p[1])


def run_default_action(arm: ArmSim, name: str) -> int:
    """Reach a default action's joint angles ("Retract" | "Home" | "Zero"); the motion id."""
    return arm.reach_joint_angles(DEFAULT_ACTIONS_DEG[name])
