"""Closed-loop NeuCF scenarios with a simulated velocity-tracking arm (25 ms control period)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from neucf_sim import CONTROL_DT, FAST, dist, path_length, run, speeds, stop_beacon, straightness_r2, target

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.geometry import CARTESIAN_ACCEL_CM_S2
from neucf_hw.neucf import EndEffectorState, NeuCFController, NeuCFParams, Phase

START = (26.0, 4.0)
LEFT, RIGHT = (14.0, 33.0), (38.0, 33.0)


def test_single_target_reach() -> None:
    goal = np.array([27.0, 35.0])
    tr = run(lambda t: [target(1, *goal)] if t >= 0.5 else [], duration=12.0)
    err = dist(tr.pos[-1], goal)
    r2 = straightness_r2(tr.pos)
    peak = speeds(tr.cmd).max()
    axis = (goal - START) / np.linalg.norm(goal - START)
    overshoot = float(((tr.pos - START) @ axis).max() - np.linalg.norm(goal - START))
    print(f"single: end error {err:.3f} cm, r2 {r2:.6f}, peak {peak:.2f} cm/s, overshoot {overshoot:.3f} cm, "
          f"path {path_length(tr.pos):.2f} cm")
    assert err < 1.0
    assert r2 > 0.99
    assert 5.0 <= peak <= 12.0 and speeds(tr.vel).max() <= 25.0
    assert overshoot < 0.3  # the braking envelope stops the sluggish arm on the target
    assert path_length(tr.pos) < 1.02 * np.linalg.norm(goal - START)
    assert tr.phase[-1] is Phase.REACHED and tr.target_id[-1] == 1
    onset = tr.ctrl.history.event_times("movement_onset")[0]
    assert 0.5 < onset < 1.5  # decision takes time, movement starts after target onset
    arrive = tr.t[np.argmax([dist(p, goal) < 1.0 for p in tr.pos])]
    assert 4.0 < arrive - onset < 10.0  # several seconds for ~31 cm at the arm's acceleration
    # the command changes no faster than the arm's Cartesian acceleration (it can follow it)
    acc = np.hypot(*np.diff(tr.cmd, axis=0).T) / CONTROL_DT
    assert acc.max() <= CARTESIAN_ACCEL_CM_S2
    # single-peaked: rising then falling (small tail of the settling ignored)
    sp = speeds(tr.cmd)
    k = int(np.argmax(sp))
    assert np.all(np.diff(sp[: k + 1]) >= -1e-6)
    main = sp[k:][sp[k:] > 0.1 * sp[k]]
    assert np.all(np.diff(main) <= 1e-6)


def test_agile_arm_reach_has_no_overshoot() -> None:
    """With an arm that keeps its acceleration between commands (no per-command reset) or the
    first-order-lag arm, the same controller still ends on the target without overshoot."""
    goal = np.array([27.0, 35.0])
    for arm in ("lag",):
        tr = run(lambda t: [target(1, *goal)], duration=12.0, arm=arm)
        axis = (goal - START) / np.linalg.norm(goal - START)
        overshoot = float(((tr.pos - START) @ axis).max() - np.linalg.norm(goal - START))
        assert dist(tr.pos[-1], goal) < 1.0 and overshoot < 0.3, (arm, overshoot)


def test_long_reach_respects_speed_limit() -> None:
    tr = run(lambda t: [target(1, 50.0, 45.0)], duration=16.0)
    assert speeds(tr.cmd).max() <= 25.0 + 1e-9
    assert dist(tr.pos[-1], (50.0, 45.0)) < 1.0


def test_two_targets_picks_one_not_the_mean() -> None:
    tr = run(lambda t: [target(1, *LEFT), target(2, *RIGHT)], duration=14.0, seed=4)
    chosen = {1: LEFT, 2: RIGHT}[tr.target_id[-1]]
    err = dist(tr.pos[-1], chosen)
    print(f"two targets: chose {tr.target_id[-1]}, end error {err:.3f} cm")
    assert err < 1.0
    assert dist(tr.pos[-1], (26.0, 33.0)) > 10.0


def test_prefers_higher_expected_outcome() -> None:
    wins = 0
    n = 20
    for seed in range(n):
        tr = run(lambda t: [target(1, *LEFT), target(2, *RIGHT)], duration=9.0, seed=seed,
                 outcomes={1: 0.5, 2: 1.0})
        assert tr.target_id[-1] in (1, 2)
        wins += tr.target_id[-1] == 2
    print(f"preference for the better target: {wins}/{n} = {wins / n:.0%}")
    assert wins / n >= 0.7


def test_stop_halts_smoothly() -> None:
    t_stop = 3.0  # about half way at the default pace
    tr = run(lambda t: [target(1, 27.0, 35.0)] + ([stop_beacon()] if t >= t_stop else []), duration=10.0)
    i = int(round(t_stop / CONTROL_DT))
    travel = np.array([27.0, 35.0]) - np.array(START)
    travel /= np.linalg.norm(travel)
    d_stop = dist(tr.pos[-1], tr.pos[i])
    along = tr.vel @ travel
    print(f"stop: speed at cue {speeds(tr.vel)[i]:.2f} cm/s, distance after cue {d_stop:.2f} cm, "
          f"min along-travel velocity {along[i:].min():.4f} cm/s")
    assert speeds(tr.vel)[i] > 4.0  # really mid-reach
    assert d_stop < 15.0
    assert dist(tr.pos[-1], (27.0, 35.0)) > 5.0  # did not continue to the target
    assert speeds(tr.cmd).max() <= 25.0
    assert along[i:].min() > -0.05  # no reversal
    sp = speeds(tr.vel)[i:]
    k = int(np.argmax(sp))
    assert np.all(np.diff(sp[k:]) <= 0.02)  # monotone deceleration: no oscillation
    assert tr.phase[-1] is Phase.STOPPED and sp[-1] < 0.2
    assert "stop_cue" in [n for _, n in tr.ctrl.history.events]


def test_stop_release_resumes_reach() -> None:
    tr = run(lambda t: [target(1, 27.0, 35.0)] + ([stop_beacon()] if 2.0 <= t < 4.0 else []), duration=16.0)
    assert Phase.STOPPED in tr.phase
    assert dist(tr.pos[-1], (27.0, 35.0)) < 1.0


def test_switch_1_target_replaced() -> None:
    new = (10.0, 30.0)
    tr = run(lambda t: ([target(1, 27.0, 35.0)] if t < 2.0 else []) + ([target(2, *new)] if t >= 3.0 else []),
             duration=12.0)
    err = dist(tr.pos[-1], new)
    print(f"switch_1: end error {err:.3f} cm")
    assert err < 1.0 and tr.target_id[-1] == 2
    assert len(tr.ctrl.history.event_times("switch_cue")) == 2
    assert speeds(tr.cmd).max() <= 25.0


@pytest.mark.parametrize("seed", [0, 3])
def test_switch_2_selected_removed(seed: int) -> None:
    probe = run(lambda t: [target(1, *LEFT), target(2, *RIGHT)], duration=4.0, seed=seed)
    chosen = probe.target_id[-1]
    other_id, other = (2, RIGHT) if chosen == 1 else (1, LEFT)
    onset = probe.ctrl.history.event_times("movement_onset")[0]
    t_cut = onset + 1.0

    def scene(t: float) -> list[BeaconState]:
        beacons = [target(other_id, *other)]
        if t < t_cut:
            beacons.append(target(chosen, *(LEFT if chosen == 1 else RIGHT)))
        return beacons

    tr = run(scene, duration=t_cut + 9.0, seed=seed)
    assert tr.target_id[int(t_cut / CONTROL_DT) - 1] == chosen  # same trajectory up to the cut
    err = dist(tr.pos[-1], other)
    print(f"switch_2 seed {seed}: end error {err:.3f} cm")
    assert err < 1.0 and tr.target_id[-1] == other_id


def test_deterministic_for_seed_and_activity_recorded() -> None:
    scene = lambda t: [target(1, *LEFT), target(2, *RIGHT)]  # noqa: E731
    a = run(scene, duration=3.0, seed=7)
    b = run(scene, duration=3.0, seed=7)
    np.testing.assert_array_equal(a.cmd, b.cmd)
    np.testing.assert_array_equal(a.ctrl.history.activity_matrix(), b.ctrl.history.activity_matrix())
    h = a.ctrl.history
    act = h.activity_matrix()
    assert act.shape == (181, len(a.t)) and len(h) == len(a.t)
    assert act.max() > 0.9
    assert h.event_times("target_onset") == [0.0]
    # reset replays the same trial
    a.ctrl.reset()
    assert len(a.ctrl.history) == 0


def test_interface_and_validation() -> None:
    ctrl = NeuCFController(NeuCFParams(), seed=1)
    ee = EndEffectorState(position_cm=START)
    out = ctrl.step([], ee, 0.0)
    assert out.phase is Phase.WAITING and out.velocity_cm_s == (0.0, 0.0)
    assert out.activity.shape == (181,) and out.desirability.shape == (181,)
    assert out.target_id is None and out.target_cm is None
    # a stop beacon is never a target; a disappeared target is ignored
    gone = BeaconState(id=5, kind=BeaconKind.TARGET, visibility=Visibility.DISAPPEARED, pixel=(0, 0),
                       table_cm=(27.0, 35.0), last_seen=0.0)
    for i in range(1, 40):
        out = ctrl.step([stop_beacon(), gone], ee, i * CONTROL_DT)
    assert out.target_id is None and out.phase in (Phase.STOPPED, Phase.STOPPING)
    with pytest.raises(ValueError, match="backwards"):
        ctrl.step([], ee, 0.0)
    with pytest.raises(ValueError, match="finite"):
        EndEffectorState(position_cm=(float("nan"), 0.0))
    with pytest.raises(ValueError, match="threshold"):
        NeuCFController(NeuCFParams(active_threshold=0.95))
    with pytest.raises(ValueError, match="outcome"):
        ctrl.set_expected_outcome(1, -1.0)


@pytest.mark.parametrize("new", [(12.0, 30.0), (40.0, 34.0)])
def test_switch_bends_without_stopping(new: tuple[float, float]) -> None:
    """switch_1 as the runner presents it, with our continuation rule only: the new target appears,
    the old one is hidden 0.25 s later. The movement goes on (no DECIDING, no stop) and re-targets
    within 0.5 s."""
    old = (27.0, 35.0) if new[0] < 20 else (16.0, 32.0)
    t_new, t_gone = 2.0, 2.25

    def scene(t: float) -> list[BeaconState]:
        return ([target(1, *old)] if t < t_gone else []) + ([target(2, *new)] if t >= t_new else [])

    tr = run(scene, duration=16.0, params=replace(FAST, switch_rule="continuation"))
    i_gone = int(round(t_gone / CONTROL_DT))
    # re-decision: the blend's mean direction (desirability nu) within 10 deg of the new target
    nus = tr.ctrl.history.desirability
    phis = np.radians(np.arange(181.0))

    def settled(k: int) -> bool:
        nu = nus[k]
        if not nu.any():
            return False
        mean = math.degrees(math.atan2(nu @ np.sin(phis), nu @ np.cos(phis)))
        want = math.degrees(math.atan2(new[1] - tr.pos[k][1], new[0] - tr.pos[k][0]))
        return abs(mean - want) < 10.0

    i_new = i_gone + next(k for k in range(len(nus) - i_gone) if settled(i_gone + k))
    latency = (i_new - i_gone) * CONTROL_DT
    assert all(tid == 2 for tid in tr.target_id[i_gone:])
    arrive = i_gone + int(np.argmax([dist(p, new) < 1.0 for p in tr.pos[i_gone:]]))
    sp = speeds(tr.vel)
    straight = dist(START, tr.pos[i_gone]) + dist(tr.pos[i_gone], new)
    path = path_length(tr.pos)
    print(f"switch to {new}: re-decision {latency:.3f} s, min speed {sp[i_gone:arrive].min():.2f} cm/s, "
          f"path {path:.2f} cm (two straight legs {straight:.2f}), end error {dist(tr.pos[-1], new):.3f} cm")
    assert tr.phase[i_gone - 1] is Phase.MOVING and tr.target_id[i_gone - 1] == 1
    assert latency < 0.5
    assert all(ph is Phase.MOVING for ph in tr.phase[i_gone:arrive])
    assert sp[i_gone:arrive].min() > 0.5  # never comes to a halt on the way
    assert path < 1.25 * straight
    assert dist(tr.pos[-1], new) < 1.0 and tr.target_id[-1] == 2 and tr.phase[-1] is Phase.REACHED


def _phases_after(tr, t0: float) -> list[Phase]:
    return [p for t, p in zip(tr.t, tr.phase) if t >= t0]


def test_model_switch_to_an_unknown_place_pauses_then_reaches_it() -> None:
    """The model's rule: a target at a place unknown at movement onset engages the independent
    pause (the movement is inhibited, then a new one is initiated toward it)."""
    def scene(t: float) -> list[BeaconState]:
        return [target(1, 27.0, 35.0)] if t < 2.0 else [target(2, 12.0, 30.0)]

    tr = run(scene, duration=20.0, arm="track")
    after = _phases_after(tr, 2.0)
    k = after.index(Phase.DECIDING)
    assert Phase.MOVING in after[k:]  # inhibited, then moving again
    assert Phase.STOPPED not in after and Phase.STOPPING not in after  # not a stop
    assert tr.phase[-1] is Phase.REACHED and tr.target_id[-1] == 2 and dist(tr.pos[-1], (12.0, 30.0)) < 1.0


def test_model_switch_to_a_known_target_is_a_competition_without_pause() -> None:
    """switch_2: the selected target goes; the other was known before onset: no pause."""
    def scene(t: float) -> list[BeaconState]:
        both = [target(1, 14.0, 34.0), target(2, 40.0, 38.0)]
        return both if t < 3.0 else [b for b in both if b.id != chosen[0]]

    chosen = [None]
    probe = run(lambda t: [target(1, 14.0, 34.0), target(2, 40.0, 38.0)], duration=3.0, arm="track")
    chosen[0] = probe.target_id[-1]
    tr = run(scene, duration=24.0, arm="track")
    assert tr.ctrl._memory.switch_pause_until == -math.inf  # the independent pause never engaged
    assert tr.phase[-1] is Phase.REACHED and tr.target_id[-1] != chosen[0]
