"""The lab path feeds the view too: a LabWorld (real time; the emulator stands in for the lab,
its virtual camera as the camera) run with the live world and observer publishes the real
camera's frames, the steps and the record; the page gets no scene editing there."""
from __future__ import annotations

import base64
import threading

import cv2
import numpy as np
import pytest
from starlette.testclient import TestClient

from kortex_emulator.config import CameraConfig
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.camera.cli import calibrate
from neucf_hw.experiments.runner import record_of, run_trial
from neucf_hw.experiments.scenarios import load_builtin
from neucf_hw.experiments.world import LabWorld
from neucf_hw.pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg
from neucf_hw.view.frames import frame_data_url
from neucf_hw.view.hub import Hub
from neucf_hw.view.live_world import LiveWorld
from neucf_hw.view.observer import FRAME, RunObserver
from neucf_hw.view.server import ViewControls, ViewSettings, create_app
from neucf_hw.view.ticks import TickBuilder


def _lab_world(emu, tmp_path):
    import grpc
    import yaml

    target = f"127.0.0.1:{emu.scene_port}"
    calib = tmp_path / "lab.yaml"
    calibrate(source=f"emulator://{target}", auto=True, out=calib)
    data = yaml.safe_load(calib.read_text())
    data["table_to_base"] = emu.core.table.to_mapping()
    calib.write_text(yaml.safe_dump(data))
    scene = pbg.SceneStub(grpc.insecure_channel(target))

    def operator(event):  # the person at the table
        if event.action == "place":
            scene.PlaceBeacon(pb.PlaceBeaconRequest(kind=pb.TARGET, x_cm=event.position_cm[0],
                                                    y_cm=event.position_cm[1], id=event.id))

    return LabWorld(emu.url, f"emulator://{target}?mode=stream", str(calib), prompt=lambda *_: None,
                    ask=lambda: scene.ClearBeacons(pb.Empty()), on_event=operator)


@pytest.mark.slow
def test_lab_run_publishes_camera_frames_steps_and_records(tmp_path):
    cfg = loopback_config(lockstep=False, camera=CameraConfig(width=960, height=540, fps=15.0))
    hub = Hub()
    observer = RunObserver(hub, trials_total=1)
    observer.status("running")
    reader = hub.reader()
    builder, ticks, frames, done = TickBuilder(reader), [], [], threading.Event()

    def watch():
        while not done.wait(0.05):
            ticks.append(builder.tick())
            frame = reader.changed(FRAME)
            if frame is not None and len(frames) < 3:
                frames.append(frame_data_url(*frame))

    with Emulator(cfg) as emu:
        world = _lab_world(emu, tmp_path)
        watcher = threading.Thread(target=watch)
        watcher.start()
        try:
            sc = load_builtin("static_1")
            live = LiveWorld(world, hub)  # no pace: the lab is real time
            result = run_trial(live, sc, sc.setup("A"), 1, "polynomial", duration_s=4.0, observer=observer)
            observer.run_recorded(record_of(result, "x.csv"))
        finally:
            done.set()
            watcher.join()
            world.close()
    ticks.append(builder.tick())  # the rest, once the watcher has stopped
    states = [t["state"] for t in ticks if "state" in t]
    assert len(states) > 20 and {"moving", "reached"} <= {s["phase"] for s in states}
    assert max(s["pos"][1] for s in states) > 30.0
    assert sum(len(t.get("path", {}).get("x", [])) for t in ticks) == len(result.trajectory.t)
    assert any(t.get("records") for t in ticks)
    assert frames, "no camera frame reached the view"
    jpeg = base64.b64decode(frames[0]["src"].split(",", 1)[1])
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[1] == 640  # the 960 px camera frame, scaled for the page

    app = create_app(hub, ViewControls(table_size_cm=(52.0, 47.0)), ViewSettings(port=0))
    r = TestClient(app).post("/api/scene/place", headers={"content-type": "application/json"},
                             json={"kind": "target", "x_cm": 10, "y_cm": 10})
    assert r.status_code == 404 and "needs the emulator" in r.json()["error"]
