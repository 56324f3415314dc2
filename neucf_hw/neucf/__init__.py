"""NeuCF: dynamic neural fields + stochastic optimal control, as pure computation (see MODEL.md)."""
from dataclasses import replace

from .controller import NeuCFController
from .fields import DynamicField, FieldParams
from .lqg import LQGProblem, LQGSolution, lqr_gains, solve_lqg
from .governor import GovernorParams
from .params import InputParams, NeuCFParams
from .plant import PlantParams
from .recorder import TrialRecorder
from .states import ControlOutput, EndEffectorState, Phase
from ..control import Pace, register_controller


def _make(seed: int, pace: Pace, params: object) -> NeuCFController:
    """NeuCF sets its own pace (its fields and plant); the command path sets whether its plan is
    tracked (position streaming) or re-anchored at the measured hand every step (twist)."""
    tracking = pace.command == "position"
    # the twist path keeps the arm-feasibility governor by default: on a loaded host, late steps let
    # the arm overshoot a reach without its braking envelope (1 of 6 real-time runs ended 1.7 cm
    # past the target); on the position path the arm tracks the plan and the governor never acts
    base = params if isinstance(params, NeuCFParams) else NeuCFParams(
        governor=GovernorParams() if tracking else GovernorParams.tuned())
    return NeuCFController(replace(base, tracking=tracking), seed=seed)


register_controller("neucf", _make)

__all__ = [
    "ControlOutput",
    "DynamicField",
    "EndEffectorState",
    "FieldParams",
    "InputParams",
    "LQGProblem",
    "LQGSolution",
    "NeuCFController",
    "NeuCFParams",
    "Phase",
    "PlantParams",
    "TrialRecorder",
    "lqr_gains",
    "solve_lqg",
]
