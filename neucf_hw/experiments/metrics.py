"""Trajectory metrics of the paper's Tables I-III.  Formulas and decisions: METRICS.md.

Inputs are sample arrays t (s), x, y (cm) in the table frame W.  Timestamps may be uneven and
unsorted: :func:`clean` sorts them, drops non-finite samples and averages samples that share a
timestamp; derivative-based metrics then resample onto a uniform grid.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.signal import savgol_filter
from ..geometry import TABLE_SIZE_CM

# Defaults (documented in METRICS.md).
DERIVATIVE_RATE_HZ = 50.0
SG_WINDOW_S = 0.5
SG_POLYORDER = 3
MOVING_SPEED_CM_S = 0.05
SECOND_DIFF_RATE_HZ = 5.0
FRACTAL_SCALES = 50


def clean(t: Sequence[float], x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted, finite samples with unique timestamps (duplicates averaged)."""
    ta, xa, ya = (np.asarray(a, dtype=float).ravel() for a in (t, x, y))
    if not (ta.size == xa.size == ya.size):
        raise ValueError(f"t, x, y must have equal lengths, got {ta.size}, {xa.size}, {ya.size}")
    ok = np.isfinite(ta) & np.isfinite(xa) & np.isfinite(ya)
    ta, xa, ya = ta[ok], xa[ok], ya[ok]
    if ta.size < 2:
        raise ValueError(f"need at least 2 finite samples, got {ta.size}")
    order = np.argsort(ta, kind="stable")
    ta, xa, ya = ta[order], xa[order], ya[order]
    tu, inv, counts = np.unique(ta, return_inverse=True, return_counts=True)
    if tu.size != ta.size:
        xa = np.bincount(inv, weights=xa) / counts
        ya = np.bincount(inv, weights=ya) / counts
    if tu.size < 2:
        raise ValueError("need samples at at least 2 distinct timestamps")
    return tu, xa, ya


