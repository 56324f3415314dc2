"""Data passed in and out of the NeuCF controller: the shared controller protocol's types
(``neucf_hw.control``), re-exported here for NeuCF's users."""
from __future__ import annotations

from ..control import ControlOutput, EndEffectorState, Phase

__all__ = ["ControlOutput", "EndEffectorState", "Phase"]
