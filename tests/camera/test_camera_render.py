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