def resample(t: np.ndarray, x: np.ndarray, y: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation onto t0, t0 + 1/rate, ... <= t_end.  Returns (tu, P) with P of shape (n, 2)."""
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    n = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    tu = t[0] + np.arange(n) / rate_hz
    return tu, np.column_stack([np.interp(tu, t, x), np.interp(tu, t, y)])


# --- geometry -------------------------------------------------------------------------------

def path_length(x: Sequence[float], y: Sequence[float]) -> float:
    """Sum of the polyline's segment lengths (cm)."""
    return float(np.sum(np.hypot(np.diff(np.asarray(x, float)), np.diff(np.asarray(y, float)))))


def final_error(x: Sequence[float], y: Sequence[float], target: Sequence[float]) -> tuple[float, float, float]:
    """|x_end - x_target|, |y_end - y_target| and the Euclidean distance (cm), from the last sample."""
    ex = abs(float(np.asarray(x)[-1]) - float(target[0]))
    ey = abs(float(np.asarray(y)[-1]) - float(target[1]))
    return ex, ey, math.hypot(ex, ey)


def straightness_r2(x: Sequence[float], y: Sequence[float]) -> float:
    """Rotation-invariant r^2 from the principal axes: ((l1 - l2) / (l1 + l2))^2.

    l1 >= l2 are the eigenvalues of the x-y covariance.  This equals the ordinary least-squares
    r^2 (squared Pearson correlation) measured in a frame where the path's principal axis is at
    45 degrees, i.e. the largest OLS r^2 over all rotations of the frame.  1 for any straight
    line (vertical included), 0 for an isotropic point cloud (a circle).
    """
    P = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    if P.shape[0] < 2:
        raise ValueError("need at least 2 points")
    lam = np.linalg.eigvalsh(np.cov(P, rowvar=False, bias=True))
    l2, l1 = float(max(lam[0], 0.0)), float(lam[1])
    if l1 <= 0:
        return float("nan")  # all points identical
    return ((l1 - l2) / (l1 + l2)) ** 2


def ols_r2(x: Sequence[float], y: Sequence[float]) -> float:
    """Plain r^2 of regressing y on x in the table axes (NaN when x or y is constant)."""
    xa, ya = np.asarray(x, float), np.asarray(y, float)
    sx, sy = xa.std(), ya.std()
    if sx == 0 or sy == 0:
        return float("nan")
    return float(np.mean((xa - xa.mean()) * (ya - ya.mean())) / (sx * sy)) ** 2


# --- derivatives ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Derivatives:
    t: np.ndarray  # uniform grid, s
    p: np.ndarray  # (n, 2) smoothed position, cm
    v: np.ndarray  # cm/s
    a: np.ndarray  # cm/s^2
    j: np.ndarray  # cm/s^3


def derivatives(
    t: Sequence[float], x: Sequence[float], y: Sequence[float], *,
    rate_hz: float = DERIVATIVE_RATE_HZ, window_s: Optional[float] = SG_WINDOW_S, polyorder: int = SG_POLYORDER,
) -> Derivatives:
    """Resample at rate_hz, then Savitzky-Golay derivatives (window_s, polyorder).

    window_s=None uses repeated central differences (np.gradient) instead.  A cubic fitted by a
    polyorder-3 filter is reproduced exactly, so analytic cubics give exact derivatives.
    """
    tc, xc, yc = clean(t, x, y)
    tu, P = resample(tc, xc, yc, rate_hz)
    dt = 1.0 / rate_hz
    n = P.shape[0]
    win = 0 if window_s is None else int(round(window_s * rate_hz)) | 1
    win = min(win, n if n % 2 else n - 1)
    if window_s is None or win <= polyorder or n < 4:
        v = np.gradient(P, dt, axis=0) if n > 1 else np.zeros_like(P)
        a = np.gradient(v, dt, axis=0) if n > 1 else np.zeros_like(P)
        j = np.gradient(a, dt, axis=0) if n > 1 else np.zeros_like(P)
        return Derivatives(tu, P, v, a, j)
    sg = [savgol_filter(P, win, polyorder, deriv=d, delta=dt, axis=0, mode="interp") for d in range(4)]
    j = sg[3] if polyorder >= 3 else np.gradient(sg[2], dt, axis=0)
    return Derivatives(tu, sg[0], sg[1], sg[2], j)


def tangential(d: Derivatives, moving_speed: float = MOVING_SPEED_CM_S) -> tuple[np.ndarray, np.ndarray]:
    """d|v|/dt and d^2|v|/dt^2 on the samples where |v| >= moving_speed.

    d|v|/dt = v.a / |v|;  d^2|v|/dt^2 = (|a|^2 + v.j) / |v| - (v.a)^2 / |v|^3.
    """
    speed = np.linalg.norm(d.v, axis=1)
    m = speed >= moving_speed
    v, a, j, s = d.v[m], d.a[m], d.j[m], speed[m]
    va = np.sum(v * a, axis=1)
    at = va / s
    jt = (np.sum(a * a, axis=1) + np.sum(v * j, axis=1)) / s - va**2 / s**3
    return at, jt


def _mean_sd(a: np.ndarray) -> tuple[float, float]:
    if a.size == 0:
        return float("nan"), float("nan")
    return float(np.mean(a)), float(np.std(a))


def motion_stats(t: Sequence[float], x: Sequence[float], y: Sequence[float], **kw) -> dict[str, float]:
    """Acceleration and jerk: mean and population sd of signed series, per axis and tangential."""
    moving = kw.pop("moving_speed", MOVING_SPEED_CM_S)
    d = derivatives(t, x, y, **kw)
    at, jt = tangential(d, moving)
    out: dict[str, float] = {}
    out["accel_mean"], out["accel_sd"] = _mean_sd(at)
    out["jerk_mean"], out["jerk_sd"] = _mean_sd(jt)
    out["accel_abs_mean"] = _mean_sd(np.abs(at))[0]
    out["jerk_abs_mean"] = _mean_sd(np.abs(jt))[0]
    for i, ax in enumerate("xy"):
        out[f"accel_{ax}_mean"], out[f"accel_{ax}_sd"] = _mean_sd(d.a[:, i])
        out[f"jerk_{ax}_mean"], out[f"jerk_{ax}_sd"] = _mean_sd(d.j[:, i])
    out["peak_speed_cm_s"] = float(np.max(np.linalg.norm(d.v, axis=1)))
    return out


def second_derivative_variance(
    t: Sequence[float], x: Sequence[float], y: Sequence[float], *, rate_hz: float = SECOND_DIFF_RATE_HZ,
) -> float:
    """var(D2 x) + var(D2 y), D2 the second difference per sample of positions in METRES.

    Positions are resampled (linear) at rate_hz first.  D2 p ~ p'' / rate^2, so the value scales
    as rate^-4: compare values only at the same rate.
    """
    tc, xc, yc = clean(t, x, y)
    _, P = resample(tc, xc, yc, rate_hz)
    if P.shape[0] < 3:
        return float("nan")
    d2 = np.diff(P / 100.0, n=2, axis=0)
    return float(np.var(d2[:, 0]) + np.var(d2[:, 1]))


# --- box counting ---------------------------------------------------------------------------

def _densify(P: np.ndarray, step: float) -> np.ndarray:
    seg = np.diff(P, axis=0)
    L = np.hypot(seg[:, 0], seg[:, 1])
    k = np.maximum(np.ceil(L / step).astype(int), 1)
    idx = np.repeat(np.arange(len(seg)), k)
    frac = np.concatenate([np.arange(n) / n for n in k])
    return np.vstack([P[idx] + seg[idx] * frac[:, None], P[-1:]])


def box_counts(x: Sequence[float], y: Sequence[float], sizes: Sequence[float],
               origin: Optional[Sequence[float]] = None) -> np.ndarray:
    """Number of grid boxes of side s (grid anchored at origin, default the bbox corner)
    that the polyline passes through, for each s.  The polyline is densified to s_min / 8."""
    P = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    sizes = np.asarray(sizes, float)
    if np.any(sizes <= 0):
        raise ValueError("box sizes must be > 0")
    o = P.min(axis=0) if origin is None else np.asarray(origin, float)
    D = _densify(P, float(sizes.min()) / 8) - o
    counts = []
    for s in sizes:
        ij = np.floor(D / s).astype(np.int64)
        key = (ij[:, 0] - ij[:, 0].min()) * (int(ij[:, 1].max() - ij[:, 1].min()) + 1) + (ij[:, 1] - ij[:, 1].min())
        counts.append(np.unique(key).size)
    return np.asarray(counts)


def fractal_dimension(
    x: Sequence[float], y: Sequence[float], *, n_scales: int = FRACTAL_SCALES,
    min_frac: float = 1 / 512, max_frac: float = 1 / 4,
) -> float:
    """Box-counting dimension: slope of log N(s) vs log(1/s) over n_scales log-spaced sizes
    from min_frac to max_frac of the path's larger bbox side (~1 for a smooth curve)."""
    P = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    extent = float(np.max(P.max(axis=0) - P.min(axis=0)))
    if extent <= 0:
        return float("nan")
    sizes = np.geomspace(extent * min_frac, extent * max_frac, n_scales)
    n = box_counts(x, y, sizes)
    return float(np.polyfit(np.log(1 / sizes), np.log(n), 1)[0])


def fractal_slope_table_grid(
    x: Sequence[float], y: Sequence[float], *, n_scales: int = FRACTAL_SCALES,
    table_cm: tuple[float, float] = TABLE_SIZE_CM, min_size_cm: float = 0.5,
) -> float:
    """Paper-style number: slope of log N(s) vs log s (negative) with a fixed grid on the table
    (origin W (0, 0)) and n_scales sizes from min_size_cm to the table's longer side.  Boxes larger
    than the path saturate N, so the magnitude is below 1 for a straight reach (METRICS.md)."""
    sizes = np.geomspace(min_size_cm, max(table_cm), n_scales)
    n = box_counts(x, y, sizes, origin=(0.0, 0.0))
    return float(np.polyfit(np.log(sizes), np.log(n), 1)[0])


# --- one record ------------------------------------------------------------------------------

def compute_record_metrics(
    t: Sequence[float], x: Sequence[float], y: Sequence[float], target: Optional[Sequence[float]],
) -> dict[str, object]:
    """All metric keys of a result record (see METRICS.md); target None gives NaN errors."""
    tc, xc, yc = clean(t, x, y)
    out: dict[str, object] = {"final_cm": [float(xc[-1]), float(yc[-1])],
                              "duration_s": float(tc[-1] - tc[0])}
    if target is None:
        out.update(error_x_cm=float("nan"), error_y_cm=float("nan"), error_cm=float("nan"))
    else:
        ex, ey, e = final_error(xc, yc, target)
        out.update(error_x_cm=ex, error_y_cm=ey, error_cm=e)
    out["path_length_cm"] = path_length(xc, yc)
    out["r2"] = straightness_r2(xc, yc)
    out["r2_ols"] = ols_r2(xc, yc)
    out.update(motion_stats(tc, xc, yc))
    out["second_derivative_variance"] = second_derivative_variance(tc, xc, yc)
    out["fractal_dimension"] = fractal_dimension(xc, yc)
    out["fractal_slope_table"] = fractal_slope_table_grid(xc, yc)
    return out
