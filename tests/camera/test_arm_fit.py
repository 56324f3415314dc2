"""The pure fit behind calibrate-arm: table placement from arm points and marker sightings."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from neucf_hw.arm import TableFrame
from neucf_hw.camera.arm_fit import (MIN_SPREAD_CM, Placement, camera_errors_cm, fit_arm_placement, fit_similarity,
                                     placement_difference, plane_scale_for, require_usable, spread_cm, undo_parallax)
from neucf_hw.camera.errors import CollinearPointsError, PoorFitError, TooFewPointsError

NOMINAL = np.array([[0.0, 0.01, 0.085], [0.01, 0.0, -0.26]])
TABLE = (52.0, 47.0)
NADIR = np.array([26.0, 23.5])


def moved(matrix: np.ndarray, shift_m=(0.018, 0.024), turn_deg: float = 4.0) -> np.ndarray:
    """``matrix`` with the table turned about its centre and shifted, in the base frame."""
    t = math.radians(turn_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    centre = matrix[:, :2] @ np.array(TABLE) / 2 + matrix[:, 2]
    return np.column_stack([rot @ matrix[:, :2], rot @ (matrix[:, 2] - centre) + centre + np.asarray(shift_m)])


def grid_base(matrix: np.ndarray = NOMINAL) -> np.ndarray:
    w = np.array([[x, y] for y in (8, 22, 36) for x in (8, 26, 44)], float)
    return w @ matrix[:, :2].T + matrix[:, 2]


def sightings(base: np.ndarray, true: np.ndarray, height_cm: float = 15.0, camera_cm: float = 100.0,
              noise_cm: float = 0.0, seed: int = 0) -> np.ndarray:
    """Where a marker ``height_cm`` above the tool appears on the table plane (W cm)."""
    p = np.linalg.solve(true[:, :2], (base - true[:, 2]).T).T
    k = plane_scale_for(height_cm, camera_cm)
    q = NADIR + k * (p - NADIR)
    return q + np.random.default_rng(seed).normal(0.0, noise_cm, q.shape)


def test_recovers_a_shifted_turned_table_and_the_marker_height() -> None:
    true = moved(NOMINAL)
    base = grid_base()
    fit = fit_arm_placement(base, sightings(base, true, noise_cm=0.03), NADIR)
    diff = placement_difference(fit.matrix, true, TABLE)
    assert diff["max_mm"] < 0.5 and abs(diff["rotation_deg"]) < 0.05 and not diff["mirrored_differs"]
    assert fit.marker_height_cm(100.0) == pytest.approx(15.0, abs=0.2)
    assert fit.rms_cm < 0.05 and fit.used.all() and not fit.dropped
    assert Placement(fit.matrix).mirrored
    TableFrame(matrix=fit.matrix)  # a valid table frame: rigid, 0.01 m per cm


def test_exact_data_is_fitted_exactly_and_the_difference_reads_back() -> None:
    true = moved(NOMINAL, (0.0, 0.03), -4.0)
    fit = fit_arm_placement(grid_base(), sightings(grid_base(), true), NADIR)
    assert np.allclose(fit.matrix, true, atol=1e-12)
    diff = placement_difference(NOMINAL, true, TABLE)
    assert diff["centre_mm"] == pytest.approx(30.0) and diff["rotation_deg"] == pytest.approx(4.0)


@settings(max_examples=40, deadline=None)
@given(turn=st.floats(-30, 30), sx=st.floats(-0.1, 0.1), sy=st.floats(-0.1, 0.1), height=st.floats(0.0, 30.0),
       mirrored=st.booleans())
def test_any_placement_either_handedness(turn, sx, sy, height, mirrored) -> None:
    start = NOMINAL if mirrored else np.array([[0.01, 0.0, 0.1], [0.0, 0.01, -0.2]])
    true = moved(start, (sx, sy), turn)
    base = grid_base(start)
    fit = fit_arm_placement(base, sightings(base, true, height_cm=height), NADIR)
    assert np.allclose(fit.matrix, true, atol=1e-9)
    assert Placement(fit.matrix).mirrored == mirrored


def test_a_far_off_detection_is_dropped_and_a_missing_one_ignored() -> None:
    true = moved(NOMINAL)
    base = grid_base()
    seen = sightings(base, true, noise_cm=0.02)
    seen[4] += [2.5, -1.5]  # a reflection, another orange thing...
    seen[7] = np.nan  # not seen
    fit = fit_arm_placement(base, seen, NADIR)
    assert [i for i, _ in fit.dropped] == [4] and "cm from where the other points put it" in fit.dropped[0][1]
    assert fit.used.tolist() == [True] * 4 + [False, True, True, False, True]
    assert math.isnan(fit.residuals_cm[7]) and fit.residuals_cm[4] > 2.0
    assert placement_difference(fit.matrix, true, TABLE)["max_mm"] < 0.5


def test_too_few_points() -> None:
    base = grid_base()
    seen = sightings(base, moved(NOMINAL))
    seen[2:] = np.nan
    with pytest.raises(TooFewPointsError, match="only 2 usable points, need at least 3"):
        fit_arm_placement(base, seen, NADIR)


def test_collinear_points_cannot_tell_the_mirror_image() -> None:
    base = grid_base()[[0, 1, 2]]  # one row
    with pytest.raises(CollinearPointsError, match="lie on a line"):
        fit_arm_placement(base, sightings(base, moved(NOMINAL)), NADIR)
    assert spread_cm(base) < 1e-9 and spread_cm(grid_base()) > MIN_SPREAD_CM
    with pytest.raises(CollinearPointsError):
        require_usable(np.array([[0.1, 0.0], [0.2, 0.001], [0.3, 0.0]]))


def test_missing_detections_can_leave_a_line() -> None:
    base = grid_base()
    seen = sightings(base, moved(NOMINAL))
    seen[3:] = np.nan  # only the first row was seen
    with pytest.raises(CollinearPointsError, match="the 3 usable points lie on a line"):
        fit_arm_placement(base, seen, NADIR)


def test_points_that_fit_no_placement_are_refused() -> None:
    base = grid_base()
    seen = sightings(base, moved(NOMINAL), noise_cm=0.8, seed=3)
    with pytest.raises(PoorFitError, match="rms residual"):
        fit_arm_placement(base, seen, NADIR, outlier_cm=50.0)
    # a camera calibrated for a table twice the size: the scale is implausible
    with pytest.raises(PoorFitError, match="parallax factor"):
        fit_arm_placement(base, NADIR + 2.5 * (sightings(base, moved(NOMINAL)) - NADIR), NADIR)


def test_similarity_reflection_and_parallax_helpers() -> None:
    rng = np.random.default_rng(1)
    src = rng.normal(size=(6, 2))
    mirror = np.array([[0.0, 1.0], [1.0, 0.0]])
    sim = fit_similarity(src, 3.0 * src @ mirror.T + [1.0, 2.0])
    assert sim.scale == pytest.approx(3.0) and np.allclose(sim.rotation, mirror)
    assert plane_scale_for(15.0, 100.0) == pytest.approx(100 / 85)
    with pytest.raises(ValueError):
        plane_scale_for(120.0, 100.0)
    q = NADIR + 1.2 * (np.array([[10.0, 5.0]]) - NADIR)
    assert np.allclose(undo_parallax(q, NADIR, 1.2), [[10.0, 5.0]])
    assert camera_errors_cm(np.array([[10.0, 6.0]]), q, NADIR, 1.2)[0] == pytest.approx(1.0)
