import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from kortex_emulator.scene.render import CameraModel
from neucf_hw.camera.calibration import (
    TableToBase, apply_affine, apply_homography, calibrate_from_corners, calibration_from_dict,
    load_calibration, parallax_correct, save_calibration, table_corners_cm, with_table_to_base)
from neucf_hw.camera.errors import CalibrationError

REPO = Path(__file__).resolve().parents[2]


def _corners(cam: CameraModel) -> np.ndarray:
    return cam.project(np.column_stack([table_corners_cm((52, 47)), np.zeros(4)]))


def test_affine_from_three_corners_maps_them_exactly():
    c = _corners(CameraModel(yaw_deg=17))
    cal = calibrate_from_corners(c[:3])
    assert np.allclose(apply_affine(cal.affine, c[:3]), table_corners_cm((52, 47))[:3], atol=1e-9)
    assert cal.model == "affine" and cal.homography is None
    # overhead camera: the affine is exact on the 4th corner too
    assert np.allclose(apply_affine(cal.affine, c[3:]), [[0, 47]], atol=1e-6)


def test_four_corners_tilted_affine_residual_is_informative():
    cam = CameraModel(tilt_deg=20)
    c = _corners(cam)
    cal = calibrate_from_corners(c, focal_px=cam.fx)
    assert cal.model == "homography"
    assert cal.residuals_cm["homography_max"] < 1e-9
    assert cal.residuals_cm["affine_fourth_corner"] > 2.0  # a tilted camera is not affine
    # the homography maps an arbitrary table point correctly
    p = cam.project(np.array([[13.0, 31.0, 0.0]]))
    assert np.allclose(apply_homography(cal.homography, p), [[13.0, 31.0]], atol=1e-6)
    # camera centre recovered from H and the focal length
    _, C = cam.pose()
    assert np.allclose(cal.camera_center_cm, [C[0], C[1], -C[2]], atol=1e-6)


def test_parallax_correction_moves_toward_nadir():
    p = parallax_correct([[50.0, 23.5]], (26.0, 23.5, 100.0), 3.75)
    assert p[0, 0] == pytest.approx(26 + 24 * (96.25 / 100))
    assert p[0, 1] == pytest.approx(23.5)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_round_trip(tmp_path, suffix):
    cam = CameraModel(yaw_deg=5, tilt_deg=8)
    cal = calibrate_from_corners(_corners(cam), (52, 47), (1920, 1080), source="test", focal_px=1400.0,
                                 table_to_base=TableToBase(np.array([[0, 0.01, 0.14], [0.01, 0, -0.26]]), 0.05))
    path = save_calibration(cal, tmp_path / f"c{suffix}")
    back = load_calibration(path)
    assert back.name == "c" and back.source == "test" and back.model == "homography"
    assert np.allclose(back.corners_px, cal.corners_px, atol=1e-3)
    assert np.allclose(back.affine, cal.affine) and np.allclose(back.homography, cal.homography)
    assert np.allclose(back.camera_center_cm, cal.camera_center_cm)
    assert back.residuals_cm == pytest.approx(cal.residuals_cm)
    assert np.allclose(back.table_to_base.apply([[26.0, 4.0]]), [[0.18, 0.0, 0.05]])


def _good_dict() -> dict:
    cam = CameraModel(yaw_deg=5)
    cal = calibrate_from_corners(_corners(cam), focal_px=1400.0,
                                 table_to_base=TableToBase(np.array([[0, 0.01, 0.14], [0.01, 0, -0.26]]), 0.0))
    return json.loads(json.dumps(cal.to_dict()))


