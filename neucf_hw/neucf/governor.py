"""Arm-feasibility governor: shapes the NeuCF velocity into one the arm can actually follow.

The internal NeuCF plant has no notion of the arm's acceleration limit. The emulated Gen3-lite
follows a twist stream that changes every 25 ms at only ~6 cm/s^2 (see MODEL.md), so a plan that
brakes harder than that overshoots. Two rules, both in real units (cm, s):

* braking envelope: toward the goal g at distance d, the speed component along (g - p) / d is at
  most sqrt(2 a_brake max(d - d_lag, 0)) with d_lag the distance covered during the arm's lag, so
  a constant deceleration of a_brake (< the arm's limit) always suffices to stop on the goal;
* rate limit: |v_cmd - v_prev| <= a_rate * period, so the arm tracks the command closely and the
  command, the internal plant and the arm stay consistent (the caller syncs the plant to v_cmd).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GovernorParams:
    """Off by default (MODEL.md, "Governor"): the emulated arm it was tuned to restarted every twist
    from zero acceleration (~6 cm/s^2 reachable at 40 Hz); the corrected arm follows the plan without
    it on both command paths. ``GovernorParams.tuned()`` is the old setting, kept for the ablation."""

    rate_accel_cm_s2: float = 0.0  # max change of the command per second (0 = off)
    brake_accel_cm_s2: float = 0.0  # deceleration the braking envelope assumes (0 = off)
    lag_s: float = 0.05  # arm lag behind the command the envelope allows for
    steer_first: bool = True  # rate budget to the change across the goal direction first
    steer_accel_cm_s2: float = 5.0  # the steering part may use up to this (>= rate: the arm's reserve)

    @classmethod
    def tuned(cls) -> "GovernorParams":
        """The setting tuned to the old emulated arm (3 cm/s^2 rate limit, 2.5 cm/s^2 envelope)."""
        return cls(rate_accel_cm_s2=3.0, brake_accel_cm_s2=2.5)

    def validate(self) -> None:
        if self.rate_accel_cm_s2 < 0 or self.brake_accel_cm_s2 < 0 or self.lag_s < 0:
            raise ValueError(f"GovernorParams must be >= 0, got {self}")


def braking_envelope(v: Array, position: Array, goal: Array, brake_accel: float, lag_s: float) -> Array:
    """v with its component toward the goal capped at sqrt(2 a (d - v lag)) (lateral part kept)."""
    if brake_accel <= 0:
        return v
    delta = goal - position
    d = float(np.hypot(*delta))
    if d < 1e-9:
        return v
    e = delta / d
    along = float(v @ e)
    if along <= 0:
        return v
    cap = math.sqrt(2.0 * brake_accel * max(d - along * lag_s, 0.0))
    return v if along <= cap else v - (along - cap) * e


def rate_limit(v: Array, v_prev: Array, rate_accel: float, period_s: float, toward: Array | None = None,
               steer_accel: float = 0.0) -> Array:
    """v moved toward from v_prev by at most rate_accel * period_s (norm of the change).

    With ``toward`` (a unit vector, the direction to the goal) the change across that direction
    (steering) is served first, up to max(rate_accel, steer_accel) * period_s, and the change
    along it (speed) gets what is left of rate_accel * period_s: with a sluggish arm a new goal
    bends the path before the hand speeds up toward it."""
    if rate_accel <= 0:
        return v
    dv = v - v_prev
    step = rate_accel * period_s
    if toward is None:
        n = float(np.hypot(*dv))
        return v if n <= step else v_prev + dv * (step / n)
    along = float(dv @ toward) * toward
    across = dv - along
    m = float(np.hypot(*across))
    steer = max(rate_accel, steer_accel) * period_s
    if m > steer:
        across = across * (steer / m)
        m = steer
    rest = math.sqrt(max(step * step - m * m, 0.0))
    a = float(np.hypot(*along))
    return v_prev + across + (along if a <= rest else along * (rest / a))


def unload(state: Array, cut: Array) -> Array:
    """``state`` (a force or activation) less ``cut``, but along the cut's direction never past zero.

    Back-calculation anti-windup: what the governor cut from the command is taken out of the plant's
    force and activation, so they stop pushing for it. Taken out in full, a cut larger than what
    was loaded reverses them, and the plant then drives backwards (the reversal after a reach,
    issue 10); with late, bunched control steps that feedback also loses stability."""
    n = float(np.hypot(*cut))
    if n < 1e-12:
        return state
    e = cut / n
    along = float(state @ e)
    return state - min(max(along, 0.0), n) * e
