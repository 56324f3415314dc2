"""NeuCF: dynamic neural fields + stochastic optimal control, as pure computation (see MODEL.md)."""
from .controller import NeuCFController
from .fields import DynamicField, FieldParams
from .lqg import LQGProblem, LQGSolution, lqr_gains, solve_lqg
from .params import InputParams, NeuCFParams
from .plant import PlantParams
from .recorder import TrialRecorder
from .states import ControlOutput, EndEffectorState, Phase
from ..control import Pace, register_controller


def _make(seed: int, pace: Pace, params: object) -> NeuCFController:
    """NeuCF sets its own pace (its fields and plant); ``pace`` does not enter it."""
    return NeuCFController(params if isinstance(params, NeuCFParams) else NeuCFParams(), seed=seed)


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
