"""`neucf calibrate-arm` against the emulator (lockstep, free loopback ports) with its table deliberately
misplaced: 3 cm and 4 degrees from what the calibration file believes."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from kortex_emulator.config import CameraConfig, MarkerConfig
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.arm import load_table_frame
from neucf_hw.camera.arm_fit import placement_difference
from neucf_hw.camera.calibration import load_calibration

from free_ports import free_port
from calib_arm_rig import (MISPLACED, TABLE, camera_url, hide_marker, lab_file, near, run_cli, tamper, tool_base)

ROW1 = ((0.165, -0.18), (0.165, 0.0), (0.165, 0.18))  # the grid's first row, base frame (m)


def start(**overrides) -> Emulator:
    config = dict(table_to_base=MISPLACED.tolist(), marker=MarkerConfig(enabled=True))
    config.update(overrides)
    return Emulator(loopback_config(**config)).start()


@pytest.fixture(scope="module")
def emu():
    emulator = start()
    yield emulator
    emulator.stop()


def args(emu, calib) -> list[str]:
    return ["--arm", emu.url, "--camera", camera_url(emu), "--calib", str(calib)]


def test_recovers_the_true_placement_and_keeps_the_rest_of_the_file(emu, tmp_path) -> None:
    calib = lab_file(tmp_path)
    before = yaml.safe_load(calib.read_text())
    code, out, err = run_cli(*args(emu, calib), "--yes")
    assert code == 0, err
    diff = placement_difference(load_table_frame(calib).matrix, MISPLACED, TABLE)
    print(f"\nrecovered placement: off by {diff['max_mm']:.3f} mm (largest over the table's corners), "
          f"{diff['centre_mm']:.3f} mm at the centre, {diff['rotation_deg']:+.4f} deg")
    assert diff["max_mm"] < 2.0 and abs(diff["rotation_deg"]) < 0.2 and not diff["mirrored_differs"]
    assert "fit: 9 points" in out and "turned +4.0" in out and "wrote table_to_base" in out
    after = yaml.safe_load(calib.read_text())
    assert {k: v for k, v in after.items() if k not in ("table_to_base", "arm_calibration")} == \
        {k: v for k, v in before.items() if k != "table_to_base"}  # every other key kept, in order
    assert list(after)[:len(before)] == list(before)
    assert after["table_to_base"]["tool_theta_deg"] == [180.0, 0.0, -90.0]
    assert calib.read_text().startswith("# neucf-hw camera calibration")
    block = after["arm_calibration"]
    assert block["points_used"] == 9 and block["points_dropped"] == [] and block["residuals_cm"]["rms"] < 0.05
    assert abs(block["marker"]["height_cm"] - 15.0) < 0.3 and block["placement"]["mirrored"] is True
    assert abs(block["change_from_previous"]["rotation_deg"] - 4.0) < 0.2
    assert abs(block["change_from_previous"]["centre_mm"] - 30.0) < 2.0
    assert ":***@" in block["arm"]  # the password is not written
    load_calibration(calib)  # still a valid camera calibration
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lab.yaml"]  # no temporary file left


def test_check_reports_the_error_and_never_writes(emu, tmp_path) -> None:
    calib = lab_file(tmp_path)
    text = calib.read_text()
    code, out, err = run_cli(*args(emu, calib), "--check", "--yes")
    assert code == 1 and "camera vs arm at 3 points" in out
    errors = [float(v) for v in out.split("errors [")[1].split("]")[0].split(",")]
    assert all(15.0 < e < 45.0 for e in errors), errors  # the misplacement, in mm
    assert calib.read_text() == text
    assert run_cli(*args(emu, calib), "--yes")[0] == 0
    text = calib.read_text()
    code, out, err = run_cli(*args(emu, calib), "--check", "--yes")
    errors = [float(v) for v in out.split("errors [")[1].split("]")[0].split(",")]
    assert code == 0 and max(errors) < 1.0, out
    assert "(last calibrate-arm)" in out and calib.read_text() == text


def test_marker_never_seen(tmp_path) -> None:
    bare = start(marker=MarkerConfig(enabled=False))
    try:
        calib = lab_file(tmp_path)
        text = calib.read_text()
        code, out, err = run_cli(*args(bare, calib), "--yes", "--grid", "2x2")
    finally:
        bare.stop()
    assert code == 1 and len(err.splitlines()) == 1
    assert "never saw the marker at any of the 4 points" in err and "unchanged" in err
    assert calib.read_text() == text


def test_fewer_than_three_points_seen(emu, tmp_path, monkeypatch) -> None:
    tamper(monkeypatch, emu, lambda img, b: img if near(b, *ROW1[:2]) else hide_marker(img))
    calib = lab_file(tmp_path)
    text = calib.read_text()
    code, out, err = run_cli(*args(emu, calib), "--yes", "--frames", "3")
    assert code == 1 and "only 2 points where the camera saw the marker, need at least 3" in err
    assert out.count("marker not seen (0 of 3 frames)") == 7
    assert calib.read_text() == text


def test_points_seen_on_a_line_only(emu, tmp_path, monkeypatch) -> None:
    tamper(monkeypatch, emu, lambda img, b: img if near(b, *ROW1) else hide_marker(img))
    calib = lab_file(tmp_path)
    text = calib.read_text()
    code, out, err = run_cli(*args(emu, calib), "--yes", "--frames", "3")
    assert code == 1 and "the 3 points where the camera saw the marker lie on a line" in err
    assert calib.read_text() == text


def test_planned_points_on_a_line_are_refused_before_moving(emu, tmp_path) -> None:
    calib = lab_file(tmp_path)
    text, pose = calib.read_text(), tool_base(emu)
    code, out, err = run_cli(*args(emu, calib), "--yes", "--points", "0.2,-0.1;0.3,0.0;0.4,0.1")
    assert code == 2 and "the 3 planned points lie on a line" in err and len(err.splitlines()) == 1
    assert np.allclose(tool_base(emu), pose, atol=1e-6) and calib.read_text() == text


def test_a_far_off_detection_is_dropped_and_reported(emu, tmp_path, monkeypatch) -> None:
    import cv2

    def decoy(img, b):
        if not near(b, (0.305, 0.0)):
            return img
        img = hide_marker(img)
        cv2.circle(img, (700, 500), 30, (200, 60, 210), -1)  # something magenta, 10 cm away
        return img

    tamper(monkeypatch, emu, decoy)
    calib = lab_file(tmp_path)
    code, out, err = run_cli(*args(emu, calib), "--yes", "--frames", "3")
    assert code == 0, err
    assert "dropped point 5: seen" in out and "cm from where the other points put it" in out
    assert "fit: 8 points" in out
    block = yaml.safe_load(calib.read_text())["arm_calibration"]
    assert [d["point"] for d in block["points_dropped"]] == [5]
    diff = placement_difference(load_table_frame(calib).matrix, MISPLACED, TABLE)
    assert diff["max_mm"] < 2.0 and abs(diff["rotation_deg"]) < 0.2


def test_a_camera_that_is_not_the_calibrated_one(tmp_path) -> None:
    calib = lab_file(tmp_path)
    text = calib.read_text()
    for camera, expected in ((CameraConfig(yaw_deg=3.0), "corner is"),
                             (CameraConfig(width=960, height=540), "gives 960x540 frames but")):
        other = start(camera=camera)
        try:
            pose = tool_base(other)
            code, out, err = run_cli(*args(other, calib), "--yes")
            assert np.allclose(tool_base(other), pose, atol=1e-6)  # nothing moved
        finally:
            other.stop()
        assert code == 1 and expected in err and len(err.splitlines()) == 1, err
        assert "not the calibrated camera" in err or "not the camera that was calibrated" in err
    assert calib.read_text() == text


def test_confirmation(emu, tmp_path) -> None:
    calib = lab_file(tmp_path)
    pose = tool_base(emu)
    code, out, err = run_cli(*args(emu, calib))  # stdin closed, no --yes
    assert code == 2 and "stdin is closed; pass --yes" in err and "safe box" in out
    code, out, err = run_cli(*args(emu, calib), ask=lambda prompt: "n")
    assert code == 1 and "cancelled: the arm did not move" in err
    assert np.allclose(tool_base(emu), pose, atol=1e-6)
    prompts = []
    code, out, err = run_cli(*args(emu, calib), "--check", "--skip-camera-check",
                             ask=lambda prompt: prompts.append(prompt) or "yes")
    assert prompts == ["Move the arm? [y/N] "] and "camera vs arm" in out
    assert "camera: not checked against the calibration (--skip-camera-check)" in out

    def interrupt(prompt: str) -> str:
        raise KeyboardInterrupt

    code, out, err = run_cli(*args(emu, calib), ask=interrupt)
    assert code == 130 and "interrupted" in err


@pytest.mark.parametrize("extra, message", [
    (["--speed-cm-s", "20"], "calibration speed 20.0 cm/s must be in (0, 10]"),
    (["--grid", "1x3"], "needs 2 to 7 columns and rows"),
    (["--grid", "three"], "expected COLUMNSxROWS"),
    (["--points", "0.2,0.0;0.3,0.1"], "gives 2 point(s)"),
    (["--points", "0.2,0.0;0.3,0.1;0.9,0.0"], "point 3 at base (0.900, 0.000) m is outside the safe box"),
    (["--box", "0.1,0.2,0.3"], "expected XMIN,XMAX,YMIN,YMAX"),
    (["--marker-hsv", "1,2"], "HSV range"),
    (["--frames", "0"], "frames per point must be at least 1"),
    (["--tolerance-cm", "-1"], "--tolerance-cm -1.0 must be a positive number"),
    (["--plane-z-m", "-0.3"], "is 30.0 cm below the calibration's plane"),  # into the table
    (["--plane-z-m", "0.5"], "more than 30 cm above the calibration's plane"),
    (["--plane-z-m", "nan"], "must be a finite height"),
])
def test_usage_errors_exit_2_without_moving(emu, tmp_path, extra, message) -> None:
    calib = lab_file(tmp_path)
    pose = tool_base(emu)
    code, out, err = run_cli(*args(emu, calib), "--yes", *extra)
    assert code == 2 and message in err and len(err.splitlines()) == 1, err
    assert np.allclose(tool_base(emu), pose, atol=1e-6)


def test_bad_calibration_files(emu, tmp_path) -> None:
    code, _, err = run_cli(*args(emu, tmp_path / "missing.yaml"), "--yes")
    assert code == 2 and "cannot read calibration file" in err
    broken = tmp_path / "broken.yaml"
    broken.write_text(lab_file(tmp_path).read_text().replace("version: 1", "version: 7"))
    code, _, err = run_cli(*args(emu, broken), "--yes")
    assert code == 2 and "'version'" in err


def test_tool_outside_the_safe_box(emu, tmp_path) -> None:
    calib = lab_file(tmp_path)
    x, y, _ = tool_base(emu)
    far = 0.3 if x < 0.3 else 0.15  # a box beside the tool, not around it
    box = f"{far - 0.04},{far + 0.04},{-0.04},{0.04}"
    points = f"{far - 0.03},-0.03;{far + 0.03},-0.03;{far},0.03"
    code, out, err = run_cli(*args(emu, calib), "--yes", "--box", box, "--points", points)
    assert code == 1 and "outside the safe box" in err and "move it over the table first" in err


def test_the_file_is_never_half_written(emu, tmp_path, monkeypatch) -> None:
    import os

    calib = lab_file(tmp_path)
    text = calib.read_text()

    def crash(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    code, out, err = run_cli(*args(emu, calib), "--yes", "--grid", "2x2")
    assert code == 1 and "No space left on device" in err
    assert calib.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lab.yaml"]
    monkeypatch.undo()
    json_calib = tmp_path / "lab.json"
    import json

    json_calib.write_text(json.dumps(yaml.safe_load(text)))
    assert run_cli(*args(emu, json_calib), "--yes", "--grid", "2x2")[0] == 0
    data = json.loads(json_calib.read_text())
    assert data["lab_notes"] == {"bench": 3, "camera": "overhead"} and data["arm_calibration"]["points_used"] == 4
    assert math.isfinite(load_table_frame(json_calib).plane_z_m)


def _static_1_misses(emu, calib) -> dict[str, tuple[float, float]]:
    """Run static_1 (setup A) with both controllers, the driver believing ``calib``; per controller the
    final distance (cm) from the ball by the emulator's ground truth: its scene's ball against the true
    tool position, read two ways (the scene's own, and the Kortex base-frame pose through the table
    placement this test configured)."""
    from neucf_hw.arm import open_arm
    from neucf_hw.experiments.runner import run_trial
    from neucf_hw.experiments.scenarios import load_builtin
    from neucf_hw.experiments.world import EmulatorWorld
    from neucf_hw.pb import neucf_scene_pb2 as pb

    scenario = load_builtin("static_1")
    world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
    world.arm.close()
    world.arm = open_arm(emu.url, calib=calib)  # the lab's file, not the emulator's own placement
    misses = {}
    try:
        for controller in ("neucf", "polynomial"):
            run_trial(world, scenario, scenario.setups[0], 1, controller)
            state = world.scene.GetState(pb.Empty(), timeout=5.0)
            (ball,) = state.beacons
            scene_miss = math.hypot(state.end_effector_x_cm - ball.x_cm, state.end_effector_y_cm - ball.y_cm)
            x, y = world.arm.pose()[:2]
            tool_w = np.linalg.solve(MISPLACED[:, :2], np.array([x, y]) - MISPLACED[:, 2])
            misses[controller] = (scene_miss, math.hypot(tool_w[0] - ball.x_cm, tool_w[1] - ball.y_cm))
    finally:
        world.close()
    return misses


@pytest.mark.slow
def test_static_1_reaches_the_ball_by_ground_truth_only_after_calibration(tmp_path) -> None:
    from neucf_hw.arm import TableFrame
    from neucf_hw.camera.calibration import calibrate_from_corners, save_calibration
    from neucf_hw.camera.sources import open_source

    emu = start(camera=CameraConfig(width=960, height=540, fps=15.0))  # the experiments' camera size
    try:
        with open_source(camera_url(emu)) as src:  # the camera calibration from the virtual camera's corners
            corners, size = src.table_corners_px, (src.width, src.height)
        calib = tmp_path / "lab.yaml"
        save_calibration(calibrate_from_corners(corners, TABLE, size, focal_px=700.0, camera_height_cm=100.0,
                                                table_to_base=TableFrame()), calib)
        before = _static_1_misses(emu, calib)
        code, out, err = run_cli(*args(emu, calib), "--yes")
        assert code == 0, err
        diff = placement_difference(load_table_frame(calib).matrix, MISPLACED, TABLE)
        after = _static_1_misses(emu, calib)
    finally:
        emu.stop()
    print(f"\n960x540: placement off by {diff['max_mm']:.2f} mm, {diff['rotation_deg']:+.3f} deg; static_1 final "
          f"distance from the ball by ground truth, before -> after: "
          + ", ".join(f"{c} {before[c][0]:.2f} -> {after[c][0]:.2f} cm" for c in before))
    assert diff["max_mm"] < 2.0 and abs(diff["rotation_deg"]) < 0.2
    for controller in before:
        assert before[controller][0] == pytest.approx(before[controller][1], abs=0.02)  # both ground truths agree
        assert after[controller][0] == pytest.approx(after[controller][1], abs=0.02)
        assert 2.5 < before[controller][0] < 4.5 and after[controller][0] < 0.5, (before, after)


def test_the_lab_workflow_calibrate_then_calibrate_arm_then_check(tmp_path, capsys) -> None:
    """README: neucf calibrate --auto, then calibrate-arm, then calibrate-arm --check (the real CLI)."""
    from neucf_hw.cli.main import main

    emu = start()
    try:
        calib = str(tmp_path / "lab.yaml")
        camera = f"emulator://127.0.0.1:{emu.scene_port}"
        arm = ["--arm", emu.url, "--camera", camera, "--calib", calib]
        assert main(["calibrate", "--source", camera, "--auto", "--out", calib]) == 0
        assert main(["calibrate-arm", *arm, "--yes"]) == 0
        text = open(calib).read()
        assert main(["calibrate-arm", *arm, "--check", "--yes"]) == 0
        assert open(calib).read() == text
    finally:
        emu.stop()
    out = capsys.readouterr().out
    assert "has no table_to_base yet: starting from the nominal placement" in out
    diff = placement_difference(load_table_frame(calib).matrix, MISPLACED, TABLE)
    print(f"\nauto corners, 1920x1080: placement off by {diff['max_mm']:.2f} mm, {diff['rotation_deg']:+.3f} deg")
    assert diff["max_mm"] < 2.0 and abs(diff["rotation_deg"]) < 0.2


def test_the_example_emulator_config_is_3_cm_and_4_degrees_off() -> None:
    from kortex_emulator.config import EmulatorConfig

    from calib_arm_rig import REPO

    cfg = EmulatorConfig.from_file(REPO / "examples" / "emulator_misplaced_table.yaml")
    assert cfg.marker.enabled and cfg.plane_z_m == 0.0
    belief = load_table_frame(REPO / "calib" / "example.yaml").matrix
    diff = placement_difference(np.array(cfg.table_to_base), belief, TABLE)
    assert diff["centre_mm"] == pytest.approx(30.0, abs=1e-6) and diff["rotation_deg"] == pytest.approx(4.0)
    assert np.allclose(cfg.table_to_base, MISPLACED, atol=1e-12)


def test_the_command_line_with_stdin_closed(emu, tmp_path) -> None:
    """The real entry point in its own process, stdin at end of file: one line, exit 2, nothing moved."""
    import os
    import subprocess
    import sys

    from calib_arm_rig import REPO

    calib = lab_file(tmp_path)
    pose = tool_base(emu)
    proc = subprocess.run([sys.executable, "-m", "neucf_hw.cli.main", "calibrate-arm", *args(emu, calib)],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == ["neucf calibrate-arm: no answer: stdin is closed; pass --yes to move the "
                                        "arm without asking"]
    assert "Move the arm? [y/N]" in proc.stdout and "Traceback" not in proc.stderr
    assert np.allclose(tool_base(emu), pose, atol=1e-6)


def test_a_point_out_of_reach_is_dropped_and_reported(emu, tmp_path) -> None:
    calib = lab_file(tmp_path)
    code, out, err = run_cli(*args(emu, calib), "--yes", "--box", "0.1,0.7,-0.25,0.25",
                             "--points", "0.2,-0.15;0.2,0.15;0.4,0.0;0.68,0.0")
    assert code == 0, err
    assert "dropped point 4: not reached" in out and "fit: 3 points" in out
    diff = placement_difference(load_table_frame(calib).matrix, MISPLACED, TABLE)
    assert diff["max_mm"] < 2.0 and abs(diff["rotation_deg"]) < 0.2


def test_camera_and_calib_come_from_neucf_yaml_as_for_every_command(tmp_path, monkeypatch, capsys) -> None:
    """README step 3: commands that take --camera and --calib read them from neucf.yaml."""
    from neucf_hw.cli.main import main as neucf

    monkeypatch.delenv("NEUCF_CONFIG", raising=False)
    monkeypatch.chdir(tmp_path)
    calib = lab_file(tmp_path)
    argv = ["calibrate-arm", "--arm", f"kortex://admin:admin@127.0.0.1:{free_port()}", "--speed-cm-s", "20"]
    assert neucf(argv) == 2
    assert capsys.readouterr().err.strip() == ("neucf calibrate-arm: give --camera SOURCE and --calib FILE (or camera "
                                               "and calib in neucf.yaml)")
    (tmp_path / "neucf.yaml").write_text(f"camera: file:///none.png\ncalib: {calib}\n")
    assert neucf(argv) == 2  # it got as far as the plan: the speed, checked before anything opens
    assert "calibration speed 20.0 cm/s must be in (0, 10]" in capsys.readouterr().err
