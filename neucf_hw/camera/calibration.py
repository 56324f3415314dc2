"""Extrinsic calibration: image pixels -> table frame W (cm), and the calibration file.

Pure maths plus file I/O (no devices, no sockets).

Corner order everywhere: bottom-right (the W origin), bottom-left, top-left[, top-right], as the
camera sees the table, so with a table of width w (x) and height h (y) the corners are at
W (0, 0), (w, 0), (w, h), (0, h).

* Three corners give the paper's affine M (pixel -> W cm; it folds the paper's normalisation
  x_real = x'/x'_max * width into M). It is exact only for a camera looking straight down.
* Four corners also give a homography, exact for any camera pose (no lens distortion). The
  affine's error at the fourth corner says how far the camera is from overhead.

Parallax: a ball's blob centroid is the image of the ball's centre, which sits one radius above the
table. Mapping it through the table plane lands beyond the ball, radially away from the camera's
nadir (about 4 % of the distance to the nadir for a camera 1 m up). When the camera centre is known
(``camera.center_cm``) the detector moves the point back along the viewing ray; the camera centre
comes from ``focal_px`` (homography decomposition, or nadir = principal point for the affine) or
from a measured ``camera_height_cm``.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..datafile import read_data_file, write_atomic
from .errors import CalibrationError
from ..geometry import BALL_DIAMETER_CM, TABLE_SIZE_CM, TableFrame

CORNER_ORDER = ("bottom_right", "bottom_left", "top_left", "top_right")
DEFAULT_TABLE_CM = TABLE_SIZE_CM
FORMAT_VERSION = 1


def table_corners_cm(table_size_cm: Sequence[float] = DEFAULT_TABLE_CM) -> np.ndarray:
    w, h = float(table_size_cm[0]), float(table_size_cm[1])
    return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])


def _as_points(pts: Any, name: str = "points") -> np.ndarray:
    a = np.asarray(pts, dtype=float)
    if a.ndim == 1 and a.size == 2:
        a = a.reshape(1, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must be an Nx2 array, got shape {a.shape}")
    return a


def apply_affine(M: np.ndarray, pts: Any) -> np.ndarray:
    p = _as_points(pts)
    return p @ np.asarray(M)[:, :2].T + np.asarray(M)[:, 2]


def apply_homography(H: np.ndarray, pts: Any) -> np.ndarray:
    p = _as_points(pts)
    q = np.column_stack([p, np.ones(len(p))]) @ np.asarray(H).T
    return q[:, :2] / q[:, 2:3]


def affine_from_corners(corners_px: Any, table_size_cm: Sequence[float] = DEFAULT_TABLE_CM) -> np.ndarray:
    """The paper's 2x3 M (pixel -> W cm) from the first three corners (exact on them)."""
    c = _as_points(corners_px, "corners_px")
    if len(c) < 3:
        raise ValueError(f"need at least 3 corners, got {len(c)}")
    src = np.column_stack([c[:3], np.ones(3)])
    if abs(np.linalg.det(src)) < 1e-6:
        raise ValueError("the three corners are collinear")
    dst = table_corners_cm(table_size_cm)[:3]
    return np.linalg.solve(src, dst).T  # rows: x' and y' coefficients


def homography_from_corners(corners_px: Any, table_size_cm: Sequence[float] = DEFAULT_TABLE_CM) -> np.ndarray:
    """3x3 H (pixel -> W cm) from the four corners (direct linear solve, exact on them)."""
    c = _as_points(corners_px, "corners_px")
    if len(c) != 4:
        raise ValueError(f"a homography needs exactly 4 corners, got {len(c)}")
    w = table_corners_cm(table_size_cm)
    A, b = [], []
    for (u, v), (x, y) in zip(c, w):
        A.append([u, v, 1, 0, 0, 0, -u * x, -v * x]); b.append(x)
        A.append([0, 0, 0, u, v, 1, -u * y, -v * y]); b.append(y)
    A_, b_ = np.array(A), np.array(b)
    if abs(np.linalg.det(A_)) < 1e-12:
        raise ValueError("degenerate corners: three of them are collinear")
    h = np.linalg.solve(A_, b_)
    return np.append(h, 1.0).reshape(3, 3)


