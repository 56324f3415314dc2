"""A C2 cubic spline and the running filters the Cartesian time warp smooths with."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_banded as _solve_banded

__all__ = ["ClampedSpline", "min_filter", "box_filter"]


class ClampedSpline:
    """C2 cubic spline through rows ``y`` at increasing ``x``, first derivatives ``d0`` / ``d1``
    at the ends (clamped). Slopes from the tridiagonal system, Hermite evaluation. (scipy's
    CubicSpline does the same; its import alone costs the first plan ~0.3 s.)"""

    def __init__(self, x: np.ndarray, y: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> None:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        n = len(x)
        h = np.diff(x)
        delta = np.diff(y, axis=0) / h[:, None]
        m = np.empty_like(y)
        m[0], m[-1] = d0, d1
        if n > 2:
            # h_i m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_{i-1} m_{i+1} = 3 (h_i d_{i-1} + h_{i-1} d_i)
            hl, hr = h[:-1], h[1:]
            rhs = 3.0 * (hr[:, None] * delta[:-1] + hl[:, None] * delta[1:])
            rhs[0] -= hr[0] * m[0]
            rhs[-1] -= hl[-1] * m[-1]
            ab = np.zeros((3, n - 2))
            ab[0, 1:] = hl[:-1]  # upper diagonal: coefficient of m_{i+1} in row i
            ab[1] = 2.0 * (hl + hr)
            ab[2, :-1] = hr[1:]  # lower diagonal: coefficient of m_{i-1} in row i
            m[1:-1] = _solve_banded((1, 1), ab, rhs)
        self.x, self.y, self.m, self.h = x, y, m, h

    def __call__(self, xq: np.ndarray, nu: int = 0) -> np.ndarray:
        x, y, m, h = self.x, self.y, self.m, self.h
        xq = np.clip(np.asarray(xq, dtype=float), x[0], x[-1])
        i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, len(x) - 2)
        hi = h[i][:, None]
        t = ((xq - x[i]) / h[i])[:, None]
        y0, y1, m0, m1 = y[i], y[i + 1], m[i] * hi, m[i + 1] * hi
        if nu == 0:
            t2 = t * t
            t3 = t2 * t
            return ((2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * m0
                    + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * m1)
        t2 = t * t
        return ((6 * t2 - 6 * t) * (y0 - y1) + (3 * t2 - 4 * t + 1) * m0 + (3 * t2 - 2 * t) * m1) / hi


def min_filter(a: np.ndarray, radius: int) -> np.ndarray:
    """Running minimum over [i - radius, i + radius] (edges: the window inside the array)."""
    padded = np.pad(a, radius, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * radius + 1).min(axis=1)


def box_filter(a: np.ndarray, width: int) -> np.ndarray:
    """Running mean over ``width`` samples centred on each (edges padded with the edge value)."""
    left = width // 2
    padded = np.pad(a, (left, width - 1 - left), mode="edge")
    c = np.concatenate([[0.0], np.cumsum(padded)])
    return (c[width:] - c[:-width]) / width


