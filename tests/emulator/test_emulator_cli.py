"""`kortex-emulator` as a process: serves, logs what it serves, stops cleanly on SIGTERM."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from neucf_hw.kortex.router import Router
from neucf_hw.kortex.session import SessionManager
from neucf_hw.kortex.transport import TcpTransport

REPO = Path(__file__).resolve().parents[2]


def _start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "kortex_emulator", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)


def test_serves_and_stops_on_sigterm():
    proc = _start("--port", "0", "--udp-port", "0", "--scene-port", "0", "--lockstep")
    try:
        port = None
        deadline = time.monotonic() + 30
        lines = []
        while time.monotonic() < deadline and port is None:
            line = proc.stdout.readline()
            lines.append(line)
            m = re.search(r"serving kortex://admin:admin@127\.0\.0\.1:(\d+)", line)
            if m:
                port = int(m.group(1))
        assert port, "".join(lines)
        router = Router(TcpTransport("127.0.0.1", port))
        session = SessionManager(router)
        assert session.create("admin", "admin") != 0
        session.close()
        router.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_bad_configuration_is_refused_with_a_message(tmp_path):
    cfg = tmp_path / "emu.yaml"
    cfg.write_text("speed_limit: 0.5\n")
    proc = _start("--config", str(cfg))
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "speed_limit 0.5" in out and "0.25" in out
    cfg.write_text("colour: blue\n")
    proc = _start("--config", str(cfg))
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "unknown setting" in out


def test_config_with_a_zero_size_zone_is_refused_in_one_line(tmp_path):
    cfg = tmp_path / "zones.yaml"
    cfg.write_text("protection_zones:\n  - name: flat\n    isEnabled: true\n    shape:\n"
                   "      shapeType: RECTANGULAR_PRISM\n      origin: {x: 0.4, y: 0.0, z: 0.1}\n"
                   "      dimensions: [0.1, 0.0, 0.1]\n")
    proc = _start("--config", str(cfg), "--port", "0", "--udp-port", "0", "--no-scene")
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2, out
    lines = [line for line in out.splitlines() if line.strip()]
    assert len(lines) == 1 and "protection_zones[0]" in lines[0] and "positive" in lines[0], out
    assert "Traceback" not in out


def test_the_example_lab_setup_loads():
    from kortex_emulator.config import EmulatorConfig
    from kortex_emulator.emulator import Emulator, loopback_config

    cfg = EmulatorConfig.from_file(REPO / "kortex_emulator" / "examples" / "lab_setup.yaml")
    emu = Emulator(loopback_config(scene_port=None, protection_zones=cfg.protection_zones, sequences=cfg.sequences,
                                   users=cfg.users))
    try:
        assert set(emu.core.arm.zone_guard.zones) == {1}  # the tray is stored disabled
        assert "operator" in emu.core.users
    finally:
        emu.core.stop()


def test_ctrl_c_after_a_streamed_motion_exits_without_noise():
    """The arm is frozen with the start-up objects (settle_gc); the motion generator it holds at
    the end kept Ruckig objects alive past interpreter exit, and nanobind printed them as leaks."""
    from neucf_hw.experiments.world import EmulatorWorld

    proc = _start("--port", "0", "--udp-port", "0", "--scene-port", "0", "--lockstep")
    try:
        lines, m = [], None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and m is None:
            lines.append(proc.stdout.readline())
            m = re.search(r"serving (kortex://\S+), scene gRPC on (\S+);", lines[-1])
        assert m, "".join(lines)
        world = EmulatorWorld(m.group(1), m.group(2), camera_fps=15.0)
        try:
            for i in range(40):  # the position path: a stream of tracked references (twists)
                world.arm.track(26.0 + 0.05 * i, 20.0, 2.0, 0.0)
                world.wait(0.025)
            world.arm.stop()
            world.wait(0.5)
        finally:
            world.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, out
        assert "leaked" not in out and "Traceback" not in out, out
    finally:
        if proc.poll() is None:
            proc.kill()


def test_an_empty_user_name_and_an_unknown_log_level_are_refused(tmp_path):
    for args, expect in ((("--user", ":secret"), "a user name in credentials is empty"),
                         (("--log-level", "LOUD"), "argument --log-level: invalid choice: 'LOUD'")):
        proc = _start("--port", "0", "--udp-port", "0", "--no-scene", *args)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 2 and expect in out and "Traceback" not in out, out
    cfg = tmp_path / "emu.yaml"
    cfg.write_text("credentials: {'': x}\n")
    proc = _start("--config", str(cfg), "--port", "0", "--udp-port", "0", "--no-scene")
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "a user name in credentials is empty" in out, out


def test_a_host_that_is_not_here_says_so_not_that_a_port_is_taken():
    proc = _start("--host", "nonexistent.invalid", "--port", "0", "--udp-port", "0", "--no-scene")
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "cannot bind tcp nonexistent.invalid:0" in out and "check --host" in out, out
    assert "pick free ports" not in out