def local_scale_px_per_cm(pixel_to_w: np.ndarray, at_px: Any) -> float:
    """Pixels per cm of the table plane at a pixel (sqrt of the inverse Jacobian determinant)."""
    p = _as_points(at_px)[0]
    e = 0.5
    pts = np.array([p, p + [e, 0], p + [0, e]])
    q = (apply_affine(pixel_to_w, pts) if pixel_to_w.shape == (2, 3) else apply_homography(pixel_to_w, pts))
    J = np.column_stack([(q[1] - q[0]) / e, (q[2] - q[0]) / e])  # cm per px
    return 1.0 / math.sqrt(abs(np.linalg.det(J)))


def camera_center_from_homography(H_px_to_w: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera centre (x, y, height above the table) in W cm from the plane homography and K."""
    G = np.linalg.inv(K) @ np.linalg.inv(H_px_to_w)  # ~ [r1 r2 t]
    lam = 2.0 / (np.linalg.norm(G[:, 0]) + np.linalg.norm(G[:, 1]))
    G = G * lam
    if G[2, 2] < 0:
        G = -G
    r1, r2, t = G[:, 0], G[:, 1], G[:, 2]
    U, _, Vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
    R = U @ Vt
    C = -R.T @ t
    return np.array([C[0], C[1], abs(C[2])])


def parallax_correct(table_pts: Any, camera_center_cm: Sequence[float], height_cm: float) -> np.ndarray:
    """Move table-plane points to where a point ``height_cm`` above the table projects vertically.

    The ray from the camera centre through the point's image meets the table at ``table_pts``;
    the point itself lies on that ray at ``height_cm`` above the table.
    """
    p = _as_points(table_pts)
    cx, cy, ch = (float(v) for v in camera_center_cm)
    if not ch > height_cm:
        raise ValueError(f"camera height {ch} cm must exceed the object height {height_cm} cm")
    k = (ch - height_cm) / ch
    return np.array([cx, cy]) + (p - [cx, cy]) * k


# The W -> base block is the arm driver's TableFrame: one type for one concept.
TableToBase = TableFrame


@dataclass(frozen=True)
class Calibration:
    table_size_cm: tuple[float, float]
    corners_px: np.ndarray  # 3x2 or 4x2, CORNER_ORDER
    affine: np.ndarray  # 2x3 pixel -> W cm
    homography: np.ndarray | None  # 3x3 pixel -> W cm (four corners)
    resolution: tuple[int, int]  # (width, height) of the frames it was made from
    source: str = ""
    name: str = ""
    created: str = ""
    residuals_cm: dict[str, float] = field(default_factory=dict)
    model: str = "affine"  # which map detection uses: "affine" or "homography"
    focal_px: float | None = None
    camera_center_cm: tuple[float, float, float] | None = None  # x, y, height above the table
    ball_diameter_cm: float = BALL_DIAMETER_CM
    table_to_base: TableToBase | None = None

    @property
    def pixel_to_table_matrix(self) -> np.ndarray:
        return self.homography if self.model == "homography" else self.affine

    def pixel_to_table(self, pts_px: Any) -> np.ndarray:
        """Map pixels to the table plane (no parallax correction)."""
        if self.model == "homography":
            return apply_homography(self.homography, pts_px)
        return apply_affine(self.affine, pts_px)

    def table_to_pixel(self, pts_cm: Any) -> np.ndarray:
        if self.model == "homography":
            return apply_homography(np.linalg.inv(self.homography), pts_cm)
        A = np.vstack([self.affine, [0.0, 0.0, 1.0]])
        return apply_affine(np.linalg.inv(A)[:2], pts_cm)

    def ball_to_table(self, pts_px: Any) -> np.ndarray:
        """Image of ball centres -> the balls' resting points in W (parallax-corrected if possible)."""
        p = self.pixel_to_table(pts_px)
        if self.camera_center_cm is None:
            return p
        return parallax_correct(p, self.camera_center_cm, self.ball_diameter_cm / 2.0)

    def px_per_cm(self) -> float:
        """Table-plane scale at the table centre."""
        centre = self.table_to_pixel(np.array(self.table_size_cm) / 2.0)
        return local_scale_px_per_cm(self.pixel_to_table_matrix, centre)

    def ball_radius_px(self) -> float:
        r = self.ball_diameter_cm / 2.0
        mag = 1.04 if self.camera_center_cm is None else self.camera_center_cm[2] / (self.camera_center_cm[2] - r)
        return r * self.px_per_cm() * mag

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "version": FORMAT_VERSION,
            "name": self.name,
            "created": self.created,
            "source": self.source,
            "resolution": [int(self.resolution[0]), int(self.resolution[1])],
            "table_size_cm": [float(v) for v in self.table_size_cm],
            "corner_order": list(CORNER_ORDER[: len(self.corners_px)]),
            "corners_px": [[round(float(u), 4), round(float(v), 4)] for u, v in self.corners_px],
            "model": self.model,
            "affine": [[float(v) for v in row] for row in self.affine],
            "homography": None if self.homography is None else [[float(v) for v in row] for row in self.homography],
            "residuals_cm": {k: float(v) for k, v in self.residuals_cm.items()},
            "ball_diameter_cm": float(self.ball_diameter_cm),
            "camera": None if self.camera_center_cm is None and self.focal_px is None else {
                "focal_px": None if self.focal_px is None else float(self.focal_px),
                "center_cm": None if self.camera_center_cm is None else [float(v) for v in self.camera_center_cm],
            },
        }
        if self.table_to_base is not None:
            d["table_to_base"] = {"matrix": [[float(v) for v in row] for row in self.table_to_base.matrix],
                                  "plane_z_m": float(self.table_to_base.plane_z_m)}
        return d


