import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, RenderOptions, Scene, render


def test_overhead_default_puts_w_origin_bottom_right():
    out = render(Scene(), CameraModel())
    br, bl, tl, tr = out.table_corners_px
    assert br[0] > bl[0] and br[1] > tl[1]  # right of BL, below TL
    assert bl[1] == pytest.approx(br[1]) and tl[0] == pytest.approx(bl[0])
    # 52 cm at 1400 px / 100 cm
    assert np.linalg.norm(br - bl) == pytest.approx(52 * 14.0, rel=1e-9)
    assert out.image.shape == (1080, 1920, 3) and out.image.dtype == np.uint8


def test_ground_truth_is_projection_of_ball_centre():
    cam = CameraModel(yaw_deg=20, tilt_deg=10)
    r = Renderer(cam)
    out = r.render(Scene(beacons=[Ball("target", 10.0, 30.0)]))
    expect = cam.project(np.array([[10.0, 30.0, -3.75]]))[0]
    assert np.allclose(out.beacon_px[0], expect)
    # the ball's pixels surround that point and are orange-ish (red channel dominant)
    u, v = np.round(expect).astype(int)
    b, g, rr = out.image[v, u].astype(int)
    assert rr > g > b
    # corners are the homography images of the table corners
    H = out.homography
    p = H @ np.array([52.0, 47.0, 1.0])
    assert np.allclose(p[:2] / p[2], out.table_corners_px[2])


def test_camera_centre_height():
    cam = CameraModel(tilt_deg=25, height_cm=90)
    R, C = cam.pose()
    assert C[2] == pytest.approx(-90.0)
    assert np.allclose(R @ R.T, np.eye(3))
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_seeded_rendering_is_deterministic():
    opts = RenderOptions(noise_sigma=5, clutter=True, shadows=True, gradient=0.2, seed=3)
    sc = Scene(beacons=[Ball("stop", 20, 20)], end_effector_cm=(26, 10))
    a = Renderer(CameraModel(), options=opts).render(sc).image
    b = Renderer(CameraModel(), options=opts).render(sc).image
    assert np.array_equal(a, b)


def test_bad_arguments():
    with pytest.raises(ValueError, match="height_cm"):
        CameraModel(height_cm=-1)
    with pytest.raises(ValueError, match="table"):
        Renderer(CameraModel()).render(Scene(table_size_cm=(40, 40)))


def _drawn_on_a_fresh_copy(r: Renderer, scene: Scene) -> np.ndarray:
    """A frame as drawn without the scratch image: the balls' composite copied, the arm and marker
    drawn on the copy, then the noise."""
    r._with_balls(tuple(scene.beacons))
    img = r._balls_img.copy()
    r._arm(img, scene, [])
    if scene.marker is not None:
        r._marker(img, scene.marker, [])
    r._finish(img, img, r._noise_offsets())
    return img


def test_frames_drawn_through_the_scratch_image_are_those_drawn_on_a_fresh_copy():
    """The arm and marker are drawn on a scratch copy of the composite and wiped from it after
    the frame: every frame (into a given array or a new one) is the one a fresh copy would give,
    and nothing of the arm stays behind, wherever it is (partly off the image too)."""
    from kortex_emulator.scene.render import Marker

    cam = CameraModel(width=480, height=270, fx=350.0, fy=350.0, tilt_deg=12, yaw_deg=8)
    opts = RenderOptions(noise_sigma=3.0, shadows=True, seed=4)
    ours, reference = Renderer(cam, options=opts), Renderer(cam, options=opts)
    rng = np.random.default_rng(1)
    out = np.zeros((270, 480, 3), np.uint8)
    for i in range(60):
        balls = (Ball("target", 27.0, 35.0), Ball("stop", 12.0, 8.0)) if i < 30 else (Ball("target", 40.0, 20.0),)
        scene = Scene(beacons=balls, end_effector_cm=(float(rng.uniform(-40, 90)), float(rng.uniform(-40, 90))),
                      arm_base_cm=(float(rng.uniform(0, 52)), float(rng.uniform(-30, 0))),
                      gripper_gap_cm=None if i % 3 == 0 else float(rng.uniform(0, 8)),
                      gripper_axis_deg=float(rng.uniform(-180, 180)),
                      marker=Marker(float(rng.uniform(-10, 60)), float(rng.uniform(-10, 55)), 12.0) if i % 4 == 0
                      else None)
        image = ours.render(scene, out=out).image if i % 2 else ours.render(scene).image
        assert (image is out) == bool(i % 2)
        assert np.array_equal(image, _drawn_on_a_fresh_copy(reference, scene)), i
        assert np.array_equal(ours._work, ours._balls_img), i
    with pytest.raises(ValueError, match="out must be"):
        ours.render(Scene(), out=np.zeros((10, 10, 3), np.uint8))