BAD_FIELDS = [
    ("version", lambda d: d.update(version=2)),
    ("resolution", lambda d: d.update(resolution=[1920])),
    ("resolution", lambda d: d.update(resolution=[1920.5, 1080])),
    ("table_size_cm", lambda d: d.update(table_size_cm=[52, -47])),
    ("corners_px", lambda d: d.update(corners_px=[[1, 2], [3, 4]])),
    ("corners_px", lambda d: d["corners_px"][1].__setitem__(0, "x")),
    ("corners_px", lambda d: d["corners_px"][0].__setitem__(0, 1e9)),  # detection crashed in fillPoly
    ("table_size_cm", lambda d: d.update(table_size_cm=[52, 1e300])),
    ("ball_diameter_cm", lambda d: d.update(ball_diameter_cm=100.0)),
    ("corner_order", lambda d: d.update(corner_order=["top_left", "bottom_left", "bottom_right", "top_right"])),
    ("affine", lambda d: d["affine"][0].__setitem__(2, 0.0)),
    ("affine", lambda d: d.update(affine=[[1, 2, 3]])),
    ("homography", lambda d: d["homography"][2].__setitem__(0, math.nan)),
    ("homography", lambda d: d["homography"][0].__setitem__(2, 10.0)),
    ("model", lambda d: d.update(model="magic")),
    ("residuals_cm.affine_max", lambda d: d["residuals_cm"].update(affine_max=-1)),
    ("camera.focal_px", lambda d: d["camera"].update(focal_px=0)),
    ("camera.center_cm", lambda d: d["camera"].update(center_cm=[1, 2, 3])),
    ("camera.center_cm", lambda d: d["camera"].update(center_cm=[26, 23.5, 1e7])),
    ("camera.focal_px", lambda d: d["camera"].update(focal_px=1e-300)),
    ("table_to_base.matrix", lambda d: d["table_to_base"].update(matrix=[[0, 1, 0], [1, 0, 0]])),
    ("table_to_base.matrix", lambda d: d["table_to_base"].update(matrix=[[0, 0.01, 0], [0.01, 0, math.inf]])),
    ("table_to_base.plane_z_m", lambda d: d["table_to_base"].update(plane_z_m="low")),
    ("table_to_base.plane_z_m", lambda d: d["table_to_base"].update(plane_z_m=12.0)),
]


@pytest.mark.parametrize("field,mutate", BAD_FIELDS)
def test_invalid_field_is_named(tmp_path, field, mutate):
    d = _good_dict()
    calibration_from_dict(copy.deepcopy(d))  # the unmodified one is fine
    mutate(d)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError, match=f"'{field}'"):
        load_calibration(path)


def test_unreadable_files(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("version: [1\n")
    with pytest.raises(CalibrationError, match="not valid yaml"):
        load_calibration(p)
    p.write_text("- just\n- a list\n")
    with pytest.raises(CalibrationError, match="mapping"):
        load_calibration(p)


def test_with_table_to_base_validates():
    cal = calibrate_from_corners(_corners(CameraModel())[:3])
    ok = with_table_to_base(cal, [[-0.01, 0, 0.3], [0, 0.01, -0.2]], 0.02)
    assert ok.table_to_base.plane_z_m == 0.02
    with pytest.raises(CalibrationError, match="near-isometric"):
        with_table_to_base(cal, [[-0.02, 0, 0.3], [0, 0.01, -0.2]], 0.02)


def test_bad_arguments():
    with pytest.raises(ValueError, match="3 or 4 corners"):
        calibrate_from_corners([[0, 0], [1, 1]])
    with pytest.raises(ValueError, match="collinear"):
        calibrate_from_corners([[0, 0], [1, 1], [2, 2]])


def test_example_calibration_matches_the_renderer_default_camera():
    cal = load_calibration(REPO / "calib" / "example.yaml")
    cam = CameraModel()
    assert cal.resolution == (cam.width, cam.height)
    assert np.max(np.abs(cal.corners_px - _corners(cam))) < 0.2
    _, C = cam.pose()
    assert np.allclose(cal.camera_center_cm, [C[0], C[1], -C[2]], atol=0.2)
    assert cal.table_to_base is not None
