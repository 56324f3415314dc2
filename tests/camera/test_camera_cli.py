import argparse
import json
import re

import cv2
import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, RenderOptions, Scene
from neucf_hw.camera import cli
from neucf_hw.camera.calibration import load_calibration


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    r = Renderer(CameraModel(yaw_deg=6), options=RenderOptions(noise_sigma=4, shadows=True, clutter=True, seed=4))
    out = r.render(Scene(beacons=[Ball("target", 27, 35), Ball("stop", 12, 8)]))
    path = d / "frame.png"
    cv2.imwrite(str(path), out.image)
    return d, path, out


def test_calibrate_auto_then_detect(frame):
    d, path, out = frame
    text = cli.calibrate(image=path, auto=True, out=d / "cal.yaml", focal_px=1400)
    assert "affine M" in text and "homography" in text and "residual affine_fourth_corner" in text
    assert (d / "cal.png").exists() and cv2.imread(str(d / "cal.png")).shape == out.image.shape
    cal = load_calibration(d / "cal.yaml")
    assert np.abs(cal.corners_px - out.table_corners_px).max() < 2
    txt = cli.detect(path, d / "cal.yaml")
    found = {m[0]: (float(m[1]), float(m[2]))
             for m in re.findall(r"^(\w+) +\(\w+\) at x=([\d.]+) cm, y=([\d.]+) cm", txt, re.M)}
    assert np.allclose(found["orange"], (27, 35), atol=0.3) and np.allclose(found["green"], (12, 8), atol=0.3)
    js = json.loads(cli.detect(path, d / "cal.yaml", as_json=True))
    got = {b["color"]: (b["x_cm"], b["y_cm"]) for b in js}
    assert np.allclose(got["orange"], (27, 35), atol=0.3) and np.allclose(got["green"], (12, 8), atol=0.3)


def test_calibrate_from_three_given_corners(frame):
    d, path, out = frame
    spec = ";".join(f"{u:.2f},{v:.2f}" for u, v in out.table_corners_px[:3])
    text = cli.calibrate(image=path, corners=spec, out=d / "three.json", camera_height_cm=100)
    assert "model affine" in text and "above the table" in text
    assert load_calibration(d / "three.json").model == "affine"


def test_bad_arguments(frame):
    d, path, _ = frame
    with pytest.raises(ValueError, match="u,v;u,v;u,v"):
        cli.calibrate(image=path, corners="1,2;3,4", out=d / "x.yaml")
    with pytest.raises(ValueError, match="exactly one of source"):
        cli.calibrate(auto=True, out=d / "x.yaml")


def test_argparse_wiring(frame, capsys):
    d, path, _ = frame
    parser = argparse.ArgumentParser(prog="neucf")
    cli.add_arguments(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["calibrate", "--image", str(path), "--auto", "--out", str(d / "p.yaml"),
                              "--table", "52x47", "--focal-px", "1400"])
    assert args.handler(args) == 0
    args = parser.parse_args(["detect", str(path), "--calib", str(d / "p.yaml"), "--json"])
    assert args.handler(args) == 0
    args = parser.parse_args(["detect", str(path), "--calib", str(d / "missing.yaml")])
    assert args.handler(args) == 2  # bad input
    printed = capsys.readouterr()
    assert '"color": "orange"' in printed.out and "neucf: cannot read calibration file" in printed.err
    assert "cannot read" not in printed.out  # errors on stderr: `--json > file` stays valid
    args = parser.parse_args(["camera", "serve", "--source", "v4l2:///dev/video99", "--calib", str(d / "p.yaml")])
    assert args.handler(args) == 1  # the device, at run time
    assert "/dev/video99 does not exist" in capsys.readouterr().err
