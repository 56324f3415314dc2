"""The real-time suite (issue 10): the lab path a real arm takes (driver, sockets, the camera read
on its own thread, a fixed-rate 40 Hz loop), against the emulator in real time standing in for the
lab, with a CPU hog running beside it. Every run ends within 1 cm of its target (stop: halted),
the tool stays below 12 cm/s at the fast pace (scaled with the pace), and no command points away
from the target while it holds a reached target. The five scenarios on the twist path and on the
position path, and six static_1 runs on the twist path, at the fast
pace, where the reversal was found (at the paper's pace a real-time run lasts
up to 36 s, and under the hog the emulator drops physics lag)."""
from __future__ import annotations

import math
from dataclasses import replace
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from kortex_emulator.config import CameraConfig
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.arm.driver import ArmDriver
from neucf_hw.camera.cli import calibrate
from neucf_hw.control import Pace
from neucf_hw.experiments.runner import record_of, run_trial
from neucf_hw.experiments.scenarios import load_builtin
from neucf_hw.experiments.world import LabWorld
from neucf_hw.neucf import NeuCFParams
from neucf_hw.neucf.governor import GovernorParams
from neucf_hw.pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg

pytestmark = pytest.mark.slow

FAST = NeuCFParams(plant_time_scale=8.0)  # the pace the reversal was found at (runs of about 10 s)


FAST_TWIST = replace(FAST, governor=GovernorParams.tuned())  # the twist path's default governor


def peak_limit(params: NeuCFParams, command: str = "twist") -> float:
    """12 cm/s at the fast pace, scaled with the plant's clock (the experiments' pace: 3.2 cm/s). On
    the position path the driver's tracker may add its designed catch-up on top of the plan's speed:
    track_gain_per_s x plan_tolerance_cm (the plan runs at most that far ahead of the hand)."""
    limit = 12.0 * FAST.plant_time_scale / params.plant_time_scale
    if command == "position":
        limit += ArmDriver.track_gain_per_s * params.plan_tolerance_cm
    return limit


@pytest.fixture(scope="module")
def cpu_hog():
    """One busy process beside the test (the host loaded as on a lab PC doing other work)."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    yield hog
    hog.kill()
    hog.wait()


@pytest.fixture(scope="module")
def lab(tmp_path_factory, cpu_hog):
    import grpc
    import yaml

    cfg = loopback_config(lockstep=False, camera=CameraConfig(width=960, height=540, fps=15.0))
    with Emulator(cfg) as emu:
        target = f"127.0.0.1:{emu.scene_port}"
        calib = tmp_path_factory.mktemp("lab") / "lab.yaml"
        calibrate(source=f"emulator://{target}", auto=True, out=calib)
        data = yaml.safe_load(calib.read_text())
        data["table_to_base"] = emu.core.table.to_mapping()
        calib.write_text(yaml.safe_dump(data))
        channel = grpc.insecure_channel(target)
        scene = pbg.SceneStub(channel)

        def operator(event):  # places and removes the balls when the runner says NOW
            if event.action == "place":
                kind = pb.TARGET if event.kind.value == "target" else pb.STOP
                scene.PlaceBeacon(pb.PlaceBeaconRequest(kind=kind, x_cm=event.position_cm[0],
                                                        y_cm=event.position_cm[1], id=event.id))
            elif event.action == "move":
                scene.MoveBeacon(pb.MoveBeaconRequest(id=event.id, x_cm=event.position_cm[0],
                                                      y_cm=event.position_cm[1]))
            elif event.action == "remove":
                scene.RemoveBeacon(pb.BeaconId(id=event.id))

        world = LabWorld(emu.url, f"emulator://{target}?mode=stream", str(calib), prompt=lambda m: None,
                         ask=lambda: scene.ClearBeacons(pb.Empty()), on_event=operator)
        try:
            yield world
        finally:
            world.close()
            channel.close()


def at_fast_pace(setup):
    """The setup with its switch cues 3 s after movement onset: the scenario files' 8 s from the
    start suit the paper's pace, and at the fast pace the reach would be over by then."""
    events = [replace(e, t=3.0, after_onset=True) if e.t > 0 and not e.half_way else e for e in setup.events]
    return replace(setup, events=events)


