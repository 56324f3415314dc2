"""The paper's planar set-up: table frame W (cm) <-> robot base frame (m), tool pointing down.

W: origin at the table's bottom-right corner (camera view), +x along the bottom edge toward the
bottom-left corner, +y away from the robot. Base frame (Kortex): x forward, y left, z up. With the
robot behind the table's bottom edge, W +y is base +x and W +x is base +y, a reflection in 2-D,
so the map is a general affine 2x3 matrix ``[x_b, y_b] = A @ [x_cm, y_cm, 1]``.

Default placement (computed with :func:`reachable` over the table, tool down at z = 0):
- plane z = 0.0 m, the base's own height (the paper: "on the same level as its base"); planes
  above it shrink the reachable region near the base, so z = 0 is also the best plane;
- table centre line (x = 26 cm) on the base x axis, bottom edge 0.085 m in front of the base
  origin. Reachable then: the start (26, 4) cm (0.125 m in front of the base, near the folded-elbow
  limit of J2) and the whole table up to y = 40 cm over x = 5..47 cm (checked on a 3 x 2 cm grid).
  Not reachable: about 4 cm either side of x = 26 on the y = 0 row (too close to the base) and
  the far band (radius > ~0.52 m from the base axis, i.e. y > ~44 at the centre, > ~40 at x < 5 or
  x > 47).
- tool orientation: theta = (180, 0, -90) deg (tool z axis straight down).
"""

from __future__ import annotations

import numpy as np

from neucf_hw.geometry import START_CM, TABLE_SIZE_CM, TOOL_DOWN_DEG, TableFrame

from .kinematics import IKError, Kinematics, pose_to_se3

__all__ = [
    "TABLE_SIZE_CM",
    "START_CM",
    "TOOL_DOWN_DEG",
    "TableFrame",
    "DEFAULT_TABLE",
    "table_to_base",
    "base_to_table",
    "reachable",
    "start_joints_deg",
]


DEFAULT_TABLE = TableFrame()  # the default placement described above


def table_to_base(x_cm: float, y_cm: float, table: TableFrame = DEFAULT_TABLE) -> tuple[float, float, float]:
    return table.to_base(x_cm, y_cm)


def base_to_table(x_m: float, y_m: float, table: TableFrame = DEFAULT_TABLE) -> tuple[float, float]:
    return table.to_table(x_m, y_m)


_KIN: Kinematics | None = None


def _kin() -> Kinematics:
    global _KIN
    if _KIN is None:
        _KIN = Kinematics()
    return _KIN


_DEFAULT_START: np.ndarray | None = None


def start_joints_deg(table: TableFrame = DEFAULT_TABLE) -> np.ndarray:
    """Joint angles (deg, continuous) of the tool-down start pose W (26, 4) cm."""
    global _DEFAULT_START
    if table is DEFAULT_TABLE and _DEFAULT_START is not None:
        return _DEFAULT_START.copy()
    q = np.degrees(_kin().ik(pose_to_se3(np.array(table.pose(*START_CM))), restarts=12))
    if table is DEFAULT_TABLE:
        _DEFAULT_START = q.copy()
    return q


def reachable(x_cm: float, y_cm: float, table: TableFrame = DEFAULT_TABLE) -> bool:
    """True if the tool-down pose at W (x, y) cm has an IK solution within the joint limits."""
    guess = np.radians(start_joints_deg(table))
    try:
        _kin().ik(pose_to_se3(np.array(table.pose(x_cm, y_cm))), guess=guess, restarts=6)
    except IKError:
        return False
    return True
