"""Bad input to `neucf calibrate` / `detect` / `camera serve`: one line, the right exit code, no
traceback, and no file lost, replaced by a half-made one, or written where an input was."""
from __future__ import annotations

import argparse
import threading
import time
from concurrent import futures
from pathlib import Path

import cv2
import grpc
import numpy as np
import pytest
import yaml

from kortex_emulator.scene.render import CameraModel, Renderer, Scene
from neucf_hw.camera import cli
from neucf_hw.camera.calibration import (Calibration, affine_from_corners, calibrate_from_corners, calibration_text,
                                         load_calibration, save_calibration)
from neucf_hw.camera.detect import BeaconDetector
from neucf_hw.camera.errors import CalibrationError, SourceError
from neucf_hw.camera.sources import open_source
from neucf_hw.pb import neucf_scene_pb2 as spb
from neucf_hw.pb import neucf_scene_pb2_grpc as spbg

CORNERS = "760,460;200,460;200,100;760,100"


def _table_image() -> np.ndarray:
    img = np.full((540, 960, 3), 40, np.uint8)
    cv2.rectangle(img, (200, 100), (760, 460), (200, 200, 200), -1)
    return img


@pytest.fixture()
def lab(tmp_path):
    """A frame, and a good calibration (with its annotated image) made from it."""
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), _table_image())
    good = tmp_path / "good.yaml"
    cli.calibrate(image=frame, corners=CORNERS, out=good)
    return tmp_path, frame, good


def run(capsys, *argv: str) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="neucf")
    cli.add_arguments(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    code = args.handler(args)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith("neucf: ")
    return err.strip()


def contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# -- 1. the input frame is never overwritten -----------------------------------------------------

def test_calibrate_next_to_its_frame_keeps_the_frame(capsys, tmp_path):
    """--image f.png --out f.yaml wrote the annotated drawing over f.png."""
    frame = tmp_path / "f.png"
    cv2.imwrite(str(frame), _table_image())
    before = frame.read_bytes()
    code, out, _ = run(capsys, "calibrate", "--image", str(frame), "--auto", "--out", str(tmp_path / "f.yaml"))
    assert code == 0 and frame.read_bytes() == before
    assert out.strip().endswith(f"wrote {tmp_path / 'f.yaml'} and {tmp_path / 'f.annotated.png'}")
    assert cv2.imread(str(tmp_path / "f.annotated.png")).shape == (540, 960, 3)
    load_calibration(tmp_path / "f.yaml")


def test_calibrate_from_a_file_url_keeps_the_frame(tmp_path):
    frame = tmp_path / "f.png"
    cv2.imwrite(str(frame), _table_image())
    before = frame.read_bytes()
    text = cli.calibrate(source=f"file://{frame}", corners=CORNERS, out=tmp_path / "f.yaml")
    assert frame.read_bytes() == before and text.endswith("f.annotated.png")


def test_an_out_that_is_not_a_calibration_file_is_refused(capsys, lab):
    """--out x.png wrote the calibration, then the PNG over it ("wrote x.png and x.png")."""
    d, frame, _ = lab
    before = contents(d)
    code, _, err = run(capsys, "calibrate", "--image", str(frame), "--corners", CORNERS, "--out", str(d / "x.png"))
    assert code == 2 and "--out" in one_error_line(err) and ".yaml, .yml or .json" in err
    assert contents(d) == before


def test_annotated_path_never_names_an_input(tmp_path):
    out = tmp_path / "lab.yaml"
    assert cli.annotated_path(out) == tmp_path / "lab.png"
    assert cli.annotated_path(out, [tmp_path / "other.png"]) == tmp_path / "lab.png"
    assert cli.annotated_path(out, [tmp_path / "lab.png"]) == tmp_path / "lab.annotated.png"
    with pytest.raises(ValueError, match="among the input frames"):  # a folder source: its images are input
        cli.annotated_path(out, [tmp_path])


# -- 2. everything checked and made before anything is written ------------------------------------

@pytest.mark.parametrize("option", [
    ("--corners", "nan,1;2,1;1,5"),
    ("--corners", "1e9,460;200,460;200,100"),
    ("--corners", CORNERS, "--camera-height-cm", "inf"),
    ("--corners", CORNERS, "--camera-height-cm", "5"),
    ("--corners", CORNERS, "--focal-px", "inf"),
    ("--corners", CORNERS, "--focal-px", "1e-300"),
    ("--corners", CORNERS, "--focal-px", "50"),  # a camera below the ball: detect refused the file
])
def test_bad_input_leaves_the_good_calibration_as_it_was(capsys, lab, option):
    d, frame, good = lab
    before = contents(d)
    code, out, err = run(capsys, "calibrate", "--image", str(frame), *option, "--out", str(good))
    assert code == 2 and out == ""
    one_error_line(err)
    assert contents(d) == before
    load_calibration(good)


@pytest.mark.parametrize("table", ["infx47", "52xnan", "0x47", "52x1e300"])
def test_a_bad_table_size_is_a_usage_error(capsys, lab, table):
    d, frame, good = lab
    before = contents(d)
    with pytest.raises(SystemExit) as ex:
        run(capsys, "calibrate", "--image", str(frame), "--corners", CORNERS, "--table", table, "--out", str(good))
    assert ex.value.code == 2 and "table size" in capsys.readouterr().err
    assert contents(d) == before


def test_calibrate_writes_only_what_detect_reads(tmp_path):
    """Whatever focal length is given, calibrate either refuses it or writes a file detect uses."""
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), _table_image())
    for focal in (0.5, 3.0, 100.0, 800.0, 1e5, 1e9):
        out = tmp_path / f"f{focal:g}.yaml"
        try:
            cli.calibrate(image=frame, corners=CORNERS, out=out, focal_px=focal)
        except ValueError:
            assert not out.exists()
            continue
        cli.detect(frame, out)


