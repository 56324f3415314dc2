"""A third controller plugs in without touching the runner (issue 11): register it, run a trial."""
from __future__ import annotations

import math

from kortex_emulator.config import CameraConfig
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.beacons import BeaconKind
from neucf_hw.control import ControlOutput, Pace, Phase, make_controller, register_controller
from neucf_hw.experiments.runner import record_of, run_trial
from neucf_hw.experiments.scenarios import load_builtin
from neucf_hw.experiments.world import EmulatorWorld


class StraightLine:
    """Heads for the nearest target at 5 cm/s, slowing in the last 2 cm; reached within 0.3 cm."""

    def set_expected_outcome(self, beacon_id: int, value: float) -> None:
        pass

    def step(self, beacons, ee, t) -> ControlOutput:
        targets = [b for b in beacons if b.kind is BeaconKind.TARGET and b.present]
        if not targets:
            return ControlOutput((0.0, 0.0), ee.position_cm, Phase.WAITING, None, None)
        b = min(targets, key=lambda b: math.dist(b.table_cm, ee.position_cm))
        dx, dy = b.table_cm[0] - ee.position_cm[0], b.table_cm[1] - ee.position_cm[1]
        d = math.hypot(dx, dy)
        if d < 0.3:
            return ControlOutput((0.0, 0.0), ee.position_cm, Phase.REACHED, b.id, b.table_cm)
        v = min(5.0, 2.5 * d) / d
        return ControlOutput((dx * v, dy * v), ee.position_cm, Phase.MOVING, b.id, b.table_cm,
                             reference_velocity_cm_s=(dx * v, dy * v))


def test_a_registered_controller_runs_through_the_runner() -> None:
    register_controller("straight", lambda seed, pace, params: StraightLine())
    assert isinstance(make_controller("straight", 1, Pace()), StraightLine)
    cfg = loopback_config(camera=CameraConfig(width=960, height=540, fps=15.0))
    with Emulator(cfg) as emu:
        world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
        try:
            sc = load_builtin("static_1")
            result = run_trial(world, sc, sc.setup("A"), 1, "straight", pace=Pace(command="twist"))
        finally:
            world.close()
    rec = record_of(result, "x.csv")
    assert rec["controller"] == "straight" and rec["reached_id"] == 1
    assert rec["error_norm_cm"] < 0.5 and rec["peak_speed_cm_s"] <= 5.5
