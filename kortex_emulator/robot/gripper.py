"""The Gen3-lite two-finger gripper: one actuated finger joint, the other fingers follow it.

Facts (Kinova's ros_kortex description of ``gen3_lite_2f``): the actuated joint
``right_finger_bottom_joint`` moves between 0.96 rad (fully open) and -0.09 rad (fully closed)
at up to 0.6 rad/s. Kortex reports the gripper as a relative position, 0 = open and 1 = closed
(percent 0-100 in the cyclic feedback), so the full stroke takes 1.05 / 0.6 = 1.75 s.

Our choice (not published): the finger reaches its full speed in 50 ms (constant acceleration),
and brakes with the same acceleration so it stops on the commanded position without overshoot.

Commands (all relative units):
- ``move_to(target, speed)``: position control, ``speed`` a fraction of the rated speed (1: rated);
- ``run(velocity, duration_s)``: velocity control, ``velocity`` a signed fraction of the rated speed
  in Kortex's sign (positive opens), until an end of the stroke or the duration;
- ``stop()``: brake to rest where it is.

The model is stepped on emulator time (``advance_to``) in fixed 1 ms steps, so lockstep and real
time give the same motion. Thread-safe.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Optional

OPEN_JOINT_RAD = 0.96
CLOSED_JOINT_RAD = -0.09
RATED_JOINT_SPEED_RAD_S = 0.6
STROKE_RAD = OPEN_JOINT_RAD - CLOSED_JOINT_RAD
#: Rated speed as a fraction of the stroke per second (1 / 1.75 s).
RATED_SPEED = RATED_JOINT_SPEED_RAD_S / STROKE_RAD
ACCELERATION = RATED_SPEED / 0.05  # full speed in 50 ms (our choice)
STEP_S = 0.001
AT_TARGET = 1e-4  # relative position counted as "on target" (0.01 % of the stroke)


#: Length of a finger from its bottom joint to its pad, for drawing only (our assumption: the
#: finger geometry is not published as numbers). It gives a 9 cm pad gap when fully open.
FINGER_LENGTH_CM = 5.0


def joint_angle_rad(position: float) -> float:
    """Finger joint angle for a relative position (0 open, 1 closed)."""
    return OPEN_JOINT_RAD - position * STROKE_RAD


def finger_gap_cm(position: float) -> float:
    """Distance between the two finger pads (0 when closed), as the virtual camera draws it."""
    return 2.0 * FINGER_LENGTH_CM * (math.sin(joint_angle_rad(position)) - math.sin(CLOSED_JOINT_RAD))


@dataclass(frozen=True)
class GripperState:
    position: float  # 0 open .. 1 closed
    velocity: float  # relative units per second, positive closing
    moving: bool
    mode: str  # "idle" | "position" | "velocity"
    target: Optional[float]

    @property
    def speed_fraction(self) -> float:
        """Speed as a signed fraction of the rated speed in Kortex's sign (positive opens)."""
        return -self.velocity / RATED_SPEED if self.moving else 0.0


class GripperSim:
    def __init__(self, position: float = 0.0) -> None:
        if not 0.0 <= position <= 1.0:
            raise ValueError(f"gripper position {position} must be in [0, 1]")
        self._lock = threading.Lock()
        self._p = float(position)
        self._v = 0.0
        self._t = 0.0
        self._mode = "idle"
        self._target: Optional[float] = None
        self._vmax = RATED_SPEED
        self._v_cmd = 0.0
        self._until: Optional[float] = None

    # ---------------------------------------------------------------- commands
    def move_to(self, target: float, speed: float = 1.0, now: Optional[float] = None) -> None:
        if not (0.0 <= target <= 1.0 and 0.0 < speed <= 1.0):
            raise ValueError(f"target {target} must be in [0, 1] and speed {speed} in (0, 1]")
        with self._lock:
            self._advance(now)
            self._mode, self._target, self._vmax, self._until = "position", float(target), speed * RATED_SPEED, None

    def run(self, velocity: float, duration_s: float = 0.0, now: Optional[float] = None) -> None:
        if not (-1.0 <= velocity <= 1.0 and duration_s >= 0.0):
            raise ValueError(f"velocity {velocity} must be in [-1, 1] and duration {duration_s} >= 0")
        with self._lock:
            self._advance(now)
            self._mode, self._target = "velocity", None
            self._v_cmd = -velocity * RATED_SPEED  # Kortex: positive opens, i.e. the position decreases
            self._until = self._t + duration_s if duration_s > 0 else None

    def stop(self, now: Optional[float] = None) -> None:
        with self._lock:
            self._advance(now)
            self._mode, self._v_cmd, self._until = "velocity", 0.0, None

    # ------------------------------------------------------------------ state
    def state(self, now: Optional[float] = None) -> GripperState:
        with self._lock:
            self._advance(now)
            moving = abs(self._v) > 1e-9 or (self._mode == "position" and abs(self._target - self._p) > AT_TARGET)
            if self._mode == "velocity" and abs(self._v_cmd) > 0 and not self._at_stop(self._v_cmd):
                moving = True
            return GripperState(self._p, self._v, moving, self._mode if moving else "idle", self._target)

    def advance_to(self, now: float) -> None:
        with self._lock:
            self._advance(now)

    # ------------------------------------------------------------- dynamics
    def _advance(self, now: Optional[float]) -> None:
        if now is None or now <= self._t:
            return
        steps = int(round((now - self._t) / STEP_S))
        for _ in range(steps):
            self._step()
            if self._v == 0.0 and self._settled():
                self._t = now  # at rest: nothing changes any more
                return
        self._t = now

    def _settled(self) -> bool:
        if self._mode == "position":
            return abs(self._target - self._p) <= AT_TARGET
        return self._v_cmd == 0.0 or self._at_stop(self._v_cmd)

    def _at_stop(self, v: float) -> bool:
        return (v > 0 and self._p >= 1.0) or (v < 0 and self._p <= 0.0)

    def _desired_velocity(self) -> float:
        if self._mode == "position":
            e = self._target - self._p
            if abs(e) <= AT_TARGET:
                return 0.0
            # the fastest speed from which the finger can still stop on the target
            return math.copysign(min(self._vmax, math.sqrt(2.0 * ACCELERATION * abs(e))), e)
        if self._until is not None and self._t >= self._until:
            self._v_cmd, self._until = 0.0, None
        return self._v_cmd

    def _step(self) -> None:
        self._t += STEP_S
        dv_max = ACCELERATION * STEP_S
        v = self._v + max(-dv_max, min(dv_max, self._desired_velocity() - self._v))
        p = self._p + v * STEP_S
        if self._mode == "position" and (self._target - self._p) * (self._target - p) <= 0.0:
            p, v = self._target, 0.0  # arrived this step
        if p <= 0.0 or p >= 1.0:
            p, v = min(max(p, 0.0), 1.0), 0.0  # mechanical end of the stroke
        self._p, self._v = p, v
