import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, RenderOptions, Scene
from neucf_hw.beacons import BeaconKind
from neucf_hw.camera.calibration import calibrate_from_corners
from neucf_hw.camera.corners import find_table_corners
from neucf_hw.camera.detect import BeaconDetector, DetectorConfig, HsvRange, parse_hsv_range

from camera_scenes import CAMERAS, random_balls


def _calibrated(renderer, n_corners, **kw):
    cam = renderer.camera
    empty = renderer.render(Scene())
    corners = find_table_corners(empty.image)
    return calibrate_from_corners(corners[:n_corners], resolution=(cam.width, cam.height), focal_px=cam.fx, **kw), empty


def _errors(renderer, det, rng, frames=12):
    errs, extra = [], 0
    for _ in range(frames):
        balls = random_balls(rng)
        out = renderer.render(Scene(beacons=balls, end_effector_cm=(26.0, 4.0)))
        dets = det.detect(out.image)
        extra += max(len(dets) - len(balls), 0)
        for b in balls:
            same = [d for d in dets if d.kind == BeaconKind(b.kind)]
            errs.append(min(np.hypot(d.table_cm[0] - b.x_cm, d.table_cm[1] - b.y_cm) for d in same)
                        if same else np.inf)
    return np.array(errs), extra


@pytest.mark.parametrize("name", list(CAMERAS))
def test_beacon_accuracy(renderers, name):
    """Affine (3 corners) on overhead views, homography (4 corners) on tilted ones; auto corners."""
    r = renderers[name]
    cal, _ = _calibrated(r, CAMERAS[name][1])
    assert cal.model == ("affine" if CAMERAS[name][1] == 3 else "homography")
    errs, extra = _errors(r, BeaconDetector(cal), np.random.default_rng(42))
    assert extra == 0
    assert errs.mean() <= 0.3 and errs.max() <= 0.6, (errs.mean(), errs.max())


def test_affine_on_a_tilted_view_is_worse(renderers):
    """Why the homography exists: the paper's affine on a tilted camera misses by centimetres."""
    r = renderers["tilted"]
    cal, _ = _calibrated(r, 3)
    errs, _ = _errors(r, BeaconDetector(cal), np.random.default_rng(1), frames=4)
    assert errs.mean() > 1.0


def test_without_camera_centre_parallax_remains(renderers):
    r = renderers["overhead_rotated"]
    cam = r.camera
    corners = find_table_corners(r.render(Scene()).image)
    cal = calibrate_from_corners(corners[:3], resolution=(cam.width, cam.height))  # no focal length
    assert cal.camera_center_cm is None
    out = r.render(Scene(beacons=[Ball("target", 48.0, 43.0)]))
    (d,) = BeaconDetector(cal).detect(out.image)
    # ~4 % of the 30 cm from the nadir, outward
    assert 0.6 < np.hypot(d.table_cm[0] - 48.0, d.table_cm[1] - 43.0) < 2.0


def test_several_per_colour_and_partly_hidden_by_arm(renderers):
    r = renderers["overhead_rotated"]
    cal, _ = _calibrated(r, 3)
    balls = [Ball("target", 10, 10), Ball("target", 40, 40), Ball("target", 10, 40),
             Ball("stop", 40, 12), Ball("stop", 25, 25), Ball("target", 26.0, 9.5)]
    out = r.render(Scene(beacons=balls, end_effector_cm=(26.0, 6.0)))  # the arm covers part of the last
    dets = BeaconDetector(cal).detect(out.image)
    assert sorted(d.kind.value for d in dets) == sorted(b.kind for b in balls)
    for b in balls[:-1]:
        assert min(np.hypot(d.table_cm[0] - b.x_cm, d.table_cm[1] - b.y_cm) for d in dets) < 0.3
    assert min(np.hypot(d.table_cm[0] - 26.0, d.table_cm[1] - 9.5) for d in dets) < 2.5


def test_floor_clutter_and_empty_table_give_nothing(renderers):
    for name, (cam, n) in CAMERAS.items():
        cal, empty = _calibrated(renderers[name], n)
        assert BeaconDetector(cal).detect(empty.image) == []


def test_empty_table_reference_removes_static_orange_spot():
    cam = CameraModel()
    r = Renderer(cam, options=RenderOptions(noise_sigma=3, seed=2))
    cal, _ = _calibrated(r, 3)
    # an orange ball glued to the table is part of the background in the reference frame
    ref = r.render(Scene(beacons=[Ball("target", 10, 10)])).image
    img = r.render(Scene(beacons=[Ball("target", 10, 10), Ball("target", 40, 30)])).image
    assert len(BeaconDetector(cal).detect(img)) == 2
    dets = BeaconDetector(cal, reference=ref).detect(img)
    assert len(dets) == 1 and abs(dets[0].table_cm[0] - 40) < 0.3


def test_config_and_inputs_validated():
    assert parse_hsv_range("170,100,50-10,255,255") == HsvRange((170, 100, 50), (10, 255, 255))
    with pytest.raises(ValueError, match="h,s,v-h,s,v"):
        parse_hsv_range("orange")
    with pytest.raises(ValueError, match="hue 0-179"):
        HsvRange((0, 0, 0), (200, 255, 255))
    with pytest.raises(ValueError, match="min_area_frac"):
        DetectorConfig(min_area_frac=2.0)
    cam = CameraModel()
    corners = cam.project(np.array([[0, 0, 0], [52, 0, 0], [52, 47, 0.0]]))
    det = BeaconDetector(calibrate_from_corners(corners))
    with pytest.raises(ValueError, match="1920x1080"):
        det.detect(np.zeros((480, 640, 3), np.uint8))


def test_wrapping_hue_range_for_red():
    hsv = np.array([[[175, 200, 200], [3, 200, 200], [90, 200, 200]]], np.uint8)
    m = HsvRange((170, 100, 50), (10, 255, 255)).mask(hsv)
    assert m.tolist() == [[255, 255, 0]]


@pytest.mark.parametrize("factor", [2, 3, 4, 5, 7])
def test_the_coarse_image_is_the_bilinear_downscale_for_any_factor(factor) -> None:
    """For odd factors the detector takes the nearest pixel: the same pixels as bilinear (whose
    source points are then pixel centres), read faster."""
    import cv2

    from neucf_hw.camera.detect import _coarse_interpolation

    rng = np.random.default_rng(factor)
    for _ in range(10):
        ch, cw = (int(v) for v in rng.integers(3, 120, 2))
        image = rng.integers(0, 256, (ch * factor, cw * factor, 3), dtype=np.uint8)
        bilinear = cv2.resize(image, (cw, ch), interpolation=cv2.INTER_LINEAR)
        ours = cv2.resize(image, (cw, ch), interpolation=_coarse_interpolation(factor))
        assert np.array_equal(ours, bilinear)
