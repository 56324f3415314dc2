"""All NeuCF parameters in one frozen tree. Values and their sources: MODEL.md."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from .fields import FieldParams
from .governor import GovernorParams
from .horizon import HORIZON_RULES
from .plant import PlantParams
from ..geometry import SPEED_LIMIT_CM_S


def _input_field() -> FieldParams:
    return FieldParams(tau=5.0, h=-5.0, c_exc=0.0, c_inh=0.0, g_inh=0.8, noise=0.25)


def _reach_field() -> FieldParams:
    return FieldParams(
        tau=5.0, h=-5.0, c_exc=18.0, sigma_exc=5.0, c_inh=30.0, sigma_inh=40.0, g_inh=0.8, noise=0.25
    )


def _pause_field() -> FieldParams:
    # Ours (reference section 5 leaves it open): fast, weakly self-exciting, no inhibition.
    return FieldParams(tau=3.0, h=-5.0, c_exc=2.0, sigma_exc=5.0, c_inh=0.0, g_inh=0.0, noise=0.25)


@dataclass(frozen=True)
class InputParams:
    """How beacons become field stimuli and how fields couple into the reach planning field."""

    stim_sigma_deg: float = 5.0
    spatial_amplitude: float = 14.0  # 2 x stimCoeff 7
    spatial_floor_mean: float = 0.15
    spatial_floor_std: float = 0.05
    outcome_gain: float = 10.0
    outcome_noise_std: float = 0.05
    cost_noise_std: float = 0.05
    cost_gain: float = 10.0
    stop_amplitude: float = 10.0  # uniform input to the pause field while a STOP beacon is present
    proactive_pause: float = 0.0  # tonic input to the pause field (proactive control), 0 = off
    w_spatial: float = 8.0  # spatial input -> reach (+)
    w_outcome: float = 0.2  # expected outcome -> reach (+)
    w_cost: float = 0.1  # reach cost -> reach (-)
    w_pause: float = 20.0  # mean pause output -> every reach neuron (-)


@dataclass(frozen=True)
class NeuCFParams:
    spatial: FieldParams = field(default_factory=_input_field)
    outcome: FieldParams = field(default_factory=_input_field)
    reach: FieldParams = field(default_factory=_reach_field)
    pause: FieldParams = field(default_factory=_pause_field)
    inputs: InputParams = field(default_factory=InputParams)
    plant: PlantParams = field(default_factory=lambda: PlantParams(horizon=140, effort=1e-5))
    # the plans' horizon (horizon.py): "plan", the paper's T_j = time to reach p_j (each plan's
    # time-to-go runs down from plant.horizon steps); "receding", ours (always plant.horizon ahead)
    horizon_rule: str = "receding"
    # how a stop signal's pause halts the hand (MODEL.md, "Pause field and stopping"): "freeze", the
    # reference code's gate: the plan does not advance while the reach field is suppressed, and the
    # arm comes to rest at it; "brake", ours: the braking controller brings the model plant to rest.
    # A switch's independent pause brakes either way unless freeze_on_switch_pause.
    stop_rule: str = "freeze"
    freeze_on_switch_pause: bool = False
    stop_horizon: int = 50  # steps of the braking (zero-displacement) controller
    stop_effort: float = 1e-5
    stop_nominal_speed: float = 80.0  # model units/s (= 16 cm/s real) for the braking gains' SDN moment
    # clock
    time_scale: float = 5.0  # field clock: one field step = plant.dt * time_scale real s (25 ms)
    # real seconds per plant model second (slower plant: larger): 30 puts the mean run of the 90-run
    # set near the paper's 27.5 s, with the switch runs inside their 36 s limit (MODEL.md, "Clock");
    # 8 was our earlier, faster pace
    plant_time_scale: float = 30.0
    max_substeps: int = 40  # per step() call; a longer gap is skipped, not replayed
    # decisions
    active_threshold: float = 0.2  # f(u) above this: neuron's controller is active
    initiation_threshold: float = 0.9  # max f(u) above this: movement starts
    continuation_threshold: float = 0.05  # once moving and nothing is above active_threshold, the blend is over these
    continuation_hold_s: float = 0.5  # once moving, a gap with nothing above it this long ends the movement
    pause_threshold: float = 0.5  # mean pause output above this: stop
    # arm mapping
    max_speed_cm_s: float = SPEED_LIMIT_CM_S
    governor: GovernorParams = field(default_factory=GovernorParams)
    hold_ramp_cm_s2: float = 5.0  # once reached, the command ramps down to the hold this fast
    capture_radius_cm: float = 4.0  # within this of the selected target (about a ball radius), its own controller finishes
    reach_tolerance_cm: float = 0.4
    # "slow" for reached and stopped, in the plant's own units (model cm/s): the same meaning at any
    # pace (plant_time_scale), 0.5 and 0.2 cm/s at the old 8 s per model s
    reach_speed_model: float = 4.0
    stopped_speed_model: float = 1.6
    release_cm: float = 2.0  # a reached target must move this far to count as new
    # switching (MODEL.md): "model": once moving, a target at a location not known at movement onset
    # engages an independent pause (Zhong, Pouratian & Christopoulos 2025) for switch_pause_s, while a
    # switch to a known target is a competition of the plans (continuation); "continuation": ours, the
    # competition only
    switch_rule: str = "model"
    switch_pause_s: float = 0.3
    position_sync: float = 1.0  # twist path: per call, fraction of (measured - internal) position taken over
    # position path (the paper's): the plan is the arm's reference and runs on its own, pulled
    # toward the measured hand only by what it is ahead of it beyond plan_tolerance_cm
    tracking: bool = True
    plan_tolerance_cm: float = 1.0
    expected_outcome: Mapping[int, float] = field(default_factory=dict)  # beacon id -> value (default 1)
    default_outcome: float = 1.0
    record: bool = True

    @property
    def step_s(self) -> float:
        """Real seconds per field/plant step."""
        return self.plant.dt * self.time_scale

    @property
    def reach_speed_cm_s(self) -> float:
        return self.reach_speed_model / self.plant_time_scale

    @property
    def stopped_speed_cm_s(self) -> float:
        return self.stopped_speed_model / self.plant_time_scale

    @property
    def plant_fraction(self) -> float:
        """Plant steps (of plant.dt model s) advanced per field step."""
        return self.time_scale / self.plant_time_scale

    def validate(self) -> None:
        for name in ("spatial", "outcome", "reach", "pause"):
            getattr(self, name).validate(name)
            if getattr(self, name).size != self.reach.size:
                raise ValueError(f"NeuCFParams.{name}.size must equal reach.size")
        self.plant.validate()
        self.governor.validate()
        if self.time_scale <= 0 or self.plant_time_scale <= 0:
            raise ValueError(f"NeuCFParams.time_scale and plant_time_scale must be > 0, got "
                             f"{self.time_scale}, {self.plant_time_scale}")
        if self.plant_fraction > 1.0:
            raise ValueError("NeuCFParams.plant_time_scale must be >= time_scale (the plant's Euler step "
                             "must not exceed plant.dt)")
        if not 0 < self.active_threshold < self.initiation_threshold < 1:
            raise ValueError("need 0 < active_threshold < initiation_threshold < 1")
        if not 0 < self.continuation_threshold <= self.active_threshold:
            raise ValueError("need 0 < continuation_threshold <= active_threshold")
        if self.continuation_hold_s < 0:
            raise ValueError(f"NeuCFParams.continuation_hold_s must be >= 0, got {self.continuation_hold_s}")
        if not 0 < self.max_speed_cm_s:
            raise ValueError(f"NeuCFParams.max_speed_cm_s must be > 0, got {self.max_speed_cm_s}")
        if not 0 < self.position_sync <= 1:
            raise ValueError(f"NeuCFParams.position_sync must be in (0, 1], got {self.position_sync}")
        if self.switch_rule not in ("model", "continuation"):
            raise ValueError(f"NeuCFParams.switch_rule must be 'model' or 'continuation', got {self.switch_rule!r}")
        if self.horizon_rule not in HORIZON_RULES:
            raise ValueError(f"NeuCFParams.horizon_rule must be one of {HORIZON_RULES}, got {self.horizon_rule!r}")
        if self.stop_rule not in ("brake", "freeze"):
            raise ValueError(f"NeuCFParams.stop_rule must be 'brake' or 'freeze', got {self.stop_rule!r}")
        if self.switch_pause_s < 0:
            raise ValueError(f"NeuCFParams.switch_pause_s must be >= 0, got {self.switch_pause_s}")
        if not self.plan_tolerance_cm > 0:
            raise ValueError(f"NeuCFParams.plan_tolerance_cm must be > 0, got {self.plan_tolerance_cm}")
        if self.stop_horizon < 2 or self.max_substeps < 1:
            raise ValueError("NeuCFParams.stop_horizon must be >= 2 and max_substeps >= 1")
