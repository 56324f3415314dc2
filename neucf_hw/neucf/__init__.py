"""NeuCF: dynamic neural fields + stochastic optimal control, as pure computation (see MODEL.md)."""
from dataclasses import replace

from .controller import NeuCFController
from .fields import DynamicField, FieldParams
from .lqg import LQGProblem, LQGSolution, lqr_gains, solve_lqg
from .params import InputParams, NeuCFParams
from .plant import PlantParams
from .recorder import TrialRecorder
from .states import ControlOutput, EndEffectorState, Phase
from ..control import Pace, register_controller


def _make(seed: int, pace: Pace, params: object) -> NeuCFController:
    """NeuCF sets its own pace (its fields and plant); the command path sets whether its plan is
    tracked (position streaming) or re-anchored at the measured hand every step (twist)."""
    base = params if isinstance(params, NeuCFParams) else NeuCFParams()
    return NeuCFController(replace(base, tracking=pace.command == "position"), seed=seed)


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