# -- what a calibration may hold: one set of checks, for the file loader and for calibrate_from_corners
# (so no calibration is made that the loader refuses). Each raises ValueError saying what is wrong;
# the loader names the file's field, calibrate_from_corners its argument.

MAX_TABLE_CM = 1000.0  # a table side: at most 10 m
MAX_CAMERA_CM = 1000.0  # the camera centre: within 10 m of W's origin, at most 10 m above the table
FOCAL_PX_RANGE = (1.0, 1e6)  # a focal length in pixels
CORNER_REACH = 1.0  # a corner lies at most this many frame widths (heights) beyond the frame's edges


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


def check_table_size(ts: Any) -> tuple[float, float]:
    """The table's (width, height) in cm: two finite numbers, each above 0 and at most MAX_TABLE_CM."""
    if (not isinstance(ts, (list, tuple)) or len(ts) != 2
            or not all(_finite_number(v) and 0 < v <= MAX_TABLE_CM for v in ts)):
        raise ValueError(f"expected [width, height] in cm, each above 0 and at most {MAX_TABLE_CM:g}, "
                         f"got {list(ts) if isinstance(ts, tuple) else ts!r}")
    return float(ts[0]), float(ts[1])


def check_corners(corners: np.ndarray, resolution: Sequence[int]) -> None:
    """Each corner a finite pixel position no further than CORNER_REACH frame sizes beyond the frame."""
    w, h = int(resolution[0]), int(resolution[1])
    for name, (u, v) in zip(CORNER_ORDER, np.asarray(corners, dtype=float)):
        if not (math.isfinite(u) and math.isfinite(v)):
            raise ValueError(f"the {name} corner ({u}, {v}) is not a finite pixel position")
        if not (-CORNER_REACH * w <= u <= (1 + CORNER_REACH) * w and -CORNER_REACH * h <= v <= (1 + CORNER_REACH) * h):
            raise ValueError(f"the {name} corner ({u:.6g}, {v:.6g}) px lies far outside the {w}x{h} frame")


