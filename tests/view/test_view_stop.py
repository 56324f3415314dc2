"""The stop path: Stop through the driver until the driver reports rest (lockstep emulator), and
Ctrl-C on a running ``neucf run --view`` ending it at once with the arm at rest."""
from __future__ import annotations

import json
import math
import time
import urllib.request

import pytest

from kortex_emulator.config import CameraConfig
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.experiments.stopping import REST_SPEED_CM_S, stop_at_rest
from neucf_hw.experiments.world import EmulatorWorld
from neucf_hw.scene import SceneClient
from view_rig import NeucfProcess


@pytest.fixture(scope="module")
def world():
    with Emulator(loopback_config(camera=CameraConfig(width=320, height=180, fps=15.0))) as emu:
        w = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}")
        try:
            yield w
        finally:
            w.close()


def test_stop_at_rest_halts_a_streaming_arm(world):
    arm = world.arm
    start = arm.position_cm()
    for _ in range(20):  # 0.5 s at 6 cm/s
        arm.set_velocity(0.0, 6.0)
        world.wait(0.025)
    assert arm.feedback().speed_cm_s > 3.0
    report = stop_at_rest(world)
    assert report.at_rest and report.speed_cm_s <= REST_SPEED_CM_S and report.drift_cm < 0.05
    assert report.position_cm[1] > start[1] + 1.0
    with SceneClient(world.scene_target) as scene:
        before = scene.state().tool_cm
        after = scene.advance(0.5).tool_cm
    assert math.dist(before, after) < 0.02
    assert math.dist(after, report.position_cm) < 0.05


def _state(url):
    with urllib.request.urlopen(url + "api/state", timeout=5) as r:
        return json.load(r)["tick"]


def test_ctrl_c_stops_a_running_arm_and_ends_at_once(tmp_path):
    proc = NeucfProcess(["run", "--view", "--view-port", "0", "--setups", "A", "--no-progress",
                         "--out", str(tmp_path / "out")], cwd=tmp_path)
    try:
        url = proc.wait_for(r"view: (http://127\.0\.0\.1:\d+/)").group(1)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            state = _state(url).get("state") or {}
            if state.get("phase") == "moving" and state.get("speed", 0) > 2:
                break
            time.sleep(0.1)
        else:
            pytest.fail("the run never moved")
    finally:
        code = proc.interrupt()  # one Ctrl-C: no page asked for the stop, so it does not linger
    assert code == 130, "\n".join(proc.stderr)
    assert any("stopped: the arm is at rest" in line for line in proc.stderr), proc.stderr
    assert not any("Traceback" in line for line in proc.stderr), proc.stderr
