"""The cubic polynomial baseline (the paper's trajectory generator) behind the controller protocol."""
from .cubic import PolynomialController

__all__ = ["PolynomialController"]
