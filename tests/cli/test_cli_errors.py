"""Bad input and interruptions on the command line (issue 10): one clear line on stderr, the right
exit code, no traceback, no password in any message, nothing lost or half-written."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from free_ports import free_port
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.cli.main import main as neucf

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def emulator():
    emu = Emulator(loopback_config(lockstep=True)).start()
    yield emu
    emu.stop()


@pytest.fixture(scope="module")
def lab_calib(tmp_path_factory, emulator):
    import yaml

    from neucf_hw.camera.cli import calibrate

    calib = tmp_path_factory.mktemp("calib") / "lab.yaml"
    calibrate(source=f"emulator://127.0.0.1:{emulator.scene_port}", auto=True, out=calib)
    data = yaml.safe_load(calib.read_text())
    data["table_to_base"] = emulator.core.table.to_mapping()
    calib.write_text(yaml.safe_dump(data))
    return calib


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = neucf(list(argv))
    out, err = capsys.readouterr()
    print(f"| `neucf {' '.join(argv)}` | {err.strip().splitlines()[-1] if err.strip() else ''} | {code} |",
          file=sys.__stdout__)
    return code, out, err


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert lines, "no message"
    return lines[-1]


def test_wrong_password_is_one_line_and_never_echoed(capsys, emulator, lab_calib, tmp_path) -> None:
    url = f"kortex://admin:n0tright@127.0.0.1:{emulator.port}?udp_port=0"
    code, _, err = run_cli(capsys, "run", "--arm", url, "--camera", f"emulator://127.0.0.1:{emulator.scene_port}",
                           "--calib", str(lab_calib), "--out", str(tmp_path / "o"), "--no-progress")
    assert code == 1 and "INVALID_PASSWORD" in one_line(err) and "n0tright" not in err


def test_closed_port(capsys, emulator, lab_calib, tmp_path) -> None:
    url = f"kortex://admin:admin@127.0.0.1:{free_port()}?udp_port=0&retries=0&connection_timeout_ms=500"
    code, _, err = run_cli(capsys, "experiments", "--arm", url, "--camera",
                           f"emulator://127.0.0.1:{emulator.scene_port}", "--calib", str(lab_calib),
                           "--out", str(tmp_path / "o"), "--no-progress")
    assert code == 1 and "refused" in one_line(err).lower()


def test_bad_calibration_file(capsys, emulator, tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("affine: [1, 2\n")
    code, _, err = run_cli(capsys, "run", "--arm", f"kortex://admin:admin@127.0.0.1:{emulator.port}", "--camera",
                           f"emulator://127.0.0.1:{emulator.scene_port}", "--calib", str(bad),
                           "--out", str(tmp_path / "o"), "--no-progress")
    assert code == 2 and "bad.yaml" in one_line(err)


def test_other_scheme_fails_at_the_url_check(capsys, tmp_path) -> None:
    code, _, err = run_cli(capsys, "run", "--arm", "http://admin:s3cret@127.0.0.1", "--camera", "file:///x",
                           "--calib", "nope.yaml", "--out", str(tmp_path / "o"))
    line = one_line(err)
    assert code == 2 and "unknown scheme 'http'" in line and "s3cret" not in err


@pytest.mark.parametrize("argv, expect", [
    (["run", "--repeats", "0"], "must be at least 1"),
    (["run", "--setups", "Z", "--no-progress"], "unknown setup(s) Z"),
    (["run", "--log-level", "LOUD", "--no-progress"], "LOUD"),
])
def test_bad_arguments_exit_2(capsys, tmp_path, argv, expect) -> None:
    with pytest.raises(SystemExit) as ex:  # argparse's own errors (usage line + message)
        if argv[1] == "--repeats":
            neucf(argv + ["--out", str(tmp_path / "o")])
            raise AssertionError("accepted --repeats 0")
        raise SystemExit(neucf(argv + ["--out", str(tmp_path / "o")]))
    err = capsys.readouterr().err
    print(f"| `neucf {' '.join(argv)}` | {err.strip().splitlines()[-1]} | {ex.value.code} |", file=sys.__stdout__)
    assert ex.value.code == 2 and expect in err and "Traceback" not in err


def test_file_as_out_parent_and_a_folder_with_another_set(capsys, tmp_path) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    code, _, err = run_cli(capsys, "run", "--out", str(f / "sub"), "--no-progress")
    assert code == 2 and "is a file" in one_line(err)
    used = tmp_path / "used"
    (used / "trajectories").mkdir(parents=True)
    (used / "results.json").write_text("[]")
    code, _, err = run_cli(capsys, "run", "--out", str(used), "--no-progress")
    assert code == 2 and "--force" in one_line(err)
    assert (used / "results.json").read_text() == "[]"  # nothing touched


def test_bare_neucf_prints_help_and_writes_nothing(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert neucf([]) == 2
    assert "usage: neucf" in capsys.readouterr().out
    assert not (tmp_path / "neucf_out").exists()


def test_log_level_after_the_sub_command_and_arm_url_from_the_environment(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("NEUCF_ARM_URL", f"kortex://admin:hidden@127.0.0.1:{free_port()}?retries=0")
    code, _, err = run_cli(capsys, "run", "--log-level", "ERROR", "--camera", "file:///nonexistent",
                           "--calib", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o"))
    assert code == 2 and "missing.yaml" in one_line(err) and "hidden" not in err  # the lab path was taken


def test_camera_errors_go_to_stderr(capsys, tmp_path) -> None:
    code, out, err = run_cli(capsys, "detect", "--image", str(tmp_path / "no.png"), "--calib",
                             str(tmp_path / "no.yaml"), "--json")
    assert code in (1, 2) and out == "" and one_line(err).startswith("neucf:")


def test_closed_stdin_on_the_lab_path(emulator, lab_calib, tmp_path) -> None:
    url = f"kortex://admin:admin@127.0.0.1:{emulator.port}"
    proc = subprocess.run([sys.executable, "-m", "neucf_hw.cli.main", "run", "--arm", url, "--camera",
                           f"emulator://127.0.0.1:{emulator.scene_port}", "--calib", str(lab_calib),
                           "--out", str(tmp_path / "o"), "--no-progress"],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120, cwd=REPO)
    print(f"| lab path, stdin closed | {proc.stderr.strip().splitlines()[-1]} | {proc.returncode} |")
    assert proc.returncode == 2 and "standard input is closed" in proc.stderr and "Traceback" not in proc.stderr
    assert "Next: static_1/A r1 neucf. Clear the table of beacons, then press Enter" in proc.stderr  # on its own line
    assert not (tmp_path / "o").exists()  # no run was kept: no folder with a start-up log is left behind


def start_experiments(out: Path, repeats: int) -> subprocess.Popen:
    """`neucf experiments` on static_1/A in a process of its own (to be sent a Ctrl-C)."""
    return subprocess.Popen([sys.executable, "-m", "neucf_hw.cli.main", "experiments", "--scenario", "static_1",
                             "--setups", "A", "--repeats", str(repeats), "--out", str(out), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def test_ctrl_c_keeps_completed_runs(tmp_path) -> None:
    out = tmp_path / "set"
    proc = start_experiments(out, repeats=3)
    results = out / "results.json"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and len(json.loads(results.read_text())) >= 1:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    print(f"| Ctrl-C during `neucf experiments` | {err.strip().splitlines()[-1]} | {proc.returncode} |")
    assert proc.returncode == 130 and "Traceback" not in err and "completed runs are kept" in err
    kept = json.loads(results.read_text())
    assert 1 <= len(kept) < 6 and all(r["path_length_cm"] > 0 for r in kept)
    assert (out / "tables.md").is_file() and all((out / r["trajectory"]).is_file() for r in kept)
    assert (out / "neucf.log").is_file()


# A Ctrl-C that lands in a weakref callback, where Python cannot raise: without the CLI's hook Python
# printed "Exception ignored ... Traceback" there and the command ran on as if nothing had happened.
def test_a_ctrl_c_that_lands_where_python_cannot_raise_still_interrupts_quietly(signal_in_a_callback) -> None:
    code, out, err, seconds = signal_in_a_callback(
        "from neucf_hw.cli.errors import guarded\n"
        "def command():\n    run_into_the_callback()\n    print('not interrupted')\n    return 0\n"
        "sys.exit(guarded(command))\n", signal.SIGINT)
    assert code == 130 and out == "" and err.strip() == "neucf: interrupted", (out, err)
    assert seconds < 3.0  # the callback's sleep ends at the signal; the command does not run on


@pytest.mark.parametrize("extra, expect", [
    ((), "also give --camera"),
    (("--camera", "v4l2:///dev/video0?fourcc=MJ", "--calib", "{calib}"), "bad value 'MJ' for option 'fourcc'"),
    (("--camera", "rtsp://cam/stream", "--calib", "{calib}"), "unknown frame source"),
    (("--camera", "v4l2:///dev/video0", "--calib", "{missing}"), "cannot read calibration file"),
])
def test_bad_lab_arguments_are_refused_before_anything_is_made(capsys, tmp_path, monkeypatch, lab_calib,
                                                              extra, expect) -> None:
    monkeypatch.chdir(tmp_path)
    args = [a.format(calib=lab_calib, missing=tmp_path / "none.yaml") for a in extra]
    code, _, err = run_cli(capsys, "run", "--arm", f"kortex://admin:admin@127.0.0.1:{free_port()}", *args)
    assert code == 2 and expect in one_line(err)
    assert "trial/s" not in err  # refused before the progress bar started
    assert list(tmp_path.iterdir()) == []  # no ./neucf_out, no run folder


def test_a_failed_start_leaves_no_empty_run_folder_and_the_users_files_alone(capsys, emulator, lab_calib,
                                                                           tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    url = f"kortex://admin:admin@127.0.0.1:{free_port()}?udp_port=0&retries=0&connection_timeout_ms=500"
    lab = ("--arm", url, "--camera", f"emulator://127.0.0.1:{emulator.scene_port}", "--calib", str(lab_calib),
           "--no-progress")
    code, _, err = run_cli(capsys, "run", *lab)
    assert code == 1 and "refused" in one_line(err).lower()
    assert not (tmp_path / "neucf_out").exists()
    code, _, err = run_cli(capsys, "experiments", *lab, "--out", str(tmp_path / "new" / "set"))
    assert code == 1 and not (tmp_path / "new").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    code, _, err = run_cli(capsys, "run", *lab, "--out", str(mine))
    assert code == 1 and [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert (mine / "notes.txt").read_text() == "keep me"


def test_sweep_refuses_a_bad_cluster_address_at_once_and_makes_no_folder(capsys, tmp_path, monkeypatch) -> None:
    pytest.importorskip("ray")
    monkeypatch.chdir(tmp_path)
    grid = REPO / "examples" / "sweep_small.yaml"
    code, _, err = run_cli(capsys, "sweep", str(grid), "--address", "http://head:1", "--no-progress")
    assert code == 2 and "expected 'auto', HEAD:6379 or ray://HEAD:10001" in one_line(err)
    t0 = time.monotonic()
    code, _, err = run_cli(capsys, "sweep", str(grid), "--address", f"ray://127.0.0.1:{free_port()}",
                           "--out", str(tmp_path / "sw"), "--no-progress")
    assert code == 1 and "nothing answers at the Ray address" in one_line(err)
    assert time.monotonic() - t0 < 60  # not Ray's own minutes of retries
    assert list(tmp_path.iterdir()) == []



def test_a_cluster_that_fails_with_its_own_traceback_is_still_one_line(capsys, tmp_path, monkeypatch) -> None:
    """Ray's client passes on its server's traceback in the error's text; seen with a head whose
    client server did not start in time."""
    ray = pytest.importorskip("ray")
    from neucf_hw.experiments import sweep_ray

    remote = ("Initialization failure from server:\nTraceback (most recent call last):\n  File \"proxier.py\", "
              "line 757, in Datapath\n    raise RuntimeError(\nRuntimeError: Starting Ray client server failed. "
              "See ray_client_server_23000.err for detailed logs.\n")

    def failing_init(**_kwargs):
        raise ConnectionError(remote)

    monkeypatch.setattr(sweep_ray, "check_reachable", lambda address: None)
    monkeypatch.setattr(ray, "init", failing_init)
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "sweep", str(REPO / "examples" / "sweep_small.yaml"), "--address",
                           "ray://127.0.0.1:10001", "--out", str(tmp_path / "sw"), "--no-progress")
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert one_line(err) == ("neucf: could not join the Ray cluster at ray://127.0.0.1:10001: Initialization failure "
                             "from server: RuntimeError: Starting Ray client server failed. See "
                             "ray_client_server_23000.err for detailed logs.")
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_whose_workers_cannot_start_says_why_and_leaves_no_folder(capsys, tmp_path, monkeypatch) -> None:
    """As on a node without neucf-hw (seen with a head started from a Python that has only Ray)."""
    pytest.importorskip("ray")
    import contextlib

    from neucf_hw.experiments import sweep_ray

    def workers_fail(*_args, **_kwargs):
        raise RuntimeError(sweep_ray.start_failure("ModuleNotFoundError: No module named 'neucf_hw'"))

    monkeypatch.setattr(sweep_ray, "ray_session", lambda address, workers: contextlib.nullcontext(1))
    monkeypatch.setattr(sweep_ray, "run_on_ray", workers_fail)
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "sweep", str(REPO / "examples" / "sweep_small.yaml"), "--address",
                           "127.0.0.1:6379", "--out", str(tmp_path / "sw"), "--no-progress")
    assert code == 1
    assert one_line(err) == ("neucf: a Ray worker could not start: ModuleNotFoundError: No module named 'neucf_hw' "
                             '(every node needs neucf-hw installed: pip install "neucf-hw[sweep]", the same version '
                             "as here)")
    assert list(tmp_path.iterdir()) == []  # no empty sweep.json and tables.md

@pytest.mark.parametrize("argv, expect", [
    (["run", "--pace", "-1"], "argument --pace: must be a finite number >= 0, got -1"),
    (["run", "--pace", "nan"], "argument --pace: must be a finite number >= 0, got nan"),
    (["run", "--view", "--view-port", "99999"], "argument --view-port: port 99999 is not in 0..65535"),
    (["view", "--view-port", "x"], "argument --view-port: 'x' is not a port number"),
    (["camera", "serve", "--source", "file:///x.png", "--calib", "c.yaml", "--port", "99999"],
     "argument --port: port 99999 is not in 0..65535"),
    (["scene", "list", "--scene", "abc"], "argument --scene: 'abc' is not HOST:PORT (a port 1..65535)"),
    (["scene", "place", "target", "10", "10", "--id", "-1"], "argument --id: beacon id -1 is not in 0..4294967295"),
    (["scene", "remove", "4294967296"], "argument id: beacon id 4294967296 is not in 0..4294967295"),
])
def test_bad_numbers_are_refused_as_the_arguments_are_read(capsys, tmp_path, monkeypatch, argv, expect) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as ex:
        neucf(argv)
    err = capsys.readouterr().err
    assert ex.value.code == 2 and expect in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_pace_with_several_jobs_is_refused(capsys, tmp_path) -> None:
    code, _, err = run_cli(capsys, "run", "--pace", "1", "--jobs", "2", "--out", str(tmp_path / "o"))
    assert code == 2 and "with a real arm or --pace, trials run one at a time" in one_line(err)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option, expect", [
    (("--speed-cm-s", "100"), "calibration speed 100.0 cm/s must be in (0, 10]"),
    (("--speed-cm-s", "nan"), "calibration speed nan cm/s must be in (0, 10]"),
    (("--plane-z-m", "inf"), "--plane-z-m inf must be a finite height"),
    (("--frames", "0"), "frames per point must be at least 1"),
])
def test_calibrate_arm_refuses_a_bad_plan_before_any_device_opens(capsys, lab_calib, option, expect) -> None:
    """Nothing answers at the camera's or the arm's address: the plan's numbers are refused first."""
    code, _, err = run_cli(capsys, "calibrate-arm", "--arm", f"kortex://admin:admin@127.0.0.1:{free_port()}",
                           "--camera", f"emulator://127.0.0.1:{free_port()}", "--calib", str(lab_calib),
                           *option, "--yes")
    assert code == 2 and expect in one_line(err)


