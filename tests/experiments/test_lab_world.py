"""The real-lab path (`--arm URL --camera SOURCE --calib FILE`) in real time, with the emulator
standing in for the lab: its virtual camera as the camera, and a scripted operator placing balls."""
from __future__ import annotations

import math

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from kortex_emulator.config import CameraConfig
from neucf_hw.camera.cli import calibrate
from neucf_hw.experiments.runner import record_of, run_trial
from neucf_hw.experiments.scenarios import load_builtin
from neucf_hw.experiments.world import LabWorld
from neucf_hw.pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg


@pytest.mark.slow
def test_lab_world_runs_a_trial_in_real_time(tmp_path):
    import grpc
    import yaml

    cfg = loopback_config(lockstep=False, camera=CameraConfig(width=960, height=540, fps=15.0))
    with Emulator(cfg) as emu:
        target = f"127.0.0.1:{emu.scene_port}"
        calib = tmp_path / "lab.yaml"
        calibrate(source=f"emulator://{target}", auto=True, out=calib)
        data = yaml.safe_load(calib.read_text())
        data["table_to_base"] = emu.core.table.to_mapping()
        calib.write_text(yaml.safe_dump(data))
        scene = pbg.SceneStub(grpc.insecure_channel(target))
        prompts = []

        def operator(event):
            if event.action == "place":
                kind = pb.TARGET if event.kind.value == "target" else pb.STOP
                scene.PlaceBeacon(pb.PlaceBeaconRequest(kind=kind, x_cm=event.position_cm[0],
                                                        y_cm=event.position_cm[1], id=event.id))
            elif event.action == "remove":
                scene.RemoveBeacon(pb.BeaconId(id=event.id))

        world = LabWorld(emu.url, f"emulator://{target}?mode=stream", str(calib), prompt=prompts.append,
                         ask=lambda: scene.ClearBeacons(pb.Empty()), on_event=operator)
        try:
            sc = load_builtin("static_1")
            result = run_trial(world, sc, sc.setup("A"), 1, "polynomial", duration_s=4.0)
        finally:
            world.close()
    rec = record_of(result, "x.csv")
    assert "Next: static_1/A r1 polynomial. Clear the table of beacons, then press Enter" in prompts
    assert "NOW: place target at (27, 35) cm" in prompts
    assert rec["target_cm"] == [27.0, 35.0]
    assert math.hypot(*rec["error_cm"]) < 1.0
    assert rec["peak_speed_cm_s"] <= 25.0


def test_an_arm_that_never_moves_to_the_start_point_names_a_clock_that_does_not_run() -> None:
    """The lab path against an emulator started with --lockstep: nothing advances its clock, so the
    arm never moves; the error says why instead of only 'did not reach the start point'."""
    from neucf_hw.arm import ArmTimeoutError
    from neucf_hw.experiments.runner import go_to_start

    class StillArm:
        def position_cm(self):
            return (10.0, 10.0)

        def move_to(self, *args, **kwargs):
            pass

        def wait_motion(self, timeout_s):
            raise ArmTimeoutError("not yet")

    class World:
        arm = StillArm()

        def wait(self, seconds):
            pass

    with pytest.raises(RuntimeError, match="did not move toward the start point .* started with --lockstep"):
        go_to_start(World(), (26.0, 4.0), timeout_s=0.05)
