"""The table's placement in the robot base frame, fitted to where the arm put its marker and where the
camera saw it. Pure numpy: no sockets, no devices.

Model. The arm reports its tool at base point b (m). The marker, on the tool axis straight above the
tool point, appears on the table plane at q (W cm, what the camera calibration maps its pixel to),
beyond the tool's own W point p by the parallax factor k about the camera's nadir c:

    p = 100 Q b + t            (Q orthogonal, det +1 or -1; both frames are metric)
    q = c + k (p - c)          (k = H / (H - h): camera height H, marker height h)

so q = 100 k Q b + (k t + (1 - k) c) is a similarity from b to q. It is fitted in closed form
(Umeyama's least squares, a reflection allowed), k is read off its scale, t is recovered with the
nadir, and ``table_to_base`` is the inverse: b = Q^T (p - t) / 100.

Why a similarity with reflection, not a general 2x3 affine: the table frame W and the base frame are
both metric, so the map between them is a rotation plus a translation, mirrored because W to base is a
reflection in 2-D (README, "Frames of reference"). A general affine would absorb shear and unequal
scales that cannot exist between the two frames, needs more points for the same precision, and does
not give the translation + rotation the lab wants to read. The one free scale is physical: the
marker's parallax, which is thus measured instead of asked for. Three points that are not on a line
fix the fit and the reflection (points on a line cannot tell the table from its mirror image); with
four or more, each point is checked against the fit of the others and dropped when it lies more than
``outlier_cm`` away.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import CollinearPointsError, PoorFitError, TooFewPointsError

MIN_POINTS = 3
MIN_SPREAD_CM = 2.0  # the points' standard deviation across their main direction
OUTLIER_CM = 1.0
MAX_RMS_CM = 0.5
PLANE_SCALE_RANGE = (0.95, 2.0)  # marker from slightly below the table plane to half-way up to the camera


@dataclass(frozen=True)
class Similarity:
    """dst = scale * rotation @ src + translation; rotation orthogonal (det +1, or -1: mirrored)."""
    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, pts: np.ndarray) -> np.ndarray:
        return self.scale * np.atleast_2d(pts) @ self.rotation.T + self.translation


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> Similarity:
    """Least-squares similarity from src to dst (Nx2 each), a reflection allowed."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    s, d = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(d.T @ s / len(src))
    rotation = u @ vt  # the best orthogonal matrix; no sign fix, so a reflection is allowed
    scale = float(sig.sum() / (np.sum(s * s) / len(src)))
    return Similarity(scale, rotation, mu_d - scale * rotation @ mu_s)


def spread_cm(points_m: np.ndarray) -> float:
    """Standard deviation of the points across their main direction, in cm (0 for points on a line)."""
    pts = np.asarray(points_m, float)
    if len(pts) < 2:
        return 0.0
    eig = np.linalg.eigvalsh(np.cov((pts - pts.mean(axis=0)).T, bias=True))
    return float(math.sqrt(max(eig[0], 0.0)) * 100.0)


def require_usable(points_m: np.ndarray, what: str = "usable points") -> None:
    """At least MIN_POINTS points, not on a line; else TooFewPointsError / CollinearPointsError."""
    n = len(points_m)
    if n < MIN_POINTS:
        raise TooFewPointsError(f"only {n} {what}, need at least {MIN_POINTS} to fit the table's placement")
    spread = spread_cm(points_m)
    if spread < MIN_SPREAD_CM:
        raise CollinearPointsError(
            f"the {n} {what} lie on a line (spread across it {spread:.2f} cm, need {MIN_SPREAD_CM:g} cm): "
            f"the fit could not tell the table from its mirror image; spread the points over the table")


@dataclass(frozen=True)
class Placement:
    """A W (cm) -> base (m) map, rigid up to a reflection, described the way a lab reads it."""
    matrix: np.ndarray  # 2x3

    @property
    def origin_base_m(self) -> tuple[float, float]:
        return float(self.matrix[0, 2]), float(self.matrix[1, 2])

    @property
    def x_axis_deg(self) -> float:
        """Direction of W's +x axis in the base frame, degrees from base +x toward base +y."""
        return math.degrees(math.atan2(self.matrix[1, 0], self.matrix[0, 0]))

    @property
    def mirrored(self) -> bool:
        return bool(np.linalg.det(self.matrix[:, :2]) < 0)

    def to_base(self, pts_cm: np.ndarray) -> np.ndarray:
        return np.atleast_2d(pts_cm) @ self.matrix[:, :2].T + self.matrix[:, 2]

    def describe(self, table_size_cm: Sequence[float]) -> str:
        cx, cy = self.to_base(np.asarray(table_size_cm, float) / 2.0)[0]
        ox, oy = self.origin_base_m
        return (f"W origin at base ({ox:.4f}, {oy:.4f}) m, table centre at base ({cx:.4f}, {cy:.4f}) m, "
                f"W +x axis at {self.x_axis_deg:.3f} deg{' (mirrored)' if self.mirrored else ''}")


def placement_difference(a: np.ndarray, b: np.ndarray, table_size_cm: Sequence[float]) -> dict[str, float]:
    """How far two placements disagree: the largest distance over the table's corners (mm), the
    distance at the table centre (mm), and the turn between their W +x axes (degrees)."""
    w, h = (float(v) for v in table_size_cm)
    pts = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [w / 2, h / 2]])
    pa, pb = Placement(np.asarray(a, float)), Placement(np.asarray(b, float))
    gap = np.linalg.norm(pa.to_base(pts) - pb.to_base(pts), axis=1) * 1000.0
    turn = (pa.x_axis_deg - pb.x_axis_deg + 180.0) % 360.0 - 180.0
    return {"max_mm": float(gap[:4].max()), "centre_mm": float(gap[4]), "rotation_deg": float(turn),
            "mirrored_differs": float(pa.mirrored != pb.mirrored)}