def test_save_refuses_a_calibration_the_loader_refuses(tmp_path):
    cal = calibrate_from_corners([[760, 460], [200, 460], [200, 100]], resolution=(960, 540))
    low = Calibration(**{**cal.__dict__, "camera_center_cm": (26.0, 23.5, 3.0)})
    with pytest.raises(CalibrationError, match="camera.center_cm"):
        save_calibration(low, tmp_path / "c.yaml")
    with pytest.raises(CalibrationError, match="camera.center_cm"):
        calibration_text(low, tmp_path / "c.yaml")
    assert not list(tmp_path.iterdir())


# -- 3. detect: its --annotated image, and calibrations it cannot use ------------------------------

@pytest.mark.parametrize("name, expect", [
    ("a.txt", "not an image file name"),
    ("sub", "is a directory"),
    ("nodir/a.png", "does not exist"),
    ("frame.png", "is an input"),
    ("good.yaml", "not an image file name"),
])
def test_a_bad_annotated_path_is_refused_before_any_work(capsys, lab, name, expect):
    d, frame, good = lab
    (d / "sub").mkdir()
    before = contents(d)
    code, out, err = run(capsys, "detect", str(frame), "--calib", str(good), "--annotated", str(d / name))
    assert code == 2 and out == "" and expect in one_error_line(err)
    assert contents(d) == before and not (d / "nodir").exists()


def test_detect_writes_the_annotated_image(capsys, lab):
    d, frame, good = lab
    code, _, _ = run(capsys, "detect", str(frame), "--calib", str(good), "--annotated", str(d / "seen.jpg"))
    assert code == 0 and cv2.imread(str(d / "seen.jpg")).shape == (540, 960, 3)


def test_a_failed_image_write_names_the_file_not_its_temporary(capsys, lab, monkeypatch):
    d, frame, good = lab

    def full(path, data):
        raise OSError(28, "No space left on device", str(Path(path).parent / ".seen.png.k2j4"))

    monkeypatch.setattr(cli, "write_image_file", full)
    code, _, err = run(capsys, "detect", str(frame), "--calib", str(good), "--annotated", str(d / "seen.png"))
    assert code == 1 and one_error_line(err) == f"neucf: cannot write {d / 'seen.png'}: No space left on device"


def _absurd_calibration_dict() -> dict:
    """A calibration self-consistent in every map but with a corner a billion pixels away."""
    c = np.array([[1e9, 460.0], [200.0, 460.0], [200.0, 100.0]])
    good = calibrate_from_corners([[760, 460], [200, 460], [200, 100]], resolution=(960, 540)).to_dict()
    good.update(corners_px=c.tolist(), affine=affine_from_corners(c, (52.0, 47.0)).tolist())
    return good


def test_the_loader_refuses_a_corner_far_outside_the_frame(capsys, lab):
    d, frame, _ = lab
    bad = d / "bad.yaml"
    bad.write_text(yaml.safe_dump(_absurd_calibration_dict()))
    with pytest.raises(CalibrationError, match="'corners_px'.*far outside the 960x540 frame"):
        load_calibration(bad)
    code, _, err = run(capsys, "detect", str(frame), "--calib", str(bad))
    assert code == 2 and "corners_px" in one_error_line(err)


