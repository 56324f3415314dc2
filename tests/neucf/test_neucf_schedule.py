"""NeuCF under a loaded host's scheduling (issue 10): late and bunched control steps, feedback
samples older than the last command, clock jumps. Whatever the schedule, after the selected
target is reached the command never points away from it and is never larger than on a clean run.

The arm is the emulated Gen3-lite's twist following as it now behaves (TwistArm: acceleration
kept between twists). Before the fix, a reach ended with a transient of the controller's internal
plant replayed as commands: -0.45 cm/s back off on a clean run, -5 cm/s and more under load."""
from __future__ import annotations

import math

import numpy as np
import pytest
from neucf_sim import CONTROL_DT, TwistArm, target, track_command

from neucf_hw.neucf import EndEffectorState, NeuCFController, NeuCFParams, Phase

GOAL = (27.0, 35.0)
START = (26.0, 4.0)


def _schedule(kind: str, rng: np.random.Generator):
    """Gaps (s) between control calls and whether the sample handed over is one period old."""
    while True:
        gap, stale = 0.025, False
        if kind in ("late", "all") and rng.random() < 0.15:
            gap = 0.025 * int(rng.integers(2, 9))  # a late call: 50-200 ms
        if kind in ("bunched", "all") and rng.random() < 0.15:
            gap = 0.002  # two calls back to back
        if kind in ("stale", "all") and rng.random() < 0.3:
            stale = True
        if kind in ("jump", "all") and rng.random() < 0.01:
            gap = 1.5  # the clock jumps (a suspended process, an NTP step of a wall clock)
        yield gap, stale


def closed_loop(kind: str, seed: int, duration: float = 16.0, tracking: bool = False):
    """Run a static reach; returns rows (t, measured position handed over, command, phase, target)
    per control call, and the arm. tracking: the position path (the driver's tracker closes its
    loop on the sample the controller was given, as the runner has it do)."""
    rng = np.random.default_rng(100 + seed)
    ctrl = NeuCFController(NeuCFParams(tracking=tracking, plant_time_scale=8.0), seed=seed)
    arm = TwistArm(START, reset_acceleration=False)
    t, cmd, rows = 0.0, (0.0, 0.0), []
    previous = arm.state()
    for gap, stale in _schedule(kind, rng):
        if t >= duration:
            break
        arm.advance(cmd, gap)
        t += gap
        sample = previous if stale else arm.state()
        previous = arm.state()
        out = ctrl.step([target(1, *GOAL)], sample, t)
        cmd = track_command(out, sample.position_cm) if tracking else out.velocity_cm_s
        rows.append((t, np.array(sample.position_cm), np.array(cmd), out.phase, out.target_cm))
    return rows, arm


def after_reached(rows):
    k = next((i for i, r in enumerate(rows) if r[3] is Phase.REACHED), None)
    return [] if k is None else rows[k:]


def away_from_target(rows) -> float:
    """The largest command component pointing away from the selected target once reached (cm/s),
    from the position the controller was given (a stale sample is all it knows)."""
    worst = 0.0
    for _t, pos, cmd, _phase, tgt in after_reached(rows):
        if tgt is None:
            continue
        e = np.asarray(tgt) - pos
        n = float(np.hypot(*e))
        if n > 1e-6:
            worst = max(worst, -float(cmd @ (e / n)))
    return worst


@pytest.mark.parametrize("tracking", [False, True], ids=["twist", "position"])
@pytest.mark.parametrize("kind", ["clean", "late", "bunched", "stale", "jump", "all"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_no_reversal_after_reached(kind: str, seed: int, tracking: bool) -> None:
    rows, arm = closed_loop(kind, seed, tracking=tracking)
    tail = after_reached(rows)
    assert tail, f"{kind}/{seed}: never reached"
    away = away_from_target(rows)
    clean_peak = max(float(np.hypot(*r[2])) for r in closed_loop("clean", seed, tracking=tracking)[0])
    peak_after = max(float(np.hypot(*r[2])) for r in tail)
    err = math.dist(arm.position, GOAL)
    print(f"{kind}/{seed}: away after reached {away:.3f} cm/s, peak after reached {peak_after:.3f} cm/s, "
          f"end error {err:.3f} cm")
    assert away <= 1e-9, f"{kind}/{seed}: commanded {away:.3f} cm/s away from the reached target"
    assert peak_after <= clean_peak
    assert err < 0.5


@pytest.mark.parametrize("kind", ["late", "bunched", "stale", "jump", "all"])
def test_loaded_schedule_commands_no_more_than_a_clean_run(kind: str) -> None:
    for seed in (1, 2, 3):
        clean = max(float(np.hypot(*r[2])) for r in closed_loop("clean", seed)[0])
        loaded = max(float(np.hypot(*r[2])) for r in closed_loop(kind, seed)[0])
        assert loaded <= clean * 1.05 + 0.05, (kind, seed, loaded, clean)


@pytest.mark.parametrize("tracking", [False, True])
def test_an_early_call_after_the_hand_passed_the_target_does_not_point_back(tracking: bool) -> None:
    """A call that comes before the next field step is due repeats the last command; just after
    'reached' that command is still ramping down toward the target, and if the hand has since
    passed over the target it points away from it (seen once in the real-time suite under load,
    0.03 cm/s). The repeated command is guarded from where the hand is now."""
    ctrl = NeuCFController(NeuCFParams(tracking=tracking, plant_time_scale=8.0), seed=1)
    arm, t = TwistArm(START), 0.0
    while (out := ctrl.step([target(1, *GOAL)], arm.state(), t)).phase is not Phase.REACHED:
        arm.advance(track_command(out, arm.position) if tracking else out.velocity_cm_s, CONTROL_DT)
        t += CONTROL_DT
        assert t < 20.0, "never reached"
    goal, last = np.asarray(GOAL), np.asarray(out.velocity_cm_s)
    assert float(np.hypot(*last)) > 0.01  # still ramping down: what an early call would repeat
    beyond = goal + 0.05 * last / float(np.hypot(*last))  # 0.5 mm past the target, along the command
    early = ctrl.step([target(1, *GOAL)], EndEffectorState(tuple(beyond)), t + 0.005)
    toward = (goal - beyond) / float(np.hypot(*(goal - beyond)))
    assert early.phase is Phase.REACHED
    assert float(np.asarray(early.velocity_cm_s) @ toward) >= -1e-9
    if tracking:  # the tracker holds where the hand is: it adds nothing to the guarded command
        assert early.reference_cm == pytest.approx(tuple(beyond))