def check_ball_diameter(ball_cm: Any, table_size_cm: Sequence[float]) -> float:
    """The ball's diameter in cm: finite, above 0 and below the table's shorter side."""
    side = min(table_size_cm)
    if not (_finite_number(ball_cm) and 0 < ball_cm < side):
        raise ValueError(f"expected a diameter in cm above 0 and below the table's shorter side ({side:g} cm), "
                         f"got {ball_cm!r}")
    return float(ball_cm)


def check_focal_px(focal_px: Any) -> float:
    """A focal length in pixels: a finite number in FOCAL_PX_RANGE."""
    lo, hi = FOCAL_PX_RANGE
    if not (_finite_number(focal_px) and lo <= focal_px <= hi):
        raise ValueError(f"expected a focal length in pixels, from {lo:g} to {hi:g}, got {focal_px!r}")
    return float(focal_px)


def check_camera_centre(centre: Sequence[float], ball_diameter_cm: float) -> tuple[float, float, float]:
    """The camera centre (x, y, height above the table) in W cm: finite, higher than the ball, at most
    MAX_CAMERA_CM up and within MAX_CAMERA_CM of W's origin."""
    x, y, h = (float(v) for v in centre)
    if not all(math.isfinite(v) for v in (x, y, h)):
        raise ValueError(f"({x}, {y}, {h}) cm is not a finite position")
    if not ball_diameter_cm < h <= MAX_CAMERA_CM:
        raise ValueError(f"height {h:.6g} cm must exceed the ball diameter {ball_diameter_cm:g} cm and be at most "
                         f"{MAX_CAMERA_CM:g} cm")
    if max(abs(x), abs(y)) > MAX_CAMERA_CM:
        raise ValueError(f"({x:.6g}, {y:.6g}) cm is more than {MAX_CAMERA_CM:g} cm from the table's origin")
    return x, y, h


def _argument(name: str, check: Any, *args: Any) -> Any:
    """``check(*args)``, its ValueError naming the argument ``name``."""
    try:
        return check(*args)
    except ValueError as e:
        raise ValueError(f"{name}: {e}") from None


def _camera_centre(M: np.ndarray, H: np.ndarray | None, pp: np.ndarray, focal_px: float | None,
                   camera_height_cm: float | None, ball_diameter_cm: float) -> tuple[float, float, float] | None:
    """Where the camera is above W (cm), for parallax correction: from the focal length (through the
    homography, or the affine map's scale at the principal point), the height given overriding."""
    centre = None
    if focal_px is not None:
        focal_px = _argument("focal_px", check_focal_px, focal_px)
        if H is not None:
            K = np.array([[focal_px, 0, pp[0]], [0, focal_px, pp[1]], [0, 0, 1.0]])
            centre = tuple(float(v) for v in camera_center_from_homography(H, K))
        else:
            nadir = apply_affine(M, pp)[0]
            height = focal_px / local_scale_px_per_cm(M, pp)
            centre = (float(nadir[0]), float(nadir[1]), float(height))
        if camera_height_cm is None:  # the height comes from the focal length: a wrong one shows here
            try:
                check_camera_centre(centre, ball_diameter_cm)
            except ValueError as e:
                raise ValueError(f"focal_px {focal_px:g} places the camera at {_cm3(centre)} cm: {e} "
                                 f"(is it the focal length in pixels?)") from None
    if camera_height_cm is not None:
        if not _finite_number(camera_height_cm):
            raise ValueError(f"camera_height_cm: expected a finite number of cm, got {camera_height_cm!r}")
        if centre is None:
            nadir = (apply_homography(H, pp) if H is not None else apply_affine(M, pp))[0]
            centre = (float(nadir[0]), float(nadir[1]), float(camera_height_cm))
        else:
            centre = (centre[0], centre[1], float(camera_height_cm))
        centre = _argument("camera_height_cm", check_camera_centre, centre, ball_diameter_cm)
    return centre


