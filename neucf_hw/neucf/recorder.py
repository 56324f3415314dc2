"""Per-trial record of the reach planning field and the command, for activity plots."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .states import ControlOutput


@dataclass
class TrialRecorder:
    """One row per control step. Events: target_onset, movement_onset, stop_cue, switch_cue."""

    t: list[float] = field(default_factory=list)
    activity: list[NDArray[np.float64]] = field(default_factory=list)
    desirability: list[NDArray[np.float64]] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    position: list[tuple[float, float]] = field(default_factory=list)
    command: list[tuple[float, float]] = field(default_factory=list)
    target_id: list[int | None] = field(default_factory=list)
    pause_level: list[float] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)

    def clear(self) -> None:
        for value in self.__dict__.values():
            value.clear()

    def add(self, t: float, out: ControlOutput, position: tuple[float, float], pause_level: float) -> None:
        self.t.append(t)
        self.activity.append(out.activity.copy())
        self.desirability.append(out.desirability.copy())
        self.phase.append(out.phase.value)
        self.position.append(position)
        self.command.append(out.velocity_cm_s)
        self.target_id.append(out.target_id)
        self.pause_level.append(pause_level)

    def mark(self, t: float, name: str) -> None:
        self.events.append((t, name))

    def event_times(self, name: str) -> list[float]:
        return [t for t, n in self.events if n == name]

    def activity_matrix(self) -> NDArray[np.float64]:
        """(neurons, steps) matrix of f(u), as in the paper's activity figure."""
        if not self.activity:
            return np.zeros((0, 0))
        return np.stack(self.activity, axis=1)

    def __len__(self) -> int:
        return len(self.t)
