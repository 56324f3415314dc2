"""Command guard: the last word on NeuCF's command, whatever the internal plant did.

NeuCF's command is its internal plant's velocity. That plant carries force and activation states
that a reach leaves loaded (a braking transient), and a loaded host replays many field steps in one
call, so the raw command can swing after the reach is over. Three rules, by phase (pure maths):

* ``REACHED``: come to rest and hold still. The last command ramps down to zero (by at most
  ``ramp_cm_s`` a call, the governor's rate), never turning, never away from the target; the
  plant is put at rest.
* ``MOVING`` within the capture zone of the selected target: never away from the target (the
  component pointing away is removed); the target's own controller only closes in.
* any other phase (deciding, waiting, stopping, stopped): brake only. The command may shrink the
  last command along its own direction, never turn it, grow it or reverse it.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .states import Phase

Array = NDArray[np.float64]


def braking_only(v: Array, v_last: Array) -> Array:
    """v projected onto the last command's direction and clipped to [0, |v_last|]."""
    n2 = float(v_last @ v_last)
    if n2 <= 1e-18:
        return np.zeros(2)
    s = min(max(float(v @ v_last) / n2, 0.0), 1.0)
    return s * v_last


def ramp_down(v_last: Array, ramp_cm_s: float) -> Array:
    """The last command shortened by ``ramp_cm_s`` (to zero, direction kept); inf: zero at once."""
    n = float(np.hypot(*v_last))
    if n <= ramp_cm_s or not np.isfinite(ramp_cm_s):
        return np.zeros(2)
    return v_last * (1.0 - ramp_cm_s / n)


def no_retreat(v: Array, position: Array, target: Array) -> Array:
    """v without its component pointing away from the target."""
    e = target - position
    d = float(np.hypot(*e))
    if d < 1e-9:
        return np.zeros(2)
    e = e / d
    along = float(v @ e)
    return v if along >= 0.0 else v - along * e


def guard_command(phase: Phase, v: Array, v_last: Array, position: Array, target: Array | None,
                  capture_radius_cm: float, ramp_cm_s: float) -> Array:
    """The command that goes out, by the rules above."""
    if phase is Phase.REACHED:
        v = ramp_down(v_last, ramp_cm_s)
        return v if target is None else no_retreat(v, position, target)
    if phase is Phase.MOVING:
        if target is not None and float(np.hypot(*(target - position))) < capture_radius_cm:
            return no_retreat(v, position, target)
        return v
    return braking_only(v, v_last)