def _cm3(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in p) + ")"


def calibrate_from_corners(
    corners_px: Any,
    table_size_cm: Sequence[float] = DEFAULT_TABLE_CM,
    resolution: Sequence[int] = (1920, 1080),
    *,
    source: str = "",
    name: str = "",
    focal_px: float | None = None,
    principal_point: Sequence[float] | None = None,
    camera_height_cm: float | None = None,
    ball_diameter_cm: float = BALL_DIAMETER_CM,
    table_to_base: TableToBase | None = None,
) -> Calibration:
    """Build a calibration from 3 or 4 corners (CORNER_ORDER). Residuals are in cm of W."""
    c = _as_points(corners_px, "corners_px")
    if len(c) not in (3, 4):
        raise ValueError(f"need 3 or 4 corners (bottom-right, bottom-left, top-left[, top-right]), got {len(c)}")
    ts = _argument("table_size_cm", check_table_size, tuple(table_size_cm))
    _argument("corners_px", check_corners, c, resolution)
    ball_diameter_cm = _argument("ball_diameter_cm", check_ball_diameter, ball_diameter_cm, ts)
    M = affine_from_corners(c, ts)
    wc = table_corners_cm(ts)
    res: dict[str, float] = {
        "affine_max": float(np.max(np.linalg.norm(apply_affine(M, c[:3]) - wc[:3], axis=1)))}
    H = None
    if len(c) == 4:
        H = homography_from_corners(c, ts)
        res["affine_fourth_corner"] = float(np.linalg.norm(apply_affine(M, c[3:]) - wc[3:]))
        res["homography_max"] = float(np.max(np.linalg.norm(apply_homography(H, c) - wc, axis=1)))
    model = "homography" if H is not None else "affine"
    pp = (np.array(principal_point, float) if principal_point is not None
          else (np.array(resolution, float) - 1.0) / 2.0)
    centre = _camera_centre(M, H, pp, focal_px, camera_height_cm, ball_diameter_cm)
    cal = Calibration(
        table_size_cm=ts, corners_px=c.copy(), affine=M, homography=H,
        resolution=(int(resolution[0]), int(resolution[1])), source=source, name=name,
        created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        residuals_cm=res, model=model, focal_px=focal_px, camera_center_cm=centre,
        ball_diameter_cm=float(ball_diameter_cm), table_to_base=table_to_base)
    if table_to_base is not None:
        _validate_table_to_base(cal.to_dict()["table_to_base"])
    return cal


# -- file I/O and validation ------------------------------------------------------------------

def _bad(field_name: str, why: str) -> CalibrationError:
    return CalibrationError(f"calibration field '{field_name}': {why}")


def _field(field_name: str, check: Any, *args: Any) -> Any:
    """``check(*args)`` (one of the checks above), its ValueError naming the file's field."""
    try:
        return check(*args)
    except ValueError as e:
        raise _bad(field_name, str(e)) from None


def _matrix(d: dict, key: str, shape: tuple[int, int], prefix: str = "") -> np.ndarray:
    name = prefix + key
    if key not in d or d[key] is None:
        raise _bad(name, "missing")
    try:
        a = np.array(d[key], dtype=float)
    except (TypeError, ValueError):
        raise _bad(name, f"expected a {shape[0]}x{shape[1]} matrix of numbers, got {d[key]!r}") from None
    if a.shape != shape:
        raise _bad(name, f"expected shape {shape[0]}x{shape[1]}, got {'x'.join(map(str, a.shape)) or 'scalar'}")
    if not np.all(np.isfinite(a)):
        raise _bad(name, "contains a non-finite number")
    return a


