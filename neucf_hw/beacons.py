"""Beacon states: the contract between the camera (producer) and the controllers (consumers).

The paper's 4-tuple b_t = {visibility, (x', y'), (x_real, y_real), t_vis}, plus the colour
and a stable identity. Pure data: no OpenCV, no sockets, so controllers can import it freely.
Positions in the table frame W are centimetres (see README "Frames of reference").
"""
from __future__ import annotations

import enum
from dataclasses import dataclass


class BeaconKind(str, enum.Enum):
    TARGET = "target"  # orange ball
    STOP = "stop"  # green ball


class Visibility(str, enum.Enum):
    STATIONARY = "stationary"
    MOVING = "moving"
    DISAPPEARED = "disappeared"


@dataclass(frozen=True)
class BeaconState:
    """One tracked beacon at one instant."""

    id: int
    kind: BeaconKind
    visibility: Visibility
    pixel: tuple[float, float]  # (u, v) image coordinates, pixels
    table_cm: tuple[float, float]  # (x, y) in the table frame W, centimetres
    last_seen: float  # seconds (clock of the frame source) when last detected

    @property
    def present(self) -> bool:
        return self.visibility is not Visibility.DISAPPEARED