@pytest.mark.parametrize("argv, code, expect", [  # an image file is input (2), as a calibration file is
    (["detect", "--image", "{tmp}/missing.png", "--calib", "calib/example.yaml"], 2,
     "no such image file: {tmp}/missing.png"),
    (["calibrate", "--image", "calib/example.yaml", "--auto", "--out", "{tmp}/c.yaml"], 2,
     "cannot read image calib/example.yaml (not an image file OpenCV can decode)"),
    (["calibrate", "--source", "v4l2:///dev/null", "--auto", "--out", "{tmp}/c.yaml"], 1,  # OpenCV warns on its own
     "cannot open camera /dev/null with V4L2 (busy, or no permission?)"),
])
def test_a_frame_that_cannot_be_read_is_one_line_on_the_real_stderr(tmp_path, argv, code, expect) -> None:
    """In a process of its own: OpenCV's own warnings go to file descriptor 2, which capsys does not see."""
    words = [w.format(tmp=tmp_path) for w in argv]
    done = subprocess.run([sys.executable, "-m", "neucf_hw.cli.main", *words], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == code and done.stdout == ""
    assert done.stderr.strip().splitlines() == [f"neucf: {expect.format(tmp=tmp_path)}"]
    assert not (tmp_path / "c.yaml").exists()


@pytest.mark.parametrize("argv", [["run", "--no-progress"], ["sweep", str(REPO / "examples" / "sweep_small.yaml")]])
def test_an_output_folder_that_cannot_be_made_is_bad_input(capsys, argv) -> None:
    if argv[0] == "sweep":
        pytest.importorskip("ray")
    code, _, err = run_cli(capsys, *argv, "--out", "/proc/neucf-out")  # procfs takes no new folders, not even root's
    assert code == 2 and one_line(err) == "neucf: cannot make output folder /proc/neucf-out: No such file or directory"


def test_ctrl_c_before_any_run_completes_says_so(tmp_path) -> None:
    out = tmp_path / "set"
    proc = start_experiments(out, repeats=1)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not (out / "trajectories").is_dir():
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)  # a run takes over a second from here: none has completed
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == "neucf: interrupted: no run had completed", err
    assert not (out / "results.json").exists()


