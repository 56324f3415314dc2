"""What a NeuCF controller carries from one step to the next, grouped by what it is about (the
fields, the plant and the phase machine hold the rest)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

Place = tuple[float, float]


@dataclass
class StepClock:
    """The controller's own clock: the last call's time and when the next field step is due."""

    t_last: float | None = None
    t_next: float = 0.0


@dataclass
class Selection:
    """The target the blend heads for, the one in the capture zone, the one in hand that is
    ignored until it moves away, and the scene in which a target was reached."""

    target_id: int | None = None
    target_cm: Place | None = None
    capture_id: int | None = None
    excluded_id: int | None = None
    reached_scene: dict[int, Place] | None = None


@dataclass
class SceneMemory:
    """What the controller remembers of the scene for its events and the switching rule."""

    scene: dict[int, Place] = field(default_factory=dict)
    stop_seen: bool = False
    onset_marked: bool = False
    known_at_onset: list[Place] | None = None  # target places known when moving began
    switch_pause_until: float = -math.inf