def _number(d: dict, key: str, prefix: str = "") -> float:
    name = prefix + key
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _bad(name, f"expected a finite number, got {v!r}")
    return float(v)


def _validate_table_to_base(t: Any) -> TableToBase:
    if not isinstance(t, dict):
        raise _bad("table_to_base", f"expected a mapping with 'matrix' and 'plane_z_m', got {t!r}")
    m = _matrix(t, "matrix", (2, 3), "table_to_base.")
    z = _number(t, "plane_z_m", "table_to_base.")
    if abs(z) > 2.0:
        raise _bad("table_to_base.plane_z_m", f"{z} m is not a plausible plane height (|z| <= 2 m)")
    sv = np.linalg.svd(m[:, :2], compute_uv=False)
    if not np.all(np.abs(sv / 0.01 - 1.0) < 0.05):
        raise _bad("table_to_base.matrix", f"the 2x2 part must be near-isometric with scale 0.01 m/cm "
                                           f"(singular values {sv[0]:.5f}, {sv[1]:.5f})")
    if np.any(np.abs(m[:, 2]) > 3.0):
        raise _bad("table_to_base.matrix", f"translation {m[:, 2].tolist()} m is beyond 3 m")
    return TableToBase(matrix=m, plane_z_m=z)


def _sizes(d: dict) -> tuple[tuple[int, int], tuple[float, float]]:
    """The file's header fields checked; its resolution and table size."""
    if d.get("version") != FORMAT_VERSION:
        raise _bad("version", f"expected {FORMAT_VERSION}, got {d.get('version')!r}")
    for key in ("name", "created", "source"):
        if not isinstance(d.get(key, ""), str):
            raise _bad(key, f"expected a string, got {d.get(key)!r}")
    res = d.get("resolution")
    if (not isinstance(res, (list, tuple)) or len(res) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in res)):
        raise _bad("resolution", f"expected [width, height] positive integers, got {res!r}")
    return (res[0], res[1]), _field("table_size_cm", check_table_size, d.get("table_size_cm"))


def _maps(d: dict, res: tuple[int, int], ts: tuple[float, float]
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, str]:
    """Corners, the affine map, the homography (or None) and the model, each checked on the corners."""
    corners = d.get("corners_px")
    n = len(corners) if isinstance(corners, (list, tuple)) else 0
    if n not in (3, 4):
        raise _bad("corners_px", f"expected 3 or 4 [u, v] points, got {corners!r}")
    c = _matrix(d, "corners_px", (n, 2))
    _field("corners_px", check_corners, c, res)
    order = d.get("corner_order")
    if order is not None and list(order) != list(CORNER_ORDER[:n]):
        raise _bad("corner_order", f"expected {list(CORNER_ORDER[:n])}, got {order!r}")
    M = _matrix(d, "affine", (2, 3))
    wc = table_corners_cm(ts)
    err = float(np.max(np.linalg.norm(apply_affine(M, c[:3]) - wc[:3], axis=1)))
    if err > 0.5:
        raise _bad("affine", f"does not map corners_px to the table corners (error {err:.2f} cm)")
    H = None
    if d.get("homography") is not None:
        if n != 4:
            raise _bad("homography", "needs 4 corners_px")
        H = _matrix(d, "homography", (3, 3))
        if abs(np.linalg.det(H)) < 1e-15:
            raise _bad("homography", "is singular")
        err = float(np.max(np.linalg.norm(apply_homography(H, c) - wc, axis=1)))
        if err > 0.5:
            raise _bad("homography", f"does not map corners_px to the table corners (error {err:.2f} cm)")
    model = d.get("model", "homography" if H is not None else "affine")
    if model not in ("affine", "homography"):
        raise _bad("model", f"expected 'affine' or 'homography', got {model!r}")
    if model == "homography" and H is None:
        raise _bad("model", "is 'homography' but no homography is given")
    return c, M, H, model