def reversal_after_reached(result) -> float:
    """The largest commanded speed away from the selected target (as the controller saw it, from
    the measured position it was given) after 'reached' (cm/s)."""
    tr = result.trajectory
    if "reached" not in tr.phase:
        return 0.0
    worst = 0.0
    rows = zip(tr.phase, tr.x, tr.y, tr.cmd_vx, tr.cmd_vy, tr.target_x, tr.target_y)
    for phase, x, y, cx, cy, gx, gy in rows:  # every row of a hold (a new scene may start a new reach)
        if phase != "reached" or math.isnan(gx):
            continue
        e = np.array((gx, gy)) - (x, y)
        n = float(np.hypot(*e))
        if n > 1e-6:
            worst = max(worst, -float(np.dot((cx, cy), e / n)))
    return worst


def check_run(result, params: NeuCFParams, command: str = "twist") -> dict:
    rec = record_of(result, "x.csv")
    print(f"{result.scenario}/{result.setup} ({command}): error {rec.get('error_norm_cm')}, stopped {rec['stopped']}, "
          f"peak {rec['peak_speed_cm_s']:.2f} cm/s, away after reached {reversal_after_reached(result):.3f} cm/s")
    assert rec["peak_speed_cm_s"] < peak_limit(params, command)
    away = reversal_after_reached(result)
    if away > 1e-6:  # rare under load: keep the run's trajectory to see where the command came from
        kept = Path(tempfile.mkdtemp(prefix="neucf-reversal-")) / f"{result.scenario}_{result.setup}_{command}.csv"
        result.trajectory.write_csv(kept)
        print(f"trajectory of the failing run: {kept}")
    assert away <= 1e-6
    return rec


# both command paths: the twist path and the position path (the paper's, the lab's default). The
# position path's switch_1 used to reach for the removed ball now and then: its last sighting,
# moved to the world's clock by each new frame's jittering delay, looked "seen again" once dropped,
# and the arm, coming over its place, then held it as hidden (world.CameraClock)
COMMANDS = ["twist", "position"]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("name", ["static_1", "static_2", "stop", "switch_1", "switch_2"])
def test_scenario_in_real_time_under_load(lab, name: str, command: str) -> None:
    sc = load_builtin(name)
    setup = at_fast_pace(sc.setups[0])
    # at the fast pace (where the reversal was found): at the paper's pace a real-time run lasts up to
    # 36 s and, under the hog, the emulator's physics drops lag, so long runs meet the limit. Both
    # command paths: the twist path with its governor, the position path (the paper's) without
    params = FAST_TWIST if command == "twist" else FAST
    result = run_trial(lab, sc, setup, 1, "neucf", seed=1, neucf_params=params, pace=Pace(command=command))
    rec = check_run(result, params, command)
    if setup.expected.stop:
        assert rec["stopped"]
        return
    if any(e.selected for e in setup.events):  # switch_2: whichever was chosen is removed
        assert rec["switched"], rec
    else:
        assert rec["reached_id"] == setup.expected.reach_id
    assert rec["error_norm_cm"] is not None and rec["error_norm_cm"] < 1.0


def test_six_static_1_runs_under_load_end_within_half_a_centimetre(lab) -> None:
    """Where the reversal was found: the twist path at the fast pace."""
    sc = load_builtin("static_1")
    errors = []
    for repeat in range(1, 7):
        result = run_trial(lab, sc, sc.setup("A"), repeat, "neucf", seed=repeat, neucf_params=FAST_TWIST,
                           pace=Pace(command="twist"))
        rec = check_run(result, FAST)
        errors.append(math.inf if rec["error_norm_cm"] is None else rec["error_norm_cm"])
    print("static_1 A, six real-time runs under load: errors", [f"{e:.3f}" for e in errors], "cm")
    assert max(errors) < 0.5