def test_the_detector_refuses_what_it_cannot_map(tmp_path):
    """A Calibration made in code (no loader) that detection cannot use: ValueError, not an OpenCV error."""
    d = _absurd_calibration_dict()
    cal = calibrate_from_corners([[760, 460], [200, 460], [200, 100]], resolution=(960, 540))
    far = Calibration(**{**cal.__dict__, "corners_px": np.array(d["corners_px"]), "affine": np.array(d["affine"])})
    with pytest.raises(ValueError, match="far outside"):
        BeaconDetector(far)
    # the table (its corners within reach of the frame) just off the image: a sliver of its surroundings in it
    sliver = calibrate_from_corners([[-80.0, 460], [-640.0, 460], [-640.0, 100]], resolution=(960, 540))
    with pytest.raises(ValueError, match=r"only 2x\d+ px of the calibrated table .* inside the 960x540 image"):
        BeaconDetector(sliver)
    with pytest.raises(ValueError, match="inside the 960x540 image"):  # which calibrate wrote, and detect refused
        cli.calibrate(image=_write(tmp_path), corners="-80,460;-640,460;-640,100", out=tmp_path / "s.yaml")
    assert not (tmp_path / "s.yaml").exists() and not (tmp_path / "s.png").exists()


def _write(tmp_path: Path) -> Path:
    p = tmp_path / "frame.png"
    cv2.imwrite(str(p), _table_image())
    return p


# -- 4. camera serve: a source that dies is an error ----------------------------------------------

SMALL = CameraModel(width=320, height=240, fx=300, fy=300, height_cm=120)


class DyingScene(spbg.SceneServicer):
    """A scene service that gives ``frames`` frames and then cancels its calls, as a server going away does."""

    def __init__(self, frames: int = 3) -> None:
        self.image = Renderer(SMALL).render(Scene()).image
        self.corners = Renderer(SMALL).corners_px
        self.frames, self.index, self.lock = frames, 0, threading.Lock()

    def GetCameraInfo(self, request, context):
        return spb.CameraInfo(width=320, height=240, fps=30.0,
                              table_corners_px=[spb.PixelPoint(u=u, v=v) for u, v in self.corners])

    def _next(self, context):
        with self.lock:
            self.index += 1
            k = self.index
        if k > self.frames:
            context.cancel()
            time.sleep(0.2)
        return spb.CameraFrame(width=320, height=240, encoding=spb.RAW_BGR, data=self.image.tobytes(),
                               time_s=k / 30.0, index=k)

    def GetFrame(self, request, context):
        return self._next(context)

    def StreamFrames(self, request, context):
        while context.is_active():
            yield self._next(context)


