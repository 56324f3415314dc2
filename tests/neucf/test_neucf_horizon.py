"""The paper's horizon (time to reach p_j, horizon.py) against our receding one."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from neucf_hw.neucf import NeuCFParams, Phase
from neucf_hw.neucf.horizon import PlanClocks, gains_at
from neucf_hw.neucf.plant import PlantParams
from neucf_hw.neucf.policy import reach_gains

from neucf_sim import FAST, dist, run, speeds, target


@pytest.fixture(scope="module")
def gains():
    return reach_gains(PlantParams(horizon=40, effort=1e-5))


def test_gains_at_takes_the_solution_at_its_time_to_go(gains) -> None:
    sol = gains.solution
    assert gains_at(gains, 40) is gains  # a whole plan ahead: the receding gain
    assert np.array_equal(gains_at(gains, 35).L0, sol.L[5])
    assert np.array_equal(gains_at(gains, 35).Sx0, sol.Sx[5])
    assert np.array_equal(gains_at(gains, 0.2).L0, sol.L[39])  # clamped to the last step
    assert gains_at(gains, 500) is gains  # clamped to the whole horizon


def test_a_plan_pushes_toward_its_goal_less_as_its_time_runs_out() -> None:
    """A command needs several steps (activation -> force -> velocity -> position) to move the hand,
    so the goal's gain falls to zero at the plan's end; signal-dependent noise makes every stage
    more cautious than the noise-free plan (why a plan that ends short is followed by a new one)."""
    quiet = reach_gains(PlantParams(horizon=40, effort=1e-5, motor_noise=0.0))
    noisy = reach_gains(PlantParams(horizon=40, effort=1e-5))
    for g in (quiet, noisy):
        k = [abs(gains_at(g, tau).L_goal[0, 0]) for tau in (40, 20, 2)]
        assert k[0] > k[1] > k[2] and k[2] < 1e-3 * k[0]
    for tau in (40, 30, 20, 10):
        assert abs(gains_at(noisy, tau).L_goal[0, 0]) < abs(gains_at(quiet, tau).L_goal[0, 0])


def test_reach_plan_runs_down_and_restarts() -> None:
    c = PlanClocks(plan_steps=10.0, brake_steps=4.0, steps_per_tick=0.5, release_cm=2.0)
    assert c.reach_to_go(False, 1, (0.0, 0.0)) == 10.0  # no movement: a plan would begin now
    assert c.reach_to_go(True, None, None) == 10.0  # onset, before a target is selected
    c.tick()
    assert c.reach_to_go(True, 1, (0.0, 0.0)) == 9.5  # the first selected target joins the plan
    c.tick()
    assert c.reach_to_go(True, 1, (1.0, 1.0)) == 9.0  # moved less than release_cm: same plan
    c.tick()
    assert c.reach_to_go(True, 1, (3.0, 0.0)) == 10.0  # the target moved: a new plan
    c.tick()
    assert c.reach_to_go(True, 2, (3.0, 0.0)) == 10.0  # another target selected: a new plan
    for _ in range(20):
        c.tick()
    assert c.reach_to_go(True, 2, (3.0, 0.0)) == 10.0  # time ran out: a corrective plan
    assert c.reach_to_go(False, 2, (3.0, 0.0)) == 10.0


def test_brake_plan_begins_with_braking() -> None:
    c = PlanClocks(plan_steps=10.0, brake_steps=4.0, steps_per_tick=1.0, release_cm=2.0)
    assert c.brake_to_go(False) == 4.0
    assert c.brake_to_go(True) == 4.0
    c.tick()
    assert c.brake_to_go(True) == 3.0
    c.tick()
    assert c.brake_to_go(False) == 4.0  # reaching again: the next braking starts afresh
    assert c.brake_to_go(True) == 4.0


def _onset_to_reached(params: NeuCFParams) -> tuple[float, object]:
    tr = run(lambda t: [target(1, 27.0, 35.0)], duration=16.0, params=params)
    onset = next(t for t, ph in zip(tr.t, tr.phase) if ph is Phase.MOVING)
    done = next(t for t, ph in zip(tr.t, tr.phase) if ph is Phase.REACHED)
    return done - onset, tr


def test_the_paper_horizon_reaches_within_its_plan() -> None:
    plan = replace(FAST, horizon_rule="plan")
    t_plan, tr = _onset_to_reached(plan)
    t_receding, _ = _onset_to_reached(FAST)
    duration = plan.plant.horizon * plan.plant.dt * plan.plant_time_scale  # T in real seconds
    print(f"onset to reached: plan {t_plan:.2f} s (T = {duration:.2f} s), receding {t_receding:.2f} s; "
          f"peak {speeds(tr.vel).max():.2f} cm/s, end error {dist(tr.pos[-1], (27.0, 35.0)):.3f} cm")
    assert t_plan <= duration * 1.05  # the plan ends at its time to go
    assert t_plan < t_receding  # a receding horizon never runs out, so it arrives later
    assert dist(tr.pos[-1], (27.0, 35.0)) < 0.5
    assert speeds(tr.cmd).max() <= 25.0


def test_horizon_rule_is_validated() -> None:
    with pytest.raises(ValueError, match="horizon_rule"):
        NeuCFParams(horizon_rule="fixed").validate()
