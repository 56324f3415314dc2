"""`neucf bringup`: passes against an emulator (dry run); fails with clear reasons against a closed port,
wrong credentials, an arm in fault and a stopped emulator. Only 127.0.0.1 is contacted."""
from __future__ import annotations

import argparse
import io
import json
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from free_ports import free_port
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.arm.kortex_arm import UDP_FALLBACK_LOG
from neucf_hw.cli.bringup import add_arguments, run_bringup

REPO = Path(__file__).resolve().parents[2]
ALL_CHECKS = ["url", "calibration", "tcp", "session", "udp", "product", "arm_state", "servoing", "limits", "home",
              "square", "stop", "gripper", "camera", "beacons", "arm_camera"]


def run_json(*args, **kwargs) -> tuple[int, dict[str, dict]]:
    buf = io.StringIO()
    code = run_bringup(*args, as_json=True, out=buf, **kwargs)
    results = json.loads(buf.getvalue())
    assert [r["name"] for r in results] == ALL_CHECKS
    return code, {r["name"]: r for r in results}


@pytest.fixture
def emulator():
    emu = Emulator(loopback_config(lockstep=False, scene_port=None)).start()
    yield emu
    emu.stop()


README_DRY_RUN = "neucf bringup --dry-run"  # run as the README shows it; test_readme_commands leaves it to this test


def test_dry_run_passes_everything() -> None:
    """The README's dry run, as shown (text output), passes every check with the expected figures."""
    proc = subprocess.run([sys.executable, "-m", "neucf_hw.cli.main", *README_DRY_RUN.split()[1:]],
                          cwd=REPO, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0 and lines[-1] == f"OK: {len(ALL_CHECKS)} passed, 0 failed, 0 skipped", proc.stdout
    checks = {line.split()[1]: line for line in lines[:-1]}
    assert list(checks) == ALL_CHECKS and all(line.startswith("PASS  ") for line in checks.values()), proc.stdout
    assert "Gen3-lite" in checks["product"]
    corner_mm, peak = map(float, re.search(r"corner errors <= ([\d.]+) mm, peak speed ([\d.]+) cm/s",
                                           checks["square"]).groups())
    assert corner_mm < 2.0 and peak <= 3.3
    assert float(re.search(r"below 0\.1 cm/s in ([\d.]+) s", checks["stop"]).group(1)) < 1.0
    assert re.search(r"open \(0\.0\d\d\) in [\d.]+ s and back to (1\.000|0\.99\d) in", checks["gripper"])
    assert "960x540" in checks["camera"]  # the dry run's virtual camera
    found = re.findall(r"(\w+) at \(([\d.]+), ([\d.]+)\) cm", checks["beacons"])
    assert [kind for kind, _, _ in found] == ["TARGET"]
    assert abs(float(found[0][1]) - 27.0) < 1.0 and abs(float(found[0][2]) - 35.0) < 1.0
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]


def test_text_output_one_line_per_check_and_nonzero_exit() -> None:
    buf = io.StringIO()
    code = run_bringup(f"kortex://admin:admin@127.0.0.1:{free_port()}?udp_port=0", out=buf)
    lines = buf.getvalue().splitlines()
    assert code == 1
    assert [line.split()[1] for line in lines[:-1]] == ALL_CHECKS
    assert lines[2].startswith("FAIL  tcp") and "Connection refused" in lines[2]
    assert lines[3].startswith("SKIP  session") and "needs tcp" in lines[3]
    assert lines[-1].startswith("FAILED: 1 passed, 1 failed")


def test_wrong_host_free_port() -> None:
    code, r = run_json(f"kortex://admin:admin@127.0.0.1:{free_port()}")
    assert code == 1
    assert r["url"]["status"] == "pass"
    assert r["tcp"]["status"] == "fail" and "cannot connect to 127.0.0.1" in r["tcp"]["detail"]
    assert all(r[k]["status"] == "skip" for k in ALL_CHECKS[3:])


def test_stopped_emulator() -> None:
    emu = Emulator(loopback_config(lockstep=False, scene_port=None)).start()
    url = emu.url
    emu.stop()
    code, r = run_json(url)
    assert code == 1 and r["tcp"]["status"] == "fail"
    assert "refused" in r["tcp"]["detail"].lower()


def test_wrong_credentials(emulator) -> None:
    code, r = run_json(emulator.url.replace("admin:admin", "admin:nope"))
    assert code == 1
    assert r["tcp"]["status"] == "pass"
    assert r["session"]["status"] == "fail"
    assert "INVALID_PASSWORD" in r["session"]["detail"] and "password" in r["session"]["detail"]
    assert r["product"]["status"] == "skip" and "needs session" in r["product"]["detail"]


def test_arm_in_fault(emulator) -> None:
    with emulator.core.lock:
        emulator.core.arm.estop()
    code, r = run_json(emulator.url)
    assert code == 1
    assert [k for k, v in r.items() if v["status"] == "pass"] == ["url", "tcp", "session", "udp", "product",
                                                                   "servoing", "limits"]
    assert r["arm_state"]["status"] == "fail" and "in fault" in r["arm_state"]["detail"]
    assert "clear" in r["arm_state"]["detail"]
    assert r["home"]["status"] == "skip" and "arm_state" in r["home"]["detail"]
    assert emulator.core.arm.in_fault  # bring-up reports a fault, it does not clear it


