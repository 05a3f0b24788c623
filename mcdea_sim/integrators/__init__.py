"""Integrators: methods (``methods``), step-size control (``control``),
compiled kernels (``kernels``) and the stepping object (``base``)."""

from .base import Integrator, IntegratorSpec
from .control import Adaptive, FixedStep
from .methods import METHODS, Method

__all__ = ["METHODS", "Adaptive", "FixedStep", "Integrator", "IntegratorSpec", "Method"]