@dataclass(frozen=True)
class ArmFit:
    matrix: np.ndarray  # W cm -> base m, rigid up to the reflection
    plane_scale: float  # k: the marker's parallax factor about the nadir
    used: np.ndarray  # per input point
    residuals_cm: np.ndarray  # per input point, on the marker's plane; NaN where there is no detection
    dropped: tuple[tuple[int, str], ...]  # (index, why) of points the fit rejected

    @property
    def rms_cm(self) -> float:
        r = self.residuals_cm[self.used]
        return float(math.sqrt(np.mean(r * r)))

    @property
    def max_cm(self) -> float:
        return float(np.max(self.residuals_cm[self.used]))

    def marker_height_cm(self, camera_height_cm: float) -> float:
        return camera_height_cm * (1.0 - 1.0 / self.plane_scale)


def _loo_residual(base: np.ndarray, plane: np.ndarray, used: np.ndarray, i: int, full: Similarity) -> float:
    """Distance of point i from the fit of the other used points (from the full fit when the
    others alone cannot be fitted)."""
    rest = used.copy()
    rest[i] = False
    sim = full
    if spread_cm(base[rest]) >= MIN_SPREAD_CM:
        sim = fit_similarity(base[rest], plane[rest])
    return float(np.linalg.norm(sim.apply(base[i])[0] - plane[i]) * 100.0 / sim.scale)


def _drop_outliers(base: np.ndarray, plane: np.ndarray, used: np.ndarray, outlier_cm: float) -> list[tuple[int, str]]:
    dropped: list[tuple[int, str]] = []
    while used.sum() > MIN_POINTS:
        full = fit_similarity(base[used], plane[used])
        loo = {int(i): _loo_residual(base, plane, used, int(i), full) for i in np.flatnonzero(used)}
        worst = max(loo, key=loo.get)
        if loo[worst] <= outlier_cm:
            break
        used[worst] = False
        dropped.append((worst, f"seen {loo[worst]:.1f} cm from where the other points put it"))
        require_usable(base[used], "points left after dropping outliers")
    return dropped


def fit_arm_placement(base_m: np.ndarray, plane_cm: np.ndarray, nadir_cm: Sequence[float],
                      outlier_cm: float = OUTLIER_CM, max_rms_cm: float = MAX_RMS_CM) -> ArmFit:
    """Fit ``table_to_base`` to the arm's base points (Nx2, m) and the marker's table-plane points
    (Nx2, W cm; NaN rows where the camera did not see it). Raises TooFewPointsError,
    CollinearPointsError or PoorFitError."""
    base, plane = np.asarray(base_m, float).reshape(-1, 2), np.asarray(plane_cm, float).reshape(-1, 2)
    if len(base) != len(plane):
        raise ValueError(f"{len(base)} arm points but {len(plane)} camera points")
    used = np.all(np.isfinite(plane), axis=1) & np.all(np.isfinite(base), axis=1)
    require_usable(base[used])
    dropped = _drop_outliers(base, plane, used, outlier_cm)
    sim = fit_similarity(base[used], plane[used])
    k = sim.scale / 100.0
    residuals = np.full(len(base), np.nan)
    seen = np.all(np.isfinite(plane), axis=1)
    residuals[seen] = np.linalg.norm(sim.apply(base[seen]) - plane[seen], axis=1) / k
    c = np.asarray(nadir_cm, float)
    t_cm = (sim.translation - (1.0 - k) * c) / k
    q_t = sim.rotation.T
    matrix = np.column_stack([q_t / 100.0, -q_t @ t_cm / 100.0])
    fit = ArmFit(matrix, k, used, residuals, tuple(dropped))
    lo, hi = PLANE_SCALE_RANGE
    if not lo <= k <= hi:
        raise PoorFitError(f"the fit's scale says the marker's parallax factor is {k:.3f} (plausible {lo:g}-{hi:g}): "
                           f"check the table size in the camera calibration and that the camera is the calibrated one")
    if fit.rms_cm > max_rms_cm:
        raise PoorFitError(f"the points do not fit one placement of the table: rms residual {fit.rms_cm:.2f} cm "
                           f"(limit {max_rms_cm:g} cm); is the camera the calibrated one, and did it stay put?")
    return fit


def plane_scale_for(height_cm: float, camera_height_cm: float) -> float:
    """k = H / (H - h): how much farther from the nadir a point ``height_cm`` above the table appears
    on the table plane under a camera ``camera_height_cm`` above it."""
    if not camera_height_cm > height_cm >= 0:
        raise ValueError(f"marker height {height_cm} cm must be in [0, camera height {camera_height_cm} cm)")
    return camera_height_cm / (camera_height_cm - height_cm)


def undo_parallax(plane_cm: np.ndarray, nadir_cm: Sequence[float], plane_scale: float) -> np.ndarray:
    """The marker's table-plane points -> the W points straight below it (the tool's)."""
    c = np.asarray(nadir_cm, float)
    return c + (np.asarray(plane_cm, float) - c) / float(plane_scale)


def camera_errors_cm(arm_table_cm: np.ndarray, plane_cm: np.ndarray, nadir_cm: Sequence[float],
                     plane_scale: float) -> np.ndarray:
    """Per point: the distance (cm) between where the arm says its tool is in W and where the camera
    sees the marker, once the marker's parallax is undone; NaN where it was not seen."""
    arm = np.asarray(arm_table_cm, float).reshape(-1, 2)
    seen = undo_parallax(np.asarray(plane_cm, float).reshape(-1, 2), nadir_cm, plane_scale)
    return np.linalg.norm(seen - arm, axis=1)
