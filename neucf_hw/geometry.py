"""The set-up's geometry and limits, defined once (pure data and maths, imports nothing of the
project): the table frame W and its map to the robot base, the table and ball sizes, the start
pose, the tool orientation, and the Gen3-lite's speed and acceleration limits. The driver, the
camera, the emulator and the experiments all take these from here.

W (the paper's): origin at the table's bottom-right corner as the camera sees it, +x along the
bottom edge toward the bottom-left corner, +y along the right edge toward the top-right corner,
centimetres. The base frame is Kortex's (m, deg: x forward, y left, z up). ``TableFrame`` maps W ->
base with a 2x3 affine matrix (W to base is usually a reflection in 2-D, so a general matrix, not
an angle), the height of the plane the tool moves in and the tool orientation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TABLE_SIZE_CM = (52.0, 47.0)  # the paper's operating space
START_CM = (26.0, 4.0)  # the start point in W (gives the paper's static_1 path length, 31.02 cm)
BALL_DIAMETER_CM = 7.5  # the beacons
TOOL_DOWN_DEG = (180.0, 0.0, -90.0)  # Kortex theta_x, theta_y, theta_z of the tool pointing down
SPEED_LIMIT_CM_S = 25.0  # tool linear speed: the paper's Gen3-lite maximum
SPEED_LIMIT_M_S = SPEED_LIMIT_CM_S / 100.0
# Cartesian (tool) linear acceleration the arm follows twists with; the emulator uses it, and the
# driver's command monitor keeps a velocity stream inside it
CARTESIAN_ACCEL_CM_S2 = 50.0
CARTESIAN_ACCEL_M_S2 = CARTESIAN_ACCEL_CM_S2 / 100.0
HIGH_LEVEL_PERIOD_S = 0.025  # high-level commands are handled every 25 ms on the arm (40 Hz)


def solve_2x2(a: tuple[float, float, float, float], b0: float, b1: float) -> tuple[float, float]:
    """x with [[a0, a1], [a2, a3]] x = (b0, b1), computed as LAPACK's dgesv does (partial pivoting,
    the multiplier scaled by the pivot's reciprocal, then division) in Python floats: the same
    numbers as ``np.linalg.solve`` here, in 0.4 us instead of 22 (it runs several times per control
    period, on both sides of the wire)."""
    a00, a01, a10, a11 = a
    if abs(a10) > abs(a00):
        a00, a01, a10, a11, b0, b1 = a10, a11, a00, a01, b1, b0
    m = a10 * (1.0 / a00)
    x1 = (b1 - m * b0) / (a11 - m * a01)
    return (b0 - a01 * x1) / a00, x1


class TableFrameError(ValueError):
    """A table_to_base block (or file) that cannot be used; the message names the field."""


def _default_matrix() -> np.ndarray:
    # The emulator's default placement: W +y = base +x, W +x = base +y, bottom edge 8.5 cm in
    # front of the base, table centre line on the base x axis (tests check it matches).
    return np.array([[0.0, 0.01, 0.085], [0.01, 0.0, -0.26]])


MAX_TABLE_SIDE_CM = 300.0  # a table the arm's reach (about 76 cm) could cover, with room to spare
TOOL_DOWN_TOLERANCE_DEG = 10.0


def _check_table_size(size: tuple[float, float]) -> None:
    """Both sides finite and in (0, MAX_TABLE_SIDE_CM]: the workspace checks rest on them (a size
    of 1e6 turned them off, NaN made the edge guard never act)."""
    if len(size) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 and 0.0 < v <= MAX_TABLE_SIDE_CM for v in size):
        raise TableFrameError(f"table_size_cm {list(size)} must be two lengths in (0, {MAX_TABLE_SIDE_CM:g}] cm")


def _check_tool_down(theta: tuple[float, float, float]) -> None:
    """Finite angles that point the tool down (theta_x +-180, theta_y 0, within 10 degrees; any
    heading theta_z): every Cartesian target is sent with them."""
    if len(theta) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in theta) or \
            abs(abs(theta[0]) - 180.0) > TOOL_DOWN_TOLERANCE_DEG or abs(theta[1]) > TOOL_DOWN_TOLERANCE_DEG:
        raise TableFrameError(f"tool_theta_deg {list(theta)} must point the tool down: theta_x 180 and theta_y 0 "
                              f"(within {TOOL_DOWN_TOLERANCE_DEG:g} degrees), e.g. {list(TOOL_DOWN_DEG)}")


@dataclass(frozen=True)
class TableFrame:
    matrix: np.ndarray = field(default_factory=_default_matrix)  # (2, 3): [x_b, y_b] = M @ [x_cm, y_cm, 1]
    plane_z_m: float = 0.0
    tool_theta_deg: tuple[float, float, float] = TOOL_DOWN_DEG
    table_size_cm: tuple[float, float] = TABLE_SIZE_CM

    def __post_init__(self) -> None:
        m = np.asarray(self.matrix, dtype=float)
        if m.shape != (2, 3) or not np.all(np.isfinite(m)):
            raise TableFrameError("table_to_base.matrix must be a 2x3 matrix of finite numbers")
        sv = np.linalg.svd(m[:, :2], compute_uv=False)
        if not np.allclose(sv, 0.01, rtol=0.05):
            raise TableFrameError(
                f"table_to_base.matrix must map cm to m without stretching (singular values {sv[0]:.5f}, "
                f"{sv[1]:.5f}; expected 0.01 each within 5%)")
        if np.any(np.abs(m[:, 2]) > 3.0):
            raise TableFrameError(f"table_to_base.matrix translation {m[:, 2].tolist()} m is beyond 3 m")
        if not math.isfinite(self.plane_z_m) or abs(self.plane_z_m) > 2.0:
            raise TableFrameError(f"table_to_base.plane_z_m {self.plane_z_m} must be a finite height within 2 m")
        _check_table_size(self.table_size_cm)
        _check_tool_down(self.tool_theta_deg)
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "_linear", tuple(float(v) for v in m[:, :2].ravel()))
        object.__setattr__(self, "_offset", (float(m[0, 2]), float(m[1, 2])))

    # velocity maps use only the linear part
    def to_base(self, x_cm: float, y_cm: float) -> tuple[float, float, float]:
        xb, yb = self.matrix @ np.array([x_cm, y_cm, 1.0])
        return float(xb), float(yb), float(self.plane_z_m)

    def to_table(self, x_m: float, y_m: float) -> tuple[float, float]:
        ox, oy = self._offset
        return solve_2x2(self._linear, float(x_m) - ox, float(y_m) - oy)

    def velocity_to_base(self, vx_cm_s: float, vy_cm_s: float) -> tuple[float, float]:
        vx, vy = self.matrix[:, :2] @ np.array([vx_cm_s, vy_cm_s])
        return float(vx), float(vy)

    def velocity_to_table(self, vx_m_s: float, vy_m_s: float) -> tuple[float, float]:
        return solve_2x2(self._linear, float(vx_m_s), float(vy_m_s))

    def apply(self, table_cm) -> np.ndarray:
        """Nx2 W points (cm) -> Nx3 base points (m) on the plane."""
        pts = np.atleast_2d(np.asarray(table_cm, dtype=float))
        xy = pts @ self.matrix[:, :2].T + self.matrix[:, 2]
        return np.column_stack([xy, np.full(len(xy), self.plane_z_m)])

    def pose(self, x_cm: float, y_cm: float) -> tuple[float, ...]:
        return (*self.to_base(x_cm, y_cm), *self.tool_theta_deg)

    def inside(self, x_cm: float, y_cm: float, margin_cm: float = 0.0) -> bool:
        w, h = self.table_size_cm
        return margin_cm <= x_cm <= w - margin_cm and margin_cm <= y_cm <= h - margin_cm

    @classmethod
    def from_mapping(cls, data: Any, where: str = "table_to_base") -> "TableFrame":
        if not isinstance(data, dict):
            raise TableFrameError(f"{where} must be a mapping with 'matrix' (2x3) and 'plane_z_m'")
        known = {"matrix", "plane_z_m", "tool_theta_deg", "table_size_cm"}
        unknown = set(data) - known
        if unknown:
            raise TableFrameError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(known)}")
        if "matrix" not in data:
            raise TableFrameError(f"{where}.matrix is missing")
        try:
            matrix = np.array(data["matrix"], dtype=float)
        except (TypeError, ValueError):
            raise TableFrameError(f"{where}.matrix must be a 2x3 list of numbers") from None
        kwargs: dict[str, Any] = {"matrix": matrix}
        for key, n in (("tool_theta_deg", 3), ("table_size_cm", 2)):
            if key in data:
                value = data[key]
                if not isinstance(value, (list, tuple)) or len(value) != n:
                    raise TableFrameError(f"{where}.{key} must be a list of {n} numbers")
                try:
                    kwargs[key] = tuple(float(v) for v in value)
                except (TypeError, ValueError):
                    raise TableFrameError(f"{where}.{key} must be a list of {n} numbers") from None
        if "plane_z_m" in data:
            try:
                kwargs["plane_z_m"] = float(data["plane_z_m"])
            except (TypeError, ValueError):
                raise TableFrameError(f"{where}.plane_z_m must be a number") from None
        try:
            return cls(**kwargs)
        except TableFrameError as exc:
            raise TableFrameError(f"{where}: {exc}") from None

    def to_mapping(self) -> dict[str, Any]:
        return {"matrix": self.matrix.tolist(), "plane_z_m": self.plane_z_m,
                "tool_theta_deg": list(self.tool_theta_deg), "table_size_cm": list(self.table_size_cm)}
