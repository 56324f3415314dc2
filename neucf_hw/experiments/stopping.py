"""Stopping a run on request (Ctrl-C, or the live view's Stop button): the arm is stopped
through the driver and watched, through the driver's own feedback, until it is at rest."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .world import World

REST_SPEED_CM_S = 0.05  # below this, and moving less than REST_DRIFT_CM over HOLD_S, the tool is at rest
REST_DRIFT_CM = 0.05
HOLD_S = 0.1
POLL_S = 0.05


@dataclass(frozen=True)
class RestReport:
    at_rest: bool
    speed_cm_s: float  # the driver's feedback after the stop
    position_cm: tuple[float, float]
    drift_cm: float  # how far the tool moved over HOLD_S at the end
    waited_s: float  # world time from the Stop command to the final reading

    def as_dict(self) -> dict:
        return asdict(self)


def stop_at_rest(world: World, timeout_s: float = 3.0) -> RestReport:
    """Send Stop through the driver, let the world's clock run (a lockstep emulator only moves
    when it does) until the driver reports the tool still, and report that reading."""
    arm = world.arm
    arm.stop()
    waited = 0.0
    fb = arm.feedback()
    while fb.speed_cm_s > REST_SPEED_CM_S and waited < timeout_s:
        world.wait(POLL_S)
        waited += POLL_S
        fb = arm.feedback()
    world.wait(HOLD_S)
    last = arm.feedback()
    drift = math.dist(fb.position_cm, last.position_cm)
    at_rest = last.speed_cm_s <= REST_SPEED_CM_S and drift <= REST_DRIFT_CM
    return RestReport(at_rest, float(last.speed_cm_s), tuple(float(v) for v in last.position_cm), float(drift),
                      waited + HOLD_S)
