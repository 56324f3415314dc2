"""`neucf calibrate --auto --corners ...`: automatic corners confirmed by rough user clicks."""
from __future__ import annotations

import numpy as np
import pytest
import cv2

from kortex_emulator.scene.render import Ball, CameraModel, RenderOptions, Scene, render
from neucf_hw.camera.calibration import load_calibration
from neucf_hw.camera.cli import calibrate, confirm_corners


def test_confirm_accepts_close_clicks_and_names_a_bad_corner():
    found = np.array([[100.0, 400.0], [10.0, 400.0], [10.0, 10.0], [100.0, 10.0]])
    used, note = confirm_corners(found, found[:3] + 4.0)
    assert np.allclose(used, found[:3]) and "confirmed" in note
    with pytest.raises(ValueError, match="top-left"):
        confirm_corners(found, np.array([[100.0, 400.0], [10.0, 400.0], [60.0, 60.0]]))


def test_calibrate_auto_confirmed_by_rough_corners(tmp_path):
    cam = CameraModel(yaw_deg=5.0)
    frame = render(Scene(beacons=(Ball("target", 27.0, 35.0),)), cam, RenderOptions(noise_sigma=3.0, seed=2))
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), frame.image)
    rough = frame.table_corners_px + np.array([3.0, -2.0])
    text = ";".join(f"{u:.0f},{v:.0f}" for u, v in rough)
    out = tmp_path / "cal.yaml"
    summary = calibrate(image=path, corners=text, auto=True, out=out)
    assert "confirmed" in summary
    cal = load_calibration(out)
    assert np.max(np.abs(cal.corners_px - frame.table_corners_px)) < 2.0
    bad = ";".join(f"{u:.0f},{v:.0f}" for u, v in rough[[1, 0, 2, 3]])  # corners in the wrong order
    with pytest.raises(ValueError, match="corner order"):
        calibrate(image=path, corners=bad, auto=True, out=tmp_path / "bad.yaml")
