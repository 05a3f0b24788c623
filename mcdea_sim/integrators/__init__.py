"""Integrators: methods (``methods/``, one module a method), step-size
control (``control``), the compiled kernels (``kernels``), the stepping
object (``base``), many integrators in one call (``lanes``) and the
stability guard of fixed explicit steps (``stability``).

The codes the compiled code returns and the layout of the loop's arrays
are a floor below, in :mod:`mcdea_sim.codes`: the model's generated
right-hand side returns those codes too, and the model is below the
integrators.
"""

from __future__ import annotations

from .base import Integrator, IntegratorSpec
from .control import Adaptive, Controller, FixedStep
from .methods import METHODS, Method

__all__ = ["METHODS", "Adaptive", "Controller", "FixedStep", "Integrator", "IntegratorSpec",
           "Method"]
