"""Metrics on analytic cases (formulas: neucf_hw/experiments/METRICS.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from neucf_hw.experiments import metrics as M


def koch_curve(level: int) -> np.ndarray:
    P = np.array([[0.0, 0.0], [1.0, 0.0]])
    rot = np.array([[0.5, -math.sqrt(3) / 2], [math.sqrt(3) / 2, 0.5]])
    for _ in range(level):
        pts = [P[0]]
        for a, b in zip(P[:-1], P[1:]):
            d = (b - a) / 3
            pts += [a + d, a + d + rot @ d, a + 2 * d, b]
        P = np.array(pts)
    return P


def cubic_reach(p0, pf, T, rate=100.0):
    t = np.arange(0, T + 1e-9, 1 / rate)
    u = t / T
    s = 3 * u**2 - 2 * u**3
    P = np.asarray(p0) + (np.asarray(pf) - np.asarray(p0)) * s[:, None]
    return t, P[:, 0], P[:, 1]


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, 90.0, 135.0])
def test_straight_line(angle_deg):
    a = math.radians(angle_deg)
    s = np.linspace(0, 31.0, 400)
    x, y = 26 + s * math.cos(a), 4 + s * math.sin(a)
    assert M.path_length(x, y) == pytest.approx(31.0, rel=1e-12)
    assert M.straightness_r2(x, y) == pytest.approx(1.0, abs=1e-12)
    assert abs(M.fractal_dimension(x, y) - 1.0) < 0.03
    assert -1.0 < M.fractal_slope_table_grid(x, y) < -0.7  # paper-style: negative, magnitude < 1


def test_vertical_line_r2_defined_but_ols_not():
    y = np.linspace(4, 35, 100)
    x = np.full_like(y, 26.0)
    assert M.straightness_r2(x, y) == pytest.approx(1.0)
    assert math.isnan(M.ols_r2(x, y))


def test_r2_equals_ols_at_45_degrees():
    rng = np.random.default_rng(1)
    u = np.linspace(0, 30, 300)
    v = rng.normal(0, 0.5, u.size)
    uc = u - u.mean()
    v = v - v.mean() - uc * (v @ uc) / (uc @ uc)  # uncorrelated with u: principal axes exactly u, v
    x, y = (u - v) / math.sqrt(2), (u + v) / math.sqrt(2)
    assert M.straightness_r2(x, y) == pytest.approx(M.ols_r2(x, y), rel=1e-9)
    assert M.straightness_r2(x, y) < 0.999


def test_circle():
    th = np.linspace(0, 2 * math.pi, 20001)
    r = 10.0
    x, y = 26 + r * np.cos(th), 24 + r * np.sin(th)
    assert M.path_length(x, y) == pytest.approx(2 * math.pi * r, rel=1e-6)
    assert M.straightness_r2(x, y) < 1e-6
    assert abs(M.fractal_dimension(x, y) - 1.0) < 0.05


def test_koch_curve_dimension():
    K = koch_curve(6)
    d = M.fractal_dimension(K[:, 0], K[:, 1])
    assert abs(d - math.log(4) / math.log(3)) < 0.05


def test_final_error():
    ex, ey, e = M.final_error([0, 27.3], [0, 34.6], (27, 35))
    assert (ex, ey) == pytest.approx((0.3, 0.4))
    assert e == pytest.approx(0.5)


def test_cubic_accelerations_analytic():
    T, p0, pf = 27.5, (26.0, 4.0), (27.0, 35.0)
    t, x, y = cubic_reach(p0, pf, T)
    d = M.derivatives(t, x, y)
    dy = pf[1] - p0[1]
    u = d.t / T
    assert np.allclose(d.a[:, 1], dy * (6 - 12 * u) / T**2, atol=1e-9)
    assert np.allclose(d.j[:, 1], -12 * dy / T**3, atol=1e-9)
    D = math.dist(p0, pf)
    st = M.motion_stats(t, x, y)
    # per axis over the whole record: mean (v_end - v_start)/T = 0, sd = 6 dy / (sqrt(3) T^2)
    assert st["accel_y_mean"] == pytest.approx(0.0, abs=1e-9)
    assert st["accel_y_sd"] == pytest.approx(6 * dy / (math.sqrt(3) * T**2), rel=2e-3)
    assert st["jerk_y_mean"] == pytest.approx(-12 * dy / T**3, rel=1e-6)
    assert st["jerk_y_sd"] == pytest.approx(0.0, abs=1e-9)
    # tangential (combined) = d|v|/dt = D s''(t) on the moving samples
    assert st["jerk_mean"] == pytest.approx(-12 * D / T**3, rel=1e-6)
    assert st["accel_sd"] == pytest.approx(6 * D / (math.sqrt(3) * T**2), rel=0.02)
    assert st["peak_speed_cm_s"] == pytest.approx(1.5 * D / T, rel=1e-4)


def test_uneven_unsorted_duplicate_timestamps():
    T, p0, pf = 20.0, (26.0, 4.0), (38.0, 30.0)
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0, T, 3000))
    t = np.concatenate([[0.0], t, [T], t[:50]])  # duplicates
    u = t / T
    s = 3 * u**2 - 2 * u**3
    x, y = p0[0] + (pf[0] - p0[0]) * s, p0[1] + (pf[1] - p0[1]) * s
    perm = rng.permutation(t.size)
    st = M.motion_stats(t[perm], x[perm], y[perm])
    D = math.dist(p0, pf)
    assert st["jerk_mean"] == pytest.approx(-12 * D / T**3, rel=0.02)
    assert st["peak_speed_cm_s"] == pytest.approx(1.5 * D / T, rel=0.01)


def test_clean_rejects_bad_input():
    with pytest.raises(ValueError, match="equal lengths"):
        M.clean([0, 1], [0, 1, 2], [0, 1])
    with pytest.raises(ValueError, match="at least 2"):
        M.clean([0, float("nan")], [0, 1], [0, 1])


def test_second_derivative_variance_analytic():
    # Second difference of a cubic at spacing h: p(t+h) - 2p(t) + p(t-h) = p''(t) h^2 exactly.
    T, p0, pf = 27.5, (26.0, 4.0), (27.0, 35.0)
    t, x, y = cubic_reach(p0, pf, T, rate=100)
    h = 1 / M.SECOND_DIFF_RATE_HZ
    tu = np.arange(0, T + 1e-9, h)[1:-1]
    u = tu / T
    expect = sum(np.var((b - a) / 100 * (6 - 12 * u) / T**2 * h**2) for a, b in zip(p0, pf))
    got = M.second_derivative_variance(t, x, y)
    assert got == pytest.approx(expect, rel=0.02)
    assert 1e-9 < got < 1e-8  # the paper's order of magnitude for reaches of this size


def test_compute_record_metrics_keys():
    t, x, y = cubic_reach((26, 4), (27, 35), 27.5, rate=50)
    rec = M.compute_record_metrics(t, x, y, (27, 35))
    for k in ("final_cm", "error_x_cm", "error_y_cm", "error_cm", "path_length_cm", "r2", "peak_speed_cm_s",
              "duration_s", "accel_mean", "accel_sd", "jerk_mean", "jerk_sd", "second_derivative_variance",
              "fractal_dimension", "fractal_slope_table"):
        assert k in rec
    assert rec["error_cm"] == pytest.approx(0.0, abs=1e-9)
    assert rec["path_length_cm"] == pytest.approx(math.hypot(1, 31), rel=1e-9)
    assert rec["duration_s"] == pytest.approx(27.5, abs=0.02)
    assert math.isnan(M.compute_record_metrics(t, x, y, None)["error_cm"])
