"""TableFrame: W (cm) <-> base (m), the workspace test, calibration-file loading and its errors."""
from __future__ import annotations

import numpy as np
import pytest

from neucf_hw.arm import TableFrame, TableFrameError, load_table_frame

REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def test_round_trip_and_velocity_map() -> None:
    rng = np.random.default_rng(1)
    t = TableFrame()
    for x, y in rng.uniform([0, 0], [52, 47], size=(20, 2)):
        xb, yb, z = t.to_base(x, y)
        assert t.to_table(xb, yb) == pytest.approx((x, y), abs=1e-9)
        assert z == t.plane_z_m
        vx, vy = t.velocity_to_base(x, y)
        assert t.velocity_to_table(vx, vy) == pytest.approx((x, y), abs=1e-9)
        assert np.hypot(vx, vy) == pytest.approx(np.hypot(x, y) / 100.0)


def test_the_2x2_solve_agrees_with_numpys_for_rotations_reflections_and_pivoting() -> None:
    """solve_2x2 (LAPACK's dgesv order in Python floats) against np.linalg.solve, over the
    matrices a calibration can give: scaled rotations, with and without a reflection, so both
    branches of the row pivot. On the machine it was written on it matched bit for bit on
    100,500 cases; a BLAS with fused multiply-adds may differ in the last bit, hence the ulp bound."""
    from neucf_hw.geometry import solve_2x2

    rng = np.random.default_rng(3)
    pivoted = 0
    for _ in range(300):
        a, k = rng.uniform(-np.pi, np.pi), 0.01 * rng.uniform(0.96, 1.04)
        m = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) * k
        if rng.random() < 0.5:
            m = m @ np.diag([1.0, -1.0])
        pivoted += abs(m[1, 0]) > abs(m[0, 0])
        b = rng.uniform(-0.6, 0.6, 2)
        got, want = solve_2x2(tuple(m.ravel()), float(b[0]), float(b[1])), np.linalg.solve(m, b)
        assert np.allclose(got, want, rtol=4 * np.finfo(float).eps, atol=1e-12), (m, b, got, want)
    assert 50 < pivoted < 250  # both branches ran
    assert solve_2x2((0.0, 0.01, 0.01, 0.0), 0.2, 0.1) == pytest.approx((10.0, 20.0))  # the default frame's swap


def test_one_table_frame_type_for_driver_and_emulator() -> None:
    from kortex_emulator.config import EmulatorConfig
    from kortex_emulator.robot.planar import DEFAULT_TABLE

    assert type(DEFAULT_TABLE) is TableFrame
    block = {"matrix": [[0.0, 0.01, 0.1], [0.01, 0.0, -0.25]], "plane_z_m": 0.02}
    cfg = EmulatorConfig.from_dict({"table_to_base": block})  # the calibration files' block
    assert cfg.table_frame().plane_z_m == 0.02 and cfg.table_frame().to_base(0, 0)[:2] == (0.1, -0.25)
    with pytest.raises(ValueError, match="singular values"):
        EmulatorConfig.from_dict({"table_to_base": {"matrix": [[0.0, 0.02, 0], [0.02, 0, 0]]}})


def test_pose_and_inside() -> None:
    t = TableFrame()
    assert t.pose(26, 4) == pytest.approx((*t.to_base(26, 4), 180.0, 0.0, -90.0))
    assert t.inside(0.0, 0.0) and t.inside(52.0, 47.0)
    assert not t.inside(0.5, 10, margin_cm=1.0) and not t.inside(26, 46.5, margin_cm=1.0)
    assert not t.inside(-0.1, 10) and not t.inside(26, 47.1)


@pytest.mark.parametrize("matrix, message", [
    ([[0, 1, 0], [1, 0, 0]], "without stretching"),
    ([[0, 0.01], [0.01, 0]], "2x3"),
    ([[0, 0.01, float("nan")], [0.01, 0, 0]], "finite"),
])
def test_bad_matrix(matrix, message) -> None:
    with pytest.raises(TableFrameError, match=message):
        TableFrame(matrix=np.array(matrix, dtype=float))


def test_bad_plane_height() -> None:
    with pytest.raises(TableFrameError, match="plane_z_m"):
        TableFrame(plane_z_m=3.0)


def test_mapping_round_trip_and_errors() -> None:
    t = TableFrame(plane_z_m=0.05)
    assert TableFrame.from_mapping(t.to_mapping()).to_mapping() == t.to_mapping()
    with pytest.raises(TableFrameError, match="unknown field"):
        TableFrame.from_mapping({"matrix": t.matrix.tolist(), "angle": 3})
    with pytest.raises(TableFrameError, match="matrix is missing"):
        TableFrame.from_mapping({"plane_z_m": 0})
    with pytest.raises(TableFrameError, match="tool_theta_deg must be a list of 3"):
        TableFrame.from_mapping({"matrix": t.matrix.tolist(), "tool_theta_deg": [1, 2]})
    with pytest.raises(TableFrameError, match="plane_z_m must be a number"):
        TableFrame.from_mapping({"matrix": t.matrix.tolist(), "plane_z_m": "high"})


def test_load_example_calibration() -> None:
    path = REPO / "calib" / "example.yaml"
    if not path.is_file():
        pytest.skip("calib/example.yaml is absent")
    t = load_table_frame(path)
    from kortex_emulator.robot.planar import DEFAULT_TABLE

    # the example calibration is the emulator's default camera and table placement
    assert t.plane_z_m == pytest.approx(DEFAULT_TABLE.plane_z_m)
    assert t.matrix == pytest.approx(DEFAULT_TABLE.matrix)


def test_load_errors(tmp_path) -> None:
    with pytest.raises(TableFrameError, match="cannot read"):
        load_table_frame(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(TableFrameError, match="not valid yaml"):
        load_table_frame(bad)
    none = tmp_path / "none.json"
    none.write_text('{"version": 1}')
    with pytest.raises(TableFrameError, match="no 'table_to_base' block"):
        load_table_frame(none)


@pytest.mark.parametrize("fields, message", [
    ({"table_size_cm": [1e6, 1e6]}, "table_size_cm .* must be two lengths in \\(0, 300\\] cm"),  # the checks off
    ({"table_size_cm": [float("nan"), 47]}, "table_size_cm"),  # the edge guard never acted
    ({"table_size_cm": [-52, 47]}, "table_size_cm"),
    ({"tool_theta_deg": [0, 0, 0]}, "must point the tool down"),  # the tool pointing up
    ({"tool_theta_deg": [float("nan"), 0, -90]}, "must point the tool down"),  # sent with every target
])
def test_the_rest_of_a_table_frame_is_checked_too(fields, message) -> None:
    block = {"matrix": [[0.0, 0.01, 0.085], [0.01, 0.0, -0.26]], "plane_z_m": 0.0, **fields}
    with pytest.raises(TableFrameError, match=message):
        TableFrame.from_mapping(block)
