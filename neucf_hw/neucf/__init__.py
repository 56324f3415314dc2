"""NeuCF: dynamic neural fields + stochastic optimal control, as pure computation (see MODEL.md)."""
from .controller import NeuCFController
from .fields import DynamicField, FieldParams
from .lqg import LQGProblem, LQGSolution, lqr_gains, solve_lqg
from .params import InputParams, NeuCFParams
from .plant import PlantParams
from .recorder import TrialRecorder
from .states import ControlOutput, EndEffectorState, Phase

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
