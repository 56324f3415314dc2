"""LiveWorld: pacing a lockstep clock to wall time, camera frames to the hub, tolerant scripted edits."""
from __future__ import annotations

import time

import grpc
import numpy as np
import pytest

from neucf_hw.camera.sources import Frame
from neucf_hw.experiments.scenarios import BeaconEvent
from neucf_hw.view.hub import Hub
from neucf_hw.view.live_world import LiveWorld
from neucf_hw.view.observer import FRAME


class FakeWorld:
    def __init__(self):
        self.t = 0.0
        self.arm = "the arm"
        self.last_frame = None
        self.applied = []
        self.error = None

    def now(self):
        return self.t

    def wait(self, seconds):
        self.t += seconds  # lockstep: instant

    def beacons(self):
        return ["b"]

    def apply(self, event):
        if self.error is not None:
            raise self.error
        self.applied.append(event)


class RpcError(grpc.RpcError):
    def __init__(self, code):
        self._code = code

    def code(self):
        return self._code


def _wall(world, n, dt=0.025):
    t0 = time.monotonic()
    for _ in range(n):
        world.wait(dt)
    return time.monotonic() - t0


def test_pace_holds_emulated_time_to_wall_time():
    inner = FakeWorld()
    assert _wall(LiveWorld(inner, Hub(), pace=1.0), 20) >= 0.45  # 0.5 s emulated, at most MAX_LAG early
    assert inner.t == pytest.approx(0.5)
    assert _wall(LiveWorld(FakeWorld(), Hub(), pace=4.0), 40) >= 0.2
    assert LiveWorld(FakeWorld(), Hub(), pace=0).pace is None  # 0: as fast as it goes
    with pytest.raises(ValueError, match="pace"):
        LiveWorld(FakeWorld(), Hub(), pace=-1)


def test_everything_else_is_the_inner_worlds():
    inner = FakeWorld()
    live = LiveWorld(inner, Hub())
    assert live.arm == "the arm" and live.now() == 0.0
    live.start_joints = {"x": 1}  # the runner may keep things on the world it is given
    assert live.start_joints == {"x": 1}


def test_new_camera_frames_are_published_once():
    hub, inner = Hub(), FakeWorld()
    live = LiveWorld(inner, hub)
    reader = hub.reader()
    live.beacons()
    assert reader.changed(FRAME) is None  # no frame yet
    inner.last_frame = frame = Frame(np.zeros((2, 3, 3), np.uint8), 0.5, 1)
    assert live.beacons() == ["b"]
    assert reader.changed(FRAME) == (frame, ["b"])
    live.beacons()
    assert reader.changed(FRAME) is None  # the same frame is not published again


def test_a_borrowed_frame_is_published_as_a_copy():
    """A lockstep frame is a view of the emulator's shared memory, valid until the emulator writes
    that slot again; the hub's readers keep frames longer, so they get pixels of their own."""
    hub, inner = Hub(), FakeWorld()
    live, reader = LiveWorld(inner, hub), hub.reader()
    slot = np.full((2, 3, 3), 7, np.uint8)
    inner.last_frame = Frame(slot, 0.5, 4, lease=lambda: True)
    live.beacons()
    published, _states = reader.changed(FRAME)
    slot[:] = 9  # the emulator renders a later frame into the slot
    assert published.lease is None and published.index == 4 and (published.image == 7).all()


def test_scripted_edits_of_beacons_the_viewer_removed_are_skipped(caplog):
    inner = FakeWorld()
    live = LiveWorld(inner, Hub())
    inner.error = RpcError(grpc.StatusCode.NOT_FOUND)
    live.apply(BeaconEvent(3.0, "remove", 2))
    live.apply(BeaconEvent(3.0, "move", 2, position_cm=(10.0, 20.0)))
    assert "no longer on the table" in caplog.text
    with pytest.raises(grpc.RpcError):  # a place that fails is a real error
        live.apply(BeaconEvent(0.0, "place", 2))
    inner.error = RpcError(grpc.StatusCode.INVALID_ARGUMENT)
    with pytest.raises(grpc.RpcError):
        live.apply(BeaconEvent(3.0, "move", 2, position_cm=(99.0, 20.0)))


def test_pace_without_the_view_holds_the_run_to_wall_time(tmp_path, capsys):
    """`neucf run --pace P` without --view (README, Watching live) runs at P emulated s per wall s,
    in one world, with the numbers of the unpaced run (lockstep)."""
    import json

    from neucf_hw.cli.main import main as neucf

    runs = {}
    for name, pace in (("paced", ["--pace", "8"]), ("fast", [])):
        code = neucf(["run", "--setups", "A", "--plots", "none", "--no-progress", "--out", str(tmp_path / name), *pace])
        assert code == 0, capsys.readouterr().err
        runs[name] = json.loads((tmp_path / name / "results.json").read_text())
    for rec in runs["paced"]:
        assert rec["wall_s"] >= 0.9 * rec["duration_s"] / 8, rec  # at most MAX_LAG early
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in runs["paced"]] == \
        [{k: v for k, v in r.items() if k not in drop} for r in runs["fast"]]
