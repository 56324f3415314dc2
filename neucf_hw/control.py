"""The controller protocol: what NeuCF, the cubic baseline and any later controller implement.

    ctrl = make_controller("neucf", seed=1, pace=Pace())
    out = ctrl.step(beacons, EndEffectorState(position_cm=(x, y), velocity_cm_s=(vx, vy)), t)
    arm.set_velocity(*out.velocity_cm_s)

Pure data and a registry: beacon states and the measured end-effector state (table frame W, cm)
in, a planar velocity command with its phase out. The runner knows no controller by name; a new
one registers a factory with ``register_controller``.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable, Optional, Protocol, Sequence

import numpy as np
from numpy.typing import NDArray

from .beacons import BeaconState


class Phase(str, enum.Enum):
    WAITING = "waiting"  # no target present
    DECIDING = "deciding"  # targets present, no movement initiated
    MOVING = "moving"  # reaching
    STOPPING = "stopping"  # told to stop, braking
    STOPPED = "stopped"  # told to stop, at rest
    REACHED = "reached"  # selected target reached, holding until the scene changes


TERMINAL_PHASES = (Phase.REACHED, Phase.STOPPED)


@dataclass(frozen=True)
class EndEffectorState:
    """Measured end-effector state in W: position (cm) and velocity (cm/s)."""

    position_cm: tuple[float, float]
    velocity_cm_s: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.position_cm) != 2 or len(self.velocity_cm_s) != 2:
            raise ValueError("EndEffectorState needs 2-D position_cm and velocity_cm_s")
        if not all(math.isfinite(v) for v in (*self.position_cm, *self.velocity_cm_s)):
            raise ValueError(f"EndEffectorState must be finite, got {self}")


@dataclass(frozen=True)
class ControlOutput:
    """One command, for either way of driving the arm: ``velocity_cm_s`` to send as a twist, or
    ``reference_cm`` (where the tool should be now, W cm) with ``reference_velocity_cm_s`` as
    feed-forward, to track (position streaming); the phase and the selected target; a field
    controller also reports its reach planning field's activity."""

    velocity_cm_s: tuple[float, float]
    reference_cm: tuple[float, float]
    phase: Phase
    target_id: Optional[int]
    target_cm: Optional[tuple[float, float]]
    reference_velocity_cm_s: Optional[tuple[float, float]] = None  # the reference's own velocity
    activity: Optional[NDArray[np.float64]] = None  # (181,) reach planning field output f(u)
    desirability: Optional[NDArray[np.float64]] = None  # (181,) relative desirability nu


class Controller(Protocol):
    def step(self, beacons: Sequence[BeaconState], ee: EndEffectorState, t: float) -> ControlOutput:
        """One control period: the command for the state measured at time t (s, monotonic)."""

    def set_expected_outcome(self, beacon_id: int, value: float) -> None:
        """The expected outcome (reward) of a target beacon; a controller may ignore it."""


COMMAND_PATHS = ("position", "twist")


@dataclass(frozen=True)
class Pace:
    """A trial's context for a controller: how fast its reach should be, where it takes its pace
    from outside (the baseline runs in the operating time of the pace-setting controller, as in
    the paper: ``duration_s`` for the whole trial, ``first_leg_s`` for the reach before a switch),
    and how its commands reach the arm (``command``: "position" streams the reference positions
    for the arm to track, the paper's path; "twist" sends the velocities)."""

    duration_s: Optional[float] = None
    first_leg_s: Optional[float] = None
    command: str = "position"

    def __post_init__(self) -> None:
        if self.command not in COMMAND_PATHS:
            raise ValueError(f"command path {self.command!r} is not one of {', '.join(COMMAND_PATHS)}")


ControllerFactory = Callable[[int, Pace, object], Controller]  # (seed, pace, params or None)
_REGISTRY: dict[str, ControllerFactory] = {}


def register_controller(name: str, factory: ControllerFactory) -> None:
    _REGISTRY[name] = factory


def controller_names() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def make_controller(name: str, seed: int = 0, pace: Pace = Pace(), params: object = None) -> Controller:
    _load_builtin()
    factory = _REGISTRY.get(name)
    if factory is None:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(sorted(_REGISTRY))}")
    return factory(seed, pace, params)


def _load_builtin() -> None:
    """The built-in controllers register themselves on import (imported lazily: no cycle)."""
    from . import baseline, neucf  # noqa: F401
