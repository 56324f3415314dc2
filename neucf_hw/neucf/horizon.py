"""The horizon of NeuCF's plans: the paper's time to reach p_j, or our fixed receding one.

The paper (and the 2015 text) defines T_j as "the time taken to reach the position p_j": each
plan is a finite-horizon plan whose time-to-go runs down as the hand moves. ``horizon_rule``:

- ``"plan"`` (the paper's): a plan starts with T = ``plan_steps`` plant steps to go, the same for
  every j (the SDN-LQG is scale invariant in distance, so one duration reaches every distance
  alike; a distance-proportional T makes short plans barely move under c = 1.5, MODEL.md). The
  gain applied, to every neuron's controller, is the finite-horizon solution's gain at that
  time-to-go, L_{N - tau}. A reach plan starts at movement onset, again when the selected target
  changes (a switch) or moves, and again (a corrective plan) if its time ran out before the target
  was reached. The braking plan
  of a stop runs down the same way from the moment braking begins.
- ``"receding"`` (ours, the earlier default): every step is the start of a new plan with the full
  horizon, so only L_0 is ever applied (a time-invariant law).

For a plain LQR the gains depend on the time-to-go only, so taking them from one long solution is
exact; with signal-dependent noise the backward pass also sees the estimator's covariance from the
forward pass, and the tail of one solution is the usual approximation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .policy import ControllerGains

HORIZON_RULES = ("plan", "receding")


def gains_at(gains: ControllerGains, steps_to_go: float) -> ControllerGains:
    """The first-step gain and cost-to-go of ``gains``' finite-horizon solution with
    ``steps_to_go`` plant steps left (clamped to 1 .. N)."""
    sol = gains.solution
    n = sol.L.shape[0]
    k = n - min(max(int(round(steps_to_go)), 1), n)
    if k == 0:
        return gains
    return ControllerGains(L0=sol.L[k], Sx0=sol.Sx[k], solution=sol)


@dataclass
class _Plan:
    start: float  # clock reading when it began, plant steps
    target: int | None = None  # the selected target it heads for
    place: tuple[float, float] | None = None  # where that target was then


@dataclass
class PlanClocks:
    """Time-to-go of the reach plan under way and of the braking plan, in plant steps.

    ``tick`` advances the clock by one field step (``steps_per_tick`` plant steps of model time)."""

    plan_steps: float
    brake_steps: float
    steps_per_tick: float
    release_cm: float
    now: float = 0.0
    _reach: _Plan | None = None
    _brake: _Plan | None = None

    def tick(self) -> None:
        self.now += self.steps_per_tick

    def reach_to_go(self, moving: bool, target: int | None, place: tuple[float, float] | None) -> float:
        """Plant steps left in the reach plan. It runs while a movement is under way; before
        that a plan would begin now, with the whole duration. A new plan begins when the
        selected target changes or moves, and when the plan's time is up (a corrective plan)."""
        if not moving:
            self._reach = None
            return self.plan_steps
        plan = self._reach
        if plan is not None and plan.target is None and target is not None:
            plan.target, plan.place = target, place  # the first target selected in this plan
        if plan is None or self._replan(plan, target, place):
            plan = self._reach = _Plan(self.now, target, place)
        return self.plan_steps - (self.now - plan.start)

    def _replan(self, plan: _Plan, target: int | None, place: tuple[float, float] | None) -> bool:
        if self.now - plan.start >= self.plan_steps:
            return True
        if target is None or plan.target is None:
            return False
        if target != plan.target:
            return True
        return place is not None and plan.place is not None and math.dist(place, plan.place) > self.release_cm

    def brake_to_go(self, braking: bool) -> float:
        """Plant steps left in the braking plan; it begins at the first braking step."""
        if not braking:
            self._brake = None
            return self.brake_steps
        if self._brake is None or self.now - self._brake.start >= self.brake_steps:
            self._brake = _Plan(self.now)  # braking begins, or a further braking plan
        return self.brake_steps - (self.now - self._brake.start)
