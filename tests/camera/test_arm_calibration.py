"""calibrate-arm's pieces without an arm: the plan, the camera check, the frame sampler, the check's marker parallax."""
from __future__ import annotations

import time

import numpy as np
import pytest

from kortex_emulator.scene.render import CameraModel, Marker, Renderer, RenderOptions, Scene
from neucf_hw.arm import TableFrame
from neucf_hw.camera.arm_calibration import (MarkerSampler, Plan, SafeBox, check_plane_scale, check_points,
                                             grid_points, table_box, verify_camera)
from neucf_hw.camera.calibration import calibrate_from_corners
from neucf_hw.camera.errors import CameraMismatchError
from neucf_hw.camera.sources import Frame, FrameSource

OPTIONS = RenderOptions(noise_sigma=2.0, shadows=True, seed=7)


def _calibration(camera: CameraModel = CameraModel(), **kw):
    renderer = Renderer(camera, options=OPTIONS)
    return calibrate_from_corners(renderer.render(Scene()).table_corners_px, resolution=(camera.width, camera.height),
                                  focal_px=camera.fx, **kw)


def _frame(camera: CameraModel = CameraModel(), tool=(44.0, 36.0)) -> np.ndarray:
    """The arm lying across the table from its base to ``tool``, as calibrate-arm sees it."""
    scene = Scene(end_effector_cm=tool, arm_base_cm=(28.0, -14.0), marker=Marker(*tool, 15.0))
    return Renderer(camera, options=OPTIONS).render(scene).image


def test_plan_grid_box_and_check_points() -> None:
    table = TableFrame()
    pts = grid_points(table, 3, 3)
    w = np.array([table.to_table(*p) for p in pts])
    assert np.allclose(w, [[8, 8], [26, 8], [44, 8], [44, 22], [26, 22], [8, 22], [8, 36], [26, 36], [44, 36]])
    box = table_box(table)
    assert box.x_m == pytest.approx((0.095, 0.545)) and box.y_m == pytest.approx((-0.25, 0.25)) and box.z_m == 0.0
    assert all(box.contains(*p) for p in pts) and all(box.contains(*p) for p in check_points(table))
    with pytest.raises(ValueError, match="at least 2x2"):
        grid_points(table, 1, 3)
    with pytest.raises(ValueError, match="outside the safe box"):
        Plan(np.array([[0.2, 0.0], [0.9, 0.0]]), box)
    with pytest.raises(ValueError, match="must be in \\(0, 10\\]"):
        Plan(pts, box, speed_cm_s=12.0)
    with pytest.raises(ValueError, match="finite and increasing"):
        SafeBox((0.3, 0.2), (0.0, 0.1), 0.0)
    assert "9 points at z = 0.000 m" in Plan(pts, box).describe()


def test_camera_check_passes_with_the_arm_across_the_table() -> None:
    cal = _calibration()
    for tool in [(44.0, 36.0), (3.0, 18.0), (26.0, 4.0)]:
        assert "table corners within 0.0" in verify_camera(cal, _frame(tool=tool), "lab.yaml")


@pytest.mark.parametrize("camera, message", [
    (CameraModel(yaw_deg=3.0), "corner is"),
    (CameraModel(yaw_deg=1.0), "corner is"),
    (CameraModel(height_cm=104.0), "corner is"),
    (CameraModel(width=1280, height=720, fx=933.3, fy=933.3), "gives 1280x720 frames but lab.yaml was calibrated at 1920x1080"),
])
def test_camera_check_refuses_another_camera(camera, message) -> None:
    with pytest.raises(CameraMismatchError, match=message):
        verify_camera(_calibration(), _frame(camera), "lab.yaml")


def test_camera_check_refuses_a_frame_without_the_table() -> None:
    with pytest.raises(CameraMismatchError, match="no table edges where lab.yaml puts them"):
        verify_camera(_calibration(), np.full((1080, 1920, 3), 90, np.uint8), "lab.yaml")


class _Live(FrameSource):
    """A live camera: frames queue up while nobody reads; ``discard_queued`` drops them."""

    def __init__(self) -> None:
        self.url, self.width, self.height, self.fps = "v4l2:///dev/video9", 1920, 1080, 30.0
        self.image, self.reads, self.discards = _frame(), 0, 0

    def read(self) -> Frame:
        self.reads += 1
        return Frame(self.image, 0.0, self.reads)

    def discard_queued(self) -> None:
        self.discards += 1


def test_sampler_drops_queued_frames_then_takes_the_median() -> None:
    source = _Live()
    sample = MarkerSampler(source, _calibration(), frames=3).sample()
    assert source.discards == 1 and source.reads == 3
    assert sample.seen == 3 and sample.plane_cm is not None
    with pytest.raises(ValueError, match="at least 1"):
        MarkerSampler(source, _calibration(), frames=0)


def test_the_emulator_stream_starts_afresh_after_discard_queued() -> None:
    """Frames streamed while nobody read may wait in transit; after discard_queued the next one is new."""
    from kortex_emulator.config import CameraConfig
    from kortex_emulator.emulator import Emulator, loopback_config
    from neucf_hw.camera.sources import open_source

    with Emulator(loopback_config(lockstep=False, camera=CameraConfig(width=320, height=180, fps=30.0))) as emu:
        with open_source(f"emulator://127.0.0.1:{emu.scene_port}?mode=stream&encoding=raw") as src:
            src.read()
            time.sleep(1.0)  # 30 frames are produced meanwhile; some queue in transit
            src.discard_queued()
            now = emu.core.arm.time
            assert src.read().t >= now - 1.0 / 30.0 - 1e-6


def test_marker_parallax_for_the_check() -> None:
    cal = _calibration()
    scale, why = check_plane_scale(cal, None)
    assert scale == pytest.approx(100 / 85, rel=1e-4) and "default marker height 15" in why
    scale, why = check_plane_scale(cal, {"marker": {"height_cm": 20.0, "plane_scale": 9.0}})
    assert scale == pytest.approx(100 / 80, rel=1e-4) and "last calibrate-arm" in why
    assert check_plane_scale(cal, {"marker": {"height_cm": 20.0}}, marker_height_cm=10.0)[0] == \
        pytest.approx(100 / 90, rel=1e-4)
    flat = calibrate_from_corners(cal.corners_px[:3], resolution=cal.resolution)  # no camera centre
    assert check_plane_scale(flat, {"marker": {"plane_scale": 1.2}})[0] == 1.2
    with pytest.raises(ValueError, match="run calibrate-arm first"):
        check_plane_scale(flat, None)
    with pytest.raises(ValueError, match="needs a camera calibration that knows the camera's height"):
        check_plane_scale(flat, None, marker_height_cm=15.0)
