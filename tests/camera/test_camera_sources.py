import threading
from concurrent import futures

import cv2
import grpc
import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, Scene
from neucf_hw.camera.errors import CameraNotFoundError, SourceError
from neucf_hw.camera.sources import open_source, read_one, source_factory
from neucf_hw.pb import neucf_scene_pb2 as spb
from neucf_hw.pb import neucf_scene_pb2_grpc as spbg

SMALL = CameraModel(width=320, height=240, fx=300, fy=300, height_cm=120)


def _images(n=3):
    r = Renderer(SMALL)
    return [r.render(Scene(beacons=[Ball("target", 5 + 10 * k, 20)])).image for k in range(n)]


def test_missing_v4l2_device_names_it_and_lists_present(tmp_path):
    with pytest.raises(CameraNotFoundError, match=r"/dev/video99 does not exist; present: "):
        open_source("v4l2:///dev/video99?width=1920&height=1080&fps=30")


@pytest.mark.parametrize("url,match", [
    ("v4l2:///dev/video0?widht=1920", r"unknown option 'widht'.*v4l2:///dev/videoN\?width="),
    ("v4l2:///dev/video0?fps=fast", r"bad value 'fast' for option 'fps'"),
    ("v4l2://dev/video0", "three slashes"),
    ("file:///tmp/x.png?speed=2", r"unknown option 'speed'.*file:///path/"),
    ("emulator://127.0.0.1", "emulator://HOST:PORT"),
    ("emulator://127.0.0.1:1?encoding=gif", r"bad value 'gif' for option 'encoding'"),
    ("emulator://127.0.0.1:1?mode=push", r"bad value 'push' for option 'mode'"),
    ("v4l2:///dev/video0?fourcc=MJ", r"bad value 'MJ' for option 'fourcc'"),
    ("rtsp://camera/stream", "unknown frame source"),
    # numbers: finite and in range (timeout_s=inf was accepted, then every request timed out at once)
    ("emulator://127.0.0.1:1?timeout_s=inf", r"bad value 'inf' for option 'timeout_s' \(a number above 0 and at "
                                             r"most 3600 s\)"),
    ("emulator://127.0.0.1:1?timeout_s=nan", r"bad value 'nan' for option 'timeout_s'"),
    ("file:///tmp/x.png?fps=inf", r"bad value 'inf' for option 'fps'"),
    ("v4l2:///dev/video0?width=100000", r"bad value '100000' for option 'width'"),
    ("v4l2:///dev/video0?height=0", r"bad value '0' for option 'height'"),
])
def test_bad_urls_show_expected_form(url, match):
    with pytest.raises(ValueError, match=match):
        open_source(url)
    with pytest.raises(ValueError, match=match):  # the same, found without opening anything
        source_factory(url)


def test_source_factory_checks_the_form_and_opens_nothing(tmp_path):
    """A command checks its camera URL before it starts (cli.lab.check_world_arguments): the form
    and options are checked at once, while a missing device or file is found only on opening."""
    missing = source_factory("v4l2:///dev/video99?width=640&fps=15")
    with pytest.raises(CameraNotFoundError, match="/dev/video99"):
        missing()
    with pytest.raises(SourceError, match="no such file"):
        source_factory(f"file://{tmp_path}/none.png?loop=1")()
    source_factory("emulator://127.0.0.1:1?encoding=shm&mode=stream")  # no channel is opened


def test_image_directory_and_single_image(tmp_path):
    imgs = _images(3)
    for k, im in enumerate(imgs):
        cv2.imwrite(str(tmp_path / f"f{k:03d}.png"), im)
    (tmp_path / "notes.txt").write_text("not an image")
    with open_source(f"file://{tmp_path}/?fps=10") as src:
        frames = list(src)
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.t for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    assert all(np.array_equal(f.image, im) for f, im in zip(frames, imgs))
    with open_source(f"file://{tmp_path}/f001.png?loop=1") as src:
        a, b = src.read(), src.read()
        assert np.array_equal(a.image, imgs[1]) and b.index == 1 and src.width == 320
    assert read_one(str(tmp_path / "f002.png")).image.shape == (240, 320, 3)
    with pytest.raises(SourceError, match="no such file"):
        open_source(f"file://{tmp_path}/missing.png")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match="no images"):
        open_source(f"file://{empty}/")


def test_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (320, 240))
    if not w.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    imgs = _images(4)
    for im in imgs:
        w.write(im)
    w.release()
    with open_source(f"file://{path}") as src:
        frames = list(src)
    assert len(frames) == 4 and frames[3].t == pytest.approx(3 / 15.0)
    assert np.abs(frames[2].image.astype(int) - imgs[2]).mean() < 8  # JPEG-compressed


class FakeScene(spbg.SceneServicer):
    """Enough of kortex_emulator's scene service for the camera source."""

    def __init__(self):
        self.r = Renderer(SMALL)
        self.index = 0
        self.lock = threading.Lock()

    def GetCameraInfo(self, request, context):
        return spb.CameraInfo(width=320, height=240, fps=30.0,
                              table_corners_px=[spb.PixelPoint(u=u, v=v) for u, v in self.r.corners_px])

    def _frame(self, req):
        with self.lock:
            self.index += 1
            k = self.index
        img = self.r.render(Scene(beacons=[Ball("stop", 10, 10)])).image
        if req.encoding == spb.RAW_BGR:
            data = img.tobytes()
        else:
            ext = ".png" if req.encoding == spb.PNG else ".jpg"
            data = cv2.imencode(ext, img)[1].tobytes()
        return spb.CameraFrame(width=320, height=240, encoding=req.encoding or spb.JPEG, data=data,
                               time_s=k / 30.0, index=k)

    def GetFrame(self, request, context):
        return self._frame(request)

    def StreamFrames(self, request, context):
        for _ in range(3):
            yield self._frame(request)


@pytest.fixture()
def fake_emulator():
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    svc = FakeScene()
    spbg.add_SceneServicer_to_server(svc, server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    yield port, svc
    server.stop(None)


@pytest.mark.parametrize("encoding", ["raw", "png", "jpeg"])
def test_emulator_source(fake_emulator, encoding):
    port, svc = fake_emulator
    expect = svc.r.render(Scene(beacons=[Ball("stop", 10, 10)])).image
    with open_source(f"emulator://127.0.0.1:{port}?encoding={encoding}") as src:
        assert (src.width, src.height) == (320, 240) and len(src.table_corners_px) == 4
        f1, f2 = src.read(), src.read()
    assert f2.index == f1.index + 1 and f2.t == pytest.approx(f1.t + 1 / 30.0)
    diff = np.abs(f1.image.astype(int) - expect).mean()
    assert diff == 0 if encoding != "jpeg" else diff < 5


def test_emulator_stream_mode_ends(fake_emulator):
    port, _ = fake_emulator
    with open_source(f"emulator://127.0.0.1:{port}?mode=stream&encoding=png") as src:
        assert len(list(src)) == 3


def test_emulator_unreachable():
    with socket_free_port() as port:
        with pytest.raises(SourceError, match="unreachable"):
            open_source(f"emulator://127.0.0.1:{port}?timeout_s=0.3")


class socket_free_port:
    def __enter__(self):
        import socket

        self.s = socket.socket()
        self.s.bind(("127.0.0.1", 0))  # bound, not listening: connections are refused
        return self.s.getsockname()[1]

    def __exit__(self, *exc):
        self.s.close()
