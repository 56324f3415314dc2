"""The tool's calibration marker: drawn by the emulator's renderer, found by its own detector."""
from __future__ import annotations

import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Marker, Renderer, RenderOptions, Scene
from neucf_hw.camera.arm_fit import plane_scale_for, undo_parallax
from neucf_hw.camera.calibration import calibrate_from_corners
from neucf_hw.camera.detect import BeaconDetector
from neucf_hw.camera.marker import MarkerConfig, MarkerDetector, camera_nadir_cm

from camera_scenes import CAMERAS, HARD


def _calibration(renderer: Renderer, corners: int = 4, focal: bool = True):
    cam = renderer.camera
    truth = renderer.render(Scene())
    return calibrate_from_corners(truth.table_corners_px[:corners], resolution=(cam.width, cam.height),
                                  focal_px=cam.fx if focal else None)


@pytest.mark.parametrize("name", ["default", *CAMERAS])
def test_marker_is_found_where_it_is_and_parallax_undone(renderers, name) -> None:
    renderer = Renderer(CameraModel(), options=HARD) if name == "default" else renderers[name]
    cal = _calibration(renderer)
    nadir, known = camera_nadir_cm(cal)
    assert known
    detector = MarkerDetector(cal)
    height = float(cal.camera_center_cm[2])
    for x, y in [(8.0, 8.0), (26.0, 22.0), (44.0, 36.0), (44.0, 8.0)]:  # the grid calibrate-arm uses
        scene = Scene(beacons=(Ball("target", 40.0, 10.0), Ball("stop", 12.0, 30.0)), end_effector_cm=(x, y),
                      marker=Marker(x, y, 15.0))
        out = renderer.render(scene)
        # heavy floor clutter of every colour may add blobs beside the table; the marker is among them
        found = detector.detect(out.image)
        mark = min(found, key=lambda d: np.hypot(*np.subtract(d.pixel, out.marker_px)))
        # within a pixel: the disc's anti-aliased rim passes the colour test more often over the
        # light table than over the dark arm
        assert np.hypot(*np.subtract(mark.pixel, out.marker_px)) < 1.0, (name, x, y, found)
        tool = undo_parallax(np.array([mark.plane_cm]), nadir, plane_scale_for(15.0, height))[0]
        assert np.hypot(tool[0] - x, tool[1] - y) < 0.08, (name, x, y, tool)
        # the beacon detector is not fooled by the marker
        kinds = sorted(d.kind.value for d in BeaconDetector(cal).detect(out.image))
        assert kinds == ["stop", "target"]


def test_balls_are_not_markers_and_a_missing_marker_is_not_found() -> None:
    renderer = Renderer(CameraModel(), options=RenderOptions(noise_sigma=3.0, shadows=True, seed=2))
    cal = _calibration(renderer)
    balls = (Ball("target", 20.0, 20.0), Ball("stop", 30.0, 30.0))
    assert MarkerDetector(cal).detect(renderer.render(Scene(beacons=balls, end_effector_cm=(26.0, 4.0))).image) == []
    scene = Scene(beacons=balls, end_effector_cm=(10.0, 40.0), marker=Marker(10.0, 40.0, 15.0))
    assert len(MarkerDetector(cal).detect(renderer.render(scene).image)) == 1  # uncluttered: just the marker


def test_only_round_blobs_near_the_table_count() -> None:
    renderer = Renderer(CameraModel(), options=RenderOptions(seed=3))
    cal = _calibration(renderer)
    image = renderer.render(Scene()).image
    corner = cal.table_to_pixel(np.array([[-30.0, 20.0]]))[0].astype(int)  # 30 cm beyond the table
    import cv2

    cv2.circle(image, tuple(int(v) for v in corner), 28, (200, 60, 210), -1)
    inside = cal.table_to_pixel(np.array([[20.0, 20.0]]))[0].astype(int)
    cv2.rectangle(image, tuple(inside - [60, 6]), tuple(inside + [60, 6]), (200, 60, 210), -1)  # a magenta strip
    assert MarkerDetector(cal).detect(image) == []
    cv2.circle(image, tuple(int(v) for v in inside + [0, 100]), 28, (200, 60, 210), -1)
    assert len(MarkerDetector(cal).detect(image)) == 1


def test_other_colours_and_sizes() -> None:
    renderer = Renderer(CameraModel(), options=RenderOptions(noise_sigma=2.0, seed=4))
    cal = _calibration(renderer)
    blue = Marker(20.0, 25.0, 10.0, diameter_cm=6.0, bgr=(220, 120, 30))
    image = renderer.render(Scene(end_effector_cm=(20.0, 25.0), marker=blue)).image
    assert MarkerDetector(cal).detect(image) == []  # not magenta
    from neucf_hw.camera.detect import parse_hsv_range

    found = MarkerDetector(cal, MarkerConfig(hsv=parse_hsv_range("95,120,60-120,255,255"), diameter_cm=6.0)).detect(image)
    assert len(found) == 1
    with pytest.raises(ValueError, match="expected a 1920x1080 BGR image"):
        MarkerDetector(cal).detect(image[:500])


def test_nadir_without_camera_centre_is_the_image_centre() -> None:
    renderer = Renderer(CameraModel())
    cal = _calibration(renderer, corners=3, focal=False)
    (x, y), known = camera_nadir_cm(cal)
    assert not known and abs(x - 26.0) < 0.1 and abs(y - 23.5) < 0.1
