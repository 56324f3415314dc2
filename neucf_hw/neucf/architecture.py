"""The NeuCF field network: stimuli -> input fields -> couplings -> reach planning field.

Elements (each testable alone): SpatialInput and ExpectedOutcome stimuli feed their fields; the
ReachCost element turns controller costs-to-go into a 181-vector; the pause field is driven by the
stop beacon. The reach planning field sums the couplings (excitatory: spatial input, expected
outcome; inhibitory: cost, pause). All fields step together from the previous step's outputs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .fields import DynamicField, gaussian_bumps
from .params import InputParams, NeuCFParams

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TargetCue:
    """One target as the fields see it: hand-centred direction (neuron units) and value in [0, 1]."""

    neuron: float
    value: float


class SpatialInput:
    """Stimulus of the spatial sensory input field: noisy floor + one Gaussian per target."""

    def __init__(self, size: int, p: InputParams, rng: np.random.Generator) -> None:
        self.size, self.p, self.rng = size, p, rng

    def __call__(self, cues: list[TargetCue]) -> Array:
        floor = np.maximum(0.0, self.rng.normal(self.p.spatial_floor_mean, self.p.spatial_floor_std, self.size))
        bumps = gaussian_bumps(
            self.size, np.array([c.neuron for c in cues]), np.full(len(cues), self.p.spatial_amplitude),
            self.p.stim_sigma_deg,
        )
        return floor + bumps


class ExpectedOutcome:
    """Stimulus of the expected outcome field: value-weighted Gaussians (values normalised to max 1)."""

    def __init__(self, size: int, p: InputParams, rng: np.random.Generator) -> None:
        self.size, self.p, self.rng = size, p, rng

    def __call__(self, cues: list[TargetCue]) -> Array:
        values = np.array([max(0.0, c.value) for c in cues])
        if values.size and values.max() > 0:
            values = values / values.max()
        bumps = gaussian_bumps(self.size, np.array([c.neuron for c in cues]), values, self.p.stim_sigma_deg)
        return self.p.outcome_gain * (bumps + self.rng.normal(0.0, self.p.outcome_noise_std, self.size))


class ReachCost:
    """Reach cost vector: noise + gain * (cost_j / sum over active cost), zero for inactive neurons."""

    def __init__(self, size: int, p: InputParams, rng: np.random.Generator) -> None:
        self.size, self.p, self.rng = size, p, rng
        self.output = np.zeros(size)

    def reset(self) -> None:
        self.output = np.zeros(self.size)

    def step(self, costs: Array | None, active: Array) -> None:
        field = np.zeros(self.size)
        if costs is not None and active.any():
            c = np.where(active, np.maximum(costs, 0.0), 0.0)
            total = c.sum()
            if total > 0:
                field = c / total
        self.output = self.rng.normal(0.0, self.p.cost_noise_std, self.size) + self.p.cost_gain * field


class NeuCFFields:
    """Spatial input, expected outcome, reach cost, pause and reach planning fields."""

    def __init__(self, params: NeuCFParams, rng: np.random.Generator) -> None:
        self.params = params
        size = params.reach.size
        self.size = size
        ip = params.inputs
        self.spatial = DynamicField("spatial", params.spatial, rng)
        self.outcome = DynamicField("outcome", params.outcome, rng)
        self.pause = DynamicField("pause", params.pause, rng)
        self.reach = DynamicField("reach", params.reach, rng)
        self.cost = ReachCost(size, ip, rng)
        self.spatial_stim = SpatialInput(size, ip, rng)
        self.outcome_stim = ExpectedOutcome(size, ip, rng)

    def reset(self) -> None:
        for f in (self.spatial, self.outcome, self.pause, self.reach):
            f.reset()
        self.cost.reset()

    @property
    def pause_level(self) -> float:
        return float(self.pause.output.mean())

    def reach_input(self) -> Array:
        """Total input to the reach planning field from the other elements' current outputs."""
        ip = self.params.inputs
        return (
            ip.w_spatial * self.spatial.output
            + ip.w_outcome * self.outcome.output
            - ip.w_cost * self.cost.output
            - ip.w_pause * self.pause_level
        )

    def step(self, cues: list[TargetCue], stop_present: bool, costs: Array | None) -> None:
        """Advance every element one step; couplings use the outputs before this step."""
        ip = self.params.inputs
        s_reach = self.reach_input()
        active = self.reach.output > self.params.active_threshold
        pause_stim = np.full(self.size, ip.proactive_pause + (ip.stop_amplitude if stop_present else 0.0))
        self.spatial.step(self.spatial_stim(cues))
        self.outcome.step(self.outcome_stim(cues))
        self.pause.step(pause_stim)
        self.reach.step(s_reach)
        self.cost.step(costs, active)