def test_bad_url_and_missing_calibration(tmp_path) -> None:
    code, r = run_json("kortex://admin:admin@127.0.0.1?colour=red")
    assert code == 2 and r["url"]["status"] == "fail" and "unknown option 'colour'" in r["url"]["detail"]
    code, r = run_json(f"kortex://admin:admin@127.0.0.1:{free_port()}", calib=str(tmp_path / "none.yaml"))
    assert code == 2
    assert r["calibration"]["status"] == "fail" and "cannot read" in r["calibration"]["detail"]


@pytest.mark.parametrize("camera, calib, wrong", [
    ("bogus://x", None, "url"),  # a camera URL of the wrong form
    (None, "none.yaml", "calibration"),  # a calibration file that does not read
])
def test_wrong_input_moves_nothing(emulator, tmp_path, camera, calib, wrong) -> None:
    """Bad lab input is bad input (exit 2): the arm is not moved, not even Home or the gripper."""
    arm, gripper = emulator.core.arm, emulator.core.gripper
    before = arm.joint_positions_deg().copy(), gripper.state().position
    code, r = run_json(emulator.url, camera=camera, calib=calib and str(tmp_path / calib))
    assert code == 2 and r[wrong]["status"] == "fail", r[wrong]
    for name in ("home", "square", "stop", "gripper", "arm_camera"):
        assert r[name]["status"] == "skip", (name, r[name])
    assert "not moved" in r["gripper"]["detail"] or "needs" in r["gripper"]["detail"]
    assert (arm.joint_positions_deg() == before[0]).all() and gripper.state().position == before[1]


def test_bringup_without_an_arm_is_a_usage_error_on_stderr(capsys) -> None:
    from neucf_hw.cli.main import main

    assert main(["bringup", "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "give --arm URL (or --dry-run)" in err and len(err.strip().splitlines()) == 1


def test_real_arm_without_calibration_skips_table_motions(emulator) -> None:
    """Not a dry run and no --calib: Home runs, motions in the table frame are skipped with the reason."""
    code, r = run_json(emulator.url)
    assert code == 0, {k: v["detail"] for k, v in r.items() if v["status"] == "fail"}
    assert r["home"]["status"] == "pass"
    assert r["square"]["status"] == "skip" and "--calib" in r["square"]["detail"]
    assert r["camera"]["status"] == "skip"


def test_subcommand_arguments() -> None:
    parser = argparse.ArgumentParser(prog="neucf")
    add_arguments(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bringup", "--arm", "kortex://127.0.0.1", "--camera", "file:///x.png", "--calib",
                              "c.yaml", "--json"])
    assert (args.arm, args.camera, args.calib, args.json, args.dry_run) == ("kortex://127.0.0.1", "file:///x.png",
                                                                            "c.yaml", True, False)
    assert callable(args.func)
    assert parser.parse_args(["bringup", "--dry-run"]).dry_run


def test_arm_camera_check_finds_a_misplaced_table(tmp_path) -> None:
    """The checklist's calibrate-arm --check, on an emulator whose table is 3 cm / 4 deg from the file's."""
    import shutil

    from kortex_emulator.config import MarkerConfig
    from neucf_hw.cli.bringup import Bringup, CheckFailed

    from calib_arm_rig import MISPLACED

    calib = tmp_path / "lab.yaml"
    shutil.copy(REPO / "calib" / "example.yaml", calib)
    emu = Emulator(loopback_config(lockstep=False, table_to_base=MISPLACED.tolist(),
                                   marker=MarkerConfig(enabled=True))).start()
    try:
        b = Bringup(emu.url, f"emulator://127.0.0.1:{emu.scene_port}", str(calib))
        b.check_url()
        b.check_calibration()
        b.check_session()
        with pytest.raises(CheckFailed, match=r"camera vs arm at 3 points: errors \[.*run neucf calibrate-arm"):
            b.check_arm_camera()
        assert all(1.5 < e < 4.5 for e in b.data["errors_cm"]), b.data
        b.close()
    finally:
        emu.stop()


def test_missing_camera_file_is_a_plain_failure(tmp_path) -> None:
    """A camera source that cannot be opened fails the camera check with the source's own message."""
    code, r = run_json(f"kortex://admin:admin@127.0.0.1:{free_port()}", camera=f"file://{tmp_path}/none.png")
    assert code == 1 and r["camera"]["status"] == "fail"
    assert r["camera"]["detail"].startswith("no such file or directory") and "none.png" in r["camera"]["detail"]


def test_udp_port_without_a_session_names_the_kortex_error(emulator, caplog) -> None:
    """The UDP check's failure carries the driver's reason, with its Kortex codes (JSON has no
    stderr), and the driver's own warning of it is not said again beside the checklist."""
    url = re.sub(r"udp_port=\d+", f"udp_port={free_port()}", emulator.url)
    with caplog.at_level(logging.WARNING):
        code, r = run_json(url)
    assert code == 1 and r["session"]["status"] == "pass" and r["udp"]["status"] == "fail"
    detail = r["udp"]["detail"]
    assert "ERROR_PROTOCOL_CLIENT" in detail and "falls back to TCP" in detail, detail
    assert not [rec for rec in caplog.records if "no UDP session" in rec.getMessage()]
    assert UDP_FALLBACK_LOG.level == logging.NOTSET  # the driver warns again outside the checklist