def test_a_missing_scenario_file_is_bad_input(capsys, tmp_path) -> None:
    code, _, err = run_cli(capsys, "run", "--scenario", str(tmp_path / "mine.yaml"), "--out", str(tmp_path / "o"),
                           "--no-progress")
    assert code == 2 and one_line(err) == f"neucf: cannot read scenario file {tmp_path / 'mine.yaml'}: " \
                                          f"No such file or directory"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("scenario, message", [(",", "names no scenario"),
                                               ("static_1,static_1", "scenario static_1 is given twice")])
def test_a_plan_that_cannot_be_kept_is_refused_and_the_old_set_stays(capsys, tmp_path, scenario, message) -> None:
    out = tmp_path / "set"
    (out / "trajectories").mkdir(parents=True)
    (out / "results.json").write_text("[1]")
    code, _, err = run_cli(capsys, "run", "--scenario", scenario, "--out", str(out), "--force", "--no-progress")
    assert code == 2 and message in one_line(err)
    assert (out / "results.json").read_text() == "[1]"


def test_force_keeps_the_old_set_when_the_new_set_fails_before_its_first_run(capsys, tmp_path, monkeypatch) -> None:
    import neucf_hw.experiments.parallel as parallel

    out = tmp_path / "set"
    (out / "trajectories").mkdir(parents=True)
    (out / "results.json").write_text("[1]")
    (out / "trajectories" / "old.csv").write_text("t_s\n")

    def fail(*args, **kwargs):
        raise ConnectionError("the emulator went away")

    monkeypatch.setattr(parallel, "run_parallel", fail)
    code, _, err = run_cli(capsys, "run", "--out", str(out), "--force", "--no-progress")
    assert code == 1 and "the emulator went away" in one_line(err)
    assert (out / "results.json").read_text() == "[1]" and (out / "trajectories" / "old.csv").read_text() == "t_s\n"
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "trajectories"]
