"""Tick messages from the hub: only what changed, the whole path and field history even when
ticks are dropped, cue marks at their history column."""
from __future__ import annotations

import base64

import numpy as np

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.experiments.runner import Trajectory
from neucf_hw.experiments.scenarios import load_builtin
from neucf_hw.neucf import EndEffectorState, NeuCFController
from neucf_hw.view.hub import Hub
from neucf_hw.view.observer import RunObserver
from neucf_hw.view.ticks import TickBuilder


def _beacon():
    return BeaconState(1, BeaconKind.TARGET, Visibility.STATIONARY, (100.0, 100.0), (27.0, 35.0), 0.0)


def _steps(obs, ctrl, traj, n, t0=0.0):
    b = [_beacon()]
    for k in range(n):
        t = t0 + 0.025 * k
        pos = (26.0, 4.0 + 0.01 * k)
        out = ctrl.step(b, EndEffectorState(pos, (0.0, 0.4)), t)
        traj.add(t, pos, (0.0, 0.4), out.velocity_cm_s, out.phase.value, out.activity)
        obs.step(t, b, out, out.phase.value)


def test_ticks_carry_changes_path_history_and_events():
    hub = Hub()
    obs = RunObserver(hub, trials_total=2)
    obs.status("running")
    sc = load_builtin("static_1")
    ctrl, traj = NeuCFController(seed=1), Trajectory()
    builder = TickBuilder(hub.reader())
    obs.trial_started(sc, sc.setup("A"), 1, "neucf", ctrl, traj)
    _steps(obs, ctrl, traj, 10)
    first = builder.tick()
    assert first["run"]["state"] == "running" and first["run"]["trials_total"] == 2
    assert first["trial"]["scenario"] == "static_1" and first["trial"]["fields"] and not first["trial"]["probe"]
    assert first["state"]["beacons"][0] == {"id": 1, "kind": "target", "state": "stationary", "x": 27.0, "y": 35.0}
    assert len(first["fields"]["reach"]) == 181 and {"spatial", "outcome", "cost", "nu", "pause"} <= set(first["fields"])
    assert first["path"]["from"] == 0 and len(first["path"]["x"]) == 10
    hist = np.frombuffer(base64.b64decode(first["history"]["data"]), np.uint8).reshape(-1, 181)
    assert hist.shape == (10, 181)
    assert np.array_equal(hist[-1], np.clip(np.rint(traj.activity[-1] * 255), 0, 255).astype(np.uint8))
    assert [e[1] for e in first["events"]] == ["target_onset"] and first["events"][0][0] == 0

    _steps(obs, ctrl, traj, 50, t0=0.25)  # many steps, one tick: the path and history are complete
    second = builder.tick()
    assert "run" not in second and "trial" not in second
    assert second["path"]["from"] == 10 and len(second["path"]["x"]) == 50
    assert second["history"]["from"] == 10 and second["history"]["count"] == 50
    assert second["state"]["t"] == round(traj.t[-1], 3) and second["state"]["pos"] == [26.0, round(traj.y[-1], 2)]
    quiet = builder.tick()  # nothing new
    assert {"state", "path", "history", "events", "records"}.isdisjoint(quiet)

    obs.run_recorded({"scenario": "static_1", "controller": "neucf"})
    assert builder.tick()["records"] == [{"scenario": "static_1", "controller": "neucf"}]


def test_a_new_trial_restarts_the_cursors_and_probe_trials_are_marked():
    hub = Hub()
    obs = RunObserver(hub)
    sc = load_builtin("stop")
    builder = TickBuilder(hub.reader())
    ctrl, traj = NeuCFController(seed=1), Trajectory()
    obs.trial_started(sc, sc.setups[0], 1, "neucf", ctrl, traj)
    _steps(obs, ctrl, traj, 5)
    builder.tick()
    probe = type(sc.setups[0])(sc.setups[0].name, [], 36.0, sc.setups[0].expected)
    ctrl2, traj2 = NeuCFController(seed=2), Trajectory()
    obs.trial_started(sc, probe, 1, "neucf", ctrl2, traj2)
    _steps(obs, ctrl2, traj2, 3)
    msg = builder.tick()
    assert msg["trial"]["serial"] == 2 and msg["trial"]["probe"]
    assert msg["path"]["from"] == 0 and len(msg["path"]["x"]) == 3


def test_polynomial_trials_have_no_fields():
    from neucf_hw.baseline.cubic import PolynomialController

    hub = Hub()
    obs = RunObserver(hub)
    sc = load_builtin("static_1")
    ctrl, traj = PolynomialController(duration_s=4.0), Trajectory()
    builder = TickBuilder(hub.reader())
    obs.trial_started(sc, sc.setup("A"), 1, "polynomial", ctrl, traj)
    out = ctrl.step([_beacon()], EndEffectorState((26.0, 4.0), (0.0, 0.0)), 0.0)
    traj.add(0.0, (26.0, 4.0), (0.0, 0.0), out.velocity_cm_s, out.phase.value)
    obs.step(0.0, [_beacon()], out, out.phase.value)
    msg = builder.tick()
    assert msg["trial"]["fields"] is False and msg["fields"] == {}
    assert "history" not in msg and msg["state"]["target"] == [27.0, 35.0]