def _residuals(d: dict) -> dict[str, float]:
    residuals = d.get("residuals_cm", {}) or {}
    if not isinstance(residuals, dict):
        raise _bad("residuals_cm", f"expected a mapping, got {residuals!r}")
    for k, v in residuals.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise _bad(f"residuals_cm.{k}", f"expected a finite number >= 0, got {v!r}")
    return {k: float(v) for k, v in residuals.items()}


def _camera(d: dict, ball: float) -> tuple[float | None, tuple[float, float, float] | None]:
    """The camera block: focal length (px) and centre (cm), each optional."""
    focal, centre = None, None
    cam = d.get("camera")
    if cam is None:
        return focal, centre
    if not isinstance(cam, dict):
        raise _bad("camera", f"expected a mapping with focal_px and center_cm, got {cam!r}")
    if cam.get("focal_px") is not None:
        focal = _field("camera.focal_px", check_focal_px, cam["focal_px"])
    if cam.get("center_cm") is not None:
        cc = _matrix({"center_cm": [cam["center_cm"]]}, "center_cm", (1, 3), "camera.")[0]
        centre = _field("camera.center_cm", check_camera_centre, cc, ball)
    return focal, centre


def calibration_from_dict(d: Any) -> Calibration:
    """Validate every field; raise CalibrationError naming the first bad one."""
    if not isinstance(d, dict):
        raise CalibrationError(f"calibration must be a mapping, got {type(d).__name__}")
    res, ts = _sizes(d)
    c, M, H, model = _maps(d, res, ts)
    residuals = _residuals(d)
    ball = _field("ball_diameter_cm", check_ball_diameter, d["ball_diameter_cm"], ts) \
        if "ball_diameter_cm" in d else BALL_DIAMETER_CM
    focal, centre = _camera(d, ball)
    t2b = _validate_table_to_base(d["table_to_base"]) if d.get("table_to_base") is not None else None
    return Calibration(
        table_size_cm=ts, corners_px=c, affine=M, homography=H, resolution=res, source=d.get("source", ""),
        name=d.get("name", ""), created=str(d.get("created", "")), residuals_cm=residuals,
        model=model, focal_px=focal, camera_center_cm=centre, ball_diameter_cm=ball, table_to_base=t2b)


def calibration_text(cal: Calibration, path: str | Path) -> str:
    """The file ``path`` would hold for ``cal``: YAML (JSON for a .json suffix). It passes the loader's
    checks first, as it will be read back (CalibrationError naming the field otherwise)."""
    p = Path(path)
    d = cal.to_dict()
    if not d["name"]:
        d["name"] = p.stem
    calibration_from_dict(json.loads(json.dumps(d)))
    if p.suffix.lower() == ".json":
        return json.dumps(d, indent=2) + "\n"
    import yaml

    header = ("# neucf-hw camera calibration: pixel -> table frame W (cm).\n"
              "# Corner order: bottom-right (W origin), bottom-left, top-left[, top-right].\n")
    return header + yaml.safe_dump(d, sort_keys=False, default_flow_style=None)


def save_calibration(cal: Calibration, path: str | Path) -> Path:
    """Write ``calibration_text`` atomically (nothing is written when it fails the loader's checks)."""
    p = Path(path)
    text = calibration_text(cal, p)
    p.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(p, text)
    return p


def load_calibration(path: str | Path) -> Calibration:
    p = Path(path)
    data = read_data_file(p, "calibration file", CalibrationError)
    try:
        return calibration_from_dict(data)
    except CalibrationError as e:
        raise CalibrationError(f"{p}: {e}") from None


def with_table_to_base(cal: Calibration, matrix: Any, plane_z_m: float) -> Calibration:
    t = _validate_table_to_base({"matrix": np.asarray(matrix, float).tolist(), "plane_z_m": plane_z_m})
    return replace(cal, table_to_base=t)