@pytest.fixture()
def dying_scene():
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    svc = DyingScene()
    spbg.add_SceneServicer_to_server(svc, server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    yield port, svc, server
    server.stop(None)


@pytest.mark.parametrize("mode", ["poll", "stream"])
def test_a_call_the_server_cancels_is_an_error_not_the_end(dying_scene, mode):
    port, _, _ = dying_scene
    with open_source(f"emulator://127.0.0.1:{port}?mode={mode}&encoding=raw") as src:
        assert all(src.read() is not None for _ in range(3))
        with pytest.raises(SourceError, match=f"127.0.0.1:{port} failed: CANCELLED"):
            src.read()


def test_a_server_shutting_down_is_an_error(dying_scene):
    port, svc, server = dying_scene
    svc.frames = 10 ** 9
    with open_source(f"emulator://127.0.0.1:{port}?mode=stream&encoding=raw") as src:
        assert src.read() is not None
        server.stop(0)
        with pytest.raises(SourceError, match="UNAVAILABLE|CANCELLED"):
            while src.read() is not None:
                pass


def test_closing_the_source_ends_its_stream_cleanly(dying_scene):
    """close() (Ctrl-C on `camera serve`) cancels the call a reader waits in: the end, not an error."""
    port, svc, _ = dying_scene
    svc.frames = 10 ** 9
    src = open_source(f"emulator://127.0.0.1:{port}?mode=stream&encoding=raw")
    got: list = []
    reader = threading.Thread(target=lambda: got.extend(iter(src.read, None)), daemon=True)
    svc.lock.acquire()  # the server stalls: the reader waits in the call
    try:
        reader.start()
        time.sleep(0.3)
        src.close()
        reader.join(5.0)
    finally:
        svc.lock.release()
    assert not reader.is_alive() and got == []
    assert src.read() is None


def test_camera_serve_exits_1_when_its_source_dies(dying_scene, tmp_path, capsys):
    port, _, _ = dying_scene
    url = f"emulator://127.0.0.1:{port}?encoding=raw"
    with open_source(url) as src:
        cal = src.calibration()
    code = cli._run(cli.serve, url, cal, port=0, stop_event=threading.Event())
    out, err = capsys.readouterr()
    assert code == 1 and "camera service stopped after 3 frames" in one_error_line(err)
    assert "CANCELLED" in err and "stopped after" not in out


def test_camera_serve_exits_0_at_the_end_of_a_file(tmp_path, capsys):
    image = Renderer(SMALL).render(Scene()).image
    cv2.imwrite(str(tmp_path / "f0.png"), image)
    cal = calibrate_from_corners(Renderer(SMALL).corners_px, resolution=(320, 240))
    code = cli._run(cli.serve, f"file://{tmp_path}/", cal, port=0, stop_event=threading.Event())
    assert code == 0 and capsys.readouterr().out.strip().endswith("camera service stopped after 1 frames")


# -- 5. output paths, input files, URL options ---------------------------------------------------

def test_an_out_that_is_a_directory_is_named(capsys, lab):
    d, frame, _ = lab
    (d / "somedir").mkdir()
    before = contents(d)
    code, _, err = run(capsys, "calibrate", "--image", str(frame), "--corners", CORNERS, "--out", str(d / "somedir"))
    assert code == 2 and one_error_line(err).startswith(f"neucf: --out {d / 'somedir'} is a directory")
    assert contents(d) == before and not list(d.glob(".*"))


def test_a_failed_calibration_write_names_the_file_not_its_temporary(capsys, lab, monkeypatch):
    d, frame, good = lab
    before = good.read_bytes()

    def denied(path, text):
        raise PermissionError(13, "Permission denied", str(Path(path).parent / ".good.yaml.x81ab"))

    monkeypatch.setattr(cli, "write_atomic", denied)
    code, _, err = run(capsys, "calibrate", "--image", str(frame), "--corners", CORNERS, "--out", str(good))
    assert code == 1 and one_error_line(err) == f"neucf: cannot write {good}: Permission denied"
    assert good.read_bytes() == before


@pytest.mark.parametrize("command", ["calibrate", "detect"])
@pytest.mark.parametrize("bad", ["missing.png", "not_an_image.png"])
def test_an_image_that_cannot_be_read_is_bad_input(capsys, lab, command, bad):
    """Exit 2, as a calibration file that cannot be read is (it was 1)."""
    d, _, good = lab
    (d / "not_an_image.png").write_text("hello")
    argv = (["calibrate", "--image", str(d / bad), "--auto", "--out", str(d / "new.yaml")] if command == "calibrate"
            else ["detect", "--image", str(d / bad), "--calib", str(good)])
    code, _, err = run(capsys, *argv)
    assert code == 2 and str(d / bad) in one_error_line(err)
    assert not (d / "new.yaml").exists()


def test_a_snapshot_saves_one_frame_to_read_the_corners_off(tmp_path, capsys) -> None:
    from neucf_hw.cli.main import main as neucf

    img = np.zeros((54, 96, 3), np.uint8)
    img[10:20, 30:40] = (10, 200, 30)
    frame = tmp_path / "in.png"
    cv2.imwrite(str(frame), img)
    url = f"file://{frame}"
    assert neucf(["camera", "snapshot", "--source", url, "--out", str(tmp_path / "snap.png")]) == 0
    assert "wrote" in capsys.readouterr().out and (cv2.imread(str(tmp_path / "snap.png")) == img).all()
    for out, message in ((frame, "is an input of this command"), (tmp_path / "snap.txt", "not an image file name"),
                         (tmp_path / "none" / "s.png", "does not exist")):
        assert neucf(["camera", "snapshot", "--source", url, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    assert (cv2.imread(str(frame)) == img).all()


def test_calibrate_without_corners_says_how_to_read_them_off_a_frame(tmp_path, capsys) -> None:
    from neucf_hw.cli.main import main as neucf

    assert neucf(["calibrate", "--image", str(tmp_path / "f.png"), "--out", str(tmp_path / "c.yaml")]) == 2
    err = capsys.readouterr().err
    assert "neucf camera snapshot --source URL --out frame.png" in err and "auto=True" not in err
