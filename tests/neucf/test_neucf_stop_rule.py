"""How a stop signal halts the hand (params.stop_rule): the reference code's gate (freeze) or our
braking controller (brake), on the position path the paper uses."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from neucf_hw.beacons import BeaconState
from neucf_hw.neucf import Phase

from neucf_sim import CONTROL_DT, FAST, dist, run, speeds, stop_beacon, target

T_STOP = 3.0
GOAL = (27.0, 35.0)


def _stop_trial(rule: str):
    tr = run(lambda t: [target(1, *GOAL)] + ([stop_beacon()] if t >= T_STOP else []), duration=12.0,
             params=replace(FAST, stop_rule=rule), arm="track")
    i = int(round(T_STOP / CONTROL_DT))
    travel = np.subtract(GOAL, tr.pos[0])
    travel /= np.linalg.norm(travel)
    return tr, i, dist(tr.pos[-1], tr.pos[i]), tr.vel[i:] @ travel


def test_freeze_halts_at_the_plan_and_brake_runs_on() -> None:
    frozen, i, d_freeze, along_f = _stop_trial("freeze")
    braked, _, d_brake, along_b = _stop_trial("brake")
    v_cue = speeds(frozen.vel)[i]
    print(f"speed at cue {v_cue:.2f} cm/s; after the cue: freeze {d_freeze:.2f} cm, brake {d_brake:.2f} cm")
    assert v_cue > 4.0  # really mid-reach
    # the pause's latency (a few 25 ms field steps) and the arm's own deceleration from the zero command
    assert d_freeze < 0.1 * v_cue + 0.2
    assert d_brake > 2.0 * d_freeze  # the model plant's muscle lag runs on
    for tr, along in ((frozen, along_f), (braked, along_b)):
        assert along.min() > -0.05  # never back
        assert tr.phase[-1] is Phase.STOPPED and speeds(tr.vel)[-1] < 0.2
        assert dist(tr.pos[-1], GOAL) > 5.0


def test_a_switch_pause_brakes_unless_asked_to_freeze() -> None:
    """switch_1's unknown new target engages the independent pause; it does not freeze the plan by
    default (the paper's switches are its smoothest runs), only with freeze_on_switch_pause."""
    def scene(t: float) -> list[BeaconState]:
        return [target(1, *GOAL)] if t < 2.5 else [target(2, 12.0, 30.0)]

    def slowest_after_switch(**kw) -> float:
        tr = run(scene, duration=20.0, params=replace(FAST, **kw), arm="track")
        k = int(round(2.5 / CONTROL_DT))
        arrive = k + int(np.argmax([dist(p, (12.0, 30.0)) < 1.0 for p in tr.pos[k:]]))
        assert tr.phase[-1] is Phase.REACHED and tr.target_id[-1] == 2
        return float(speeds(tr.vel)[k:arrive].min())

    braking, frozen = slowest_after_switch(), slowest_after_switch(freeze_on_switch_pause=True)
    print(f"slowest speed between the switch and arrival: brake {braking:.2f}, freeze {frozen:.2f} cm/s")
    assert frozen < 0.2 < braking
