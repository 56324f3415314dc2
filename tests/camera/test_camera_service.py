import cv2
import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, RenderOptions, Scene
from neucf_hw.beacons import BeaconKind, Visibility
from neucf_hw.camera.calibration import calibrate_from_corners, save_calibration
from neucf_hw.camera.errors import CameraError
from neucf_hw.camera.service import BeaconStreamClient, serve

CAM = CameraModel(width=960, height=540, fx=700, fy=700)


@pytest.fixture()
def rendered_dir(tmp_path):
    r = Renderer(CAM, options=RenderOptions(noise_sigma=3, seed=1))
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(6):
        img = r.render(Scene(beacons=[Ball("target", 27, 35), Ball("stop", 10 + k * 0.1, 20)])).image
        cv2.imwrite(str(frames / f"{k:03d}.png"), img)
    corners = r.corners_px
    cal = calibrate_from_corners(corners, resolution=(CAM.width, CAM.height), focal_px=CAM.fx, name="svc")
    return frames, save_calibration(cal, tmp_path / "svc.yaml")


def test_stream_beacons_from_file_source(rendered_dir):
    frames, calib = rendered_dir
    server = serve(f"file://{frames}/?fps=30&loop=1&realtime=1", calib, port=0)
    try:
        with BeaconStreamClient(server.address) as client:
            lists = list(client.stream(max_frames=5))
            assert len(lists) == 5
            for states in lists:
                kinds = {s.kind: s for s in states}
                assert set(kinds) == {BeaconKind.TARGET, BeaconKind.STOP}
                assert np.hypot(kinds[BeaconKind.TARGET].table_cm[0] - 27,
                                kinds[BeaconKind.TARGET].table_cm[1] - 35) < 0.3
                assert all(s.visibility is Visibility.STATIONARY for s in states)
            (f,) = list(client.frames(annotated=True, max_frames=1))
            img = cv2.imdecode(np.frombuffer(f.annotated_jpeg, np.uint8), cv2.IMREAD_COLOR)
            assert img.shape == (540, 960, 3)
            assert f.processing_ms > 0
            assert {s.kind for s in client.latest()} == {BeaconKind.TARGET, BeaconKind.STOP}
            st = client.status()
            assert st.running and st.calibration_name == "svc" and st.width == 960 and st.frames_processed >= 5
    finally:
        server.stop()


def test_stream_ends_with_the_source(rendered_dir):
    frames, calib = rendered_dir
    server = serve(f"file://{frames}/?fps=30&realtime=1", calib, port=0)
    try:
        with BeaconStreamClient(server.address) as client:
            got = list(client.frames())
            assert 1 <= len(got) <= 6 and got[-1].index == 5
            assert not client.status().running
    finally:
        server.stop()


def test_resolution_mismatch_and_unreachable(rendered_dir, tmp_path):
    frames, _ = rendered_dir
    cal = calibrate_from_corners([[0, 0], [100, 0], [100, 100]], resolution=(1920, 1080))
    with pytest.raises(ValueError, match="960x540 but the calibration was made at 1920x1080"):
        serve(f"file://{frames}/", cal, port=0)
    with pytest.raises(CameraError, match="not reachable"):
        list(BeaconStreamClient("127.0.0.1:1", timeout_s=0.3).stream())
