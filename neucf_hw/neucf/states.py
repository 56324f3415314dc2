"""Data passed in and out of the NeuCF controller (pure data, table frame W, centimetres)."""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class Phase(str, enum.Enum):
    WAITING = "waiting"  # no target present
    DECIDING = "deciding"  # targets present, no movement initiated (fields competing)
    MOVING = "moving"  # reach policies blended into the command
    STOPPING = "stopping"  # pause active, hand braking
    STOPPED = "stopped"  # pause active, hand at rest
    REACHED = "reached"  # selected target reached, holding until the scene changes


@dataclass(frozen=True)
class EndEffectorState:
    """Measured end-effector state in W: position (cm) and velocity (cm/s)."""

    position_cm: tuple[float, float]
    velocity_cm_s: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.position_cm) != 2 or len(self.velocity_cm_s) != 2:
            raise ValueError("EndEffectorState needs 2-D position_cm and velocity_cm_s")
        if not (np.all(np.isfinite(self.position_cm)) and np.all(np.isfinite(self.velocity_cm_s))):
            raise ValueError(f"EndEffectorState must be finite, got {self}")


@dataclass(frozen=True)
class ControlOutput:
    """One command. Integrating velocity_cm_s from reference_cm over the control period reproduces
    the controller's internal plant path; reference_cm is the measured position it started from."""

    velocity_cm_s: tuple[float, float]
    reference_cm: tuple[float, float]
    phase: Phase
    activity: NDArray[np.float64]  # (181,) reach planning field output f(u)
    desirability: NDArray[np.float64]  # (181,) relative desirability nu
    target_id: int | None
    target_cm: tuple[float, float] | None
