"""Command monitor: a velocity stream the arm can follow (client-side safety, like the speed cap).

A velocity command whose change from the last one implies more than the arm's Cartesian
acceleration limit is limited to it (slowing down along the same direction, and stopping, are not:
the arm brakes within its own limits): the arm would saturate anyway, and a jump in the command
(a controller's transient, a stale plan replayed after a stall) is exactly what should not
reach an arm next to a person. The change is bounded by the acceleration times the arm's 40 Hz
command period whatever the time since the last command: the arm has already converged on the
last command, and the new one takes effect within the next period (after a late command too).
So a lockstep emulator (whose clock the driver does not see) and a real arm are limited alike.
"""
from __future__ import annotations

import logging
import math
import time
from typing import Callable

from ..geometry import CARTESIAN_ACCEL_CM_S2, HIGH_LEVEL_PERIOD_S

log = logging.getLogger(__name__)


def limit_change(v: tuple[float, float], v_prev: tuple[float, float], max_change: float) -> tuple[float, float]:
    """v moved from v_prev by at most max_change (the norm of the change; direction kept)."""
    dx, dy = v[0] - v_prev[0], v[1] - v_prev[1]
    n = math.hypot(dx, dy)
    if n <= max_change:
        return v
    s = max_change / n
    return v_prev[0] + dx * s, v_prev[1] + dy * s


def slows_down(v: tuple[float, float], v_prev: tuple[float, float]) -> bool:
    """``v`` is ``v_prev`` scaled by a factor in [0, 1]: the same direction, slower, or at rest.
    Limiting it would keep the arm going (a last command of 0 sent as 23.75 cm/s ran on until the
    watchdog); the arm decelerates within its own limits."""
    if v == (0.0, 0.0):
        return True
    dot = v[0] * v_prev[0] + v[1] * v_prev[1]
    cross = v[0] * v_prev[1] - v[1] * v_prev[0]
    prev2 = v_prev[0] ** 2 + v_prev[1] ** 2
    return prev2 > 0.0 and 0.0 <= dot <= prev2 and abs(cross) <= 1e-9 * prev2


class CommandMonitor:
    """Limits the change of a velocity stream to ``accel_cm_s2`` (0 = off) and logs each limiting
    (at most once a second, with a count)."""

    def __init__(self, accel_cm_s2: float = CARTESIAN_ACCEL_CM_S2,
                 min_period_s: float = HIGH_LEVEL_PERIOD_S, clock: Callable[[], float] = time.monotonic) -> None:
        if accel_cm_s2 < 0 or not math.isfinite(accel_cm_s2):
            raise ValueError(f"command monitor acceleration {accel_cm_s2} cm/s^2 must be >= 0 (0 = off)")
        self.accel_cm_s2 = accel_cm_s2
        self.min_period_s = min_period_s
        self._clock = clock
        self._last = (0.0, 0.0)
        self.limited = 0  # commands limited so far
        self._logged_t = -math.inf
        self._unlogged = 0

    @property
    def enabled(self) -> bool:
        return self.accel_cm_s2 > 0

    def reset(self, velocity: tuple[float, float] = (0.0, 0.0)) -> None:
        """The arm was stopped (or is known to move at ``velocity``): the next change counts from it."""
        self._last = velocity

    def apply(self, v: tuple[float, float]) -> tuple[float, float]:
        if not self.enabled or slows_down(v, self._last):  # a stop is never held back: the arm brakes
            self._last = v
            return v
        out = limit_change(v, self._last, self.accel_cm_s2 * self.min_period_s)
        if out != v:
            self._note(v, out)
        self._last = out
        return out

    def _note(self, asked: tuple[float, float], sent: tuple[float, float]) -> None:
        self.limited += 1
        self._unlogged += 1
        now = self._clock()
        if now - self._logged_t >= 1.0:
            log.warning("command monitor: velocity (%.2f, %.2f) cm/s limited to (%.2f, %.2f) cm/s "
                        "(change above %.0f cm/s^2; %d limited since the last report)",
                        asked[0], asked[1], sent[0], sent[1], self.accel_cm_s2, self._unlogged)
            self._logged_t, self._unlogged = now, 0
