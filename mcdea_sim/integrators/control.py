"""Step-size control, separate from the methods.

A controller is a frozen description of how step sizes are chosen; the
compiled loop reads it as an array (see ``kernels``). The real-time loop
can force a step end (a command time) without the method knowing.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..params import ConfigError, Params, param
from . import kernels as K

#: Safety factor on the optimal step (as scipy's rk.py SAFETY).
SAFETY = 0.9
#: Largest shrink and growth of the step after one error estimate.
MIN_FACTOR = 0.2
MAX_FACTOR = 5.0


@dataclasses.dataclass(frozen=True)
class FixedStep(Params):
    """Constant step ``step`` on the global grid ``j * step``; a step that hits
    a guard is halved (up to 10 times) and the grid resumed."""

    section = "integrator"
    step: float = param(1e-4, "s", "fixed step", 1e-9, 1.0)

    def to_array(self) -> np.ndarray:
        ctrl = np.zeros(K.N_CTRL)
        ctrl[K.C_H_FIXED] = self.step
        ctrl[K.C_H_MIN] = self.step / 2**K.MAX_HALVINGS
        ctrl[K.C_H_MAX] = self.step
        return ctrl

    def first_step(self) -> float:
        return self.step


@dataclasses.dataclass(frozen=True)
class Adaptive(Params):
    """Error-controlled step: accept when the scaled RMS error estimate is at
    most 1, with tolerance ``atol * scale + rtol * |y|`` per state
    (``atol`` in metres for positions; the model scales velocities and
    voltages, see ``Model.state_scale``)."""

    section = "integrator"
    rtol: float = param(1e-9, "-", "relative tolerance", 1e-15, 1.0)
    atol: float = param(1e-11, "m", "absolute tolerance on positions", 1e-18, 1.0)
    first_step: float = param(1e-5, "s", "first step tried", 1e-12, 1.0)
    min_step: float = param(1e-12, "s", "smallest step before the integrator gives up",
                            1e-16, 1.0)
    max_step: float = param(1e-2, "s", "largest step", 1e-9, 10.0)

    def __post_init__(self):
        super().__post_init__()
        if self.min_step > self.max_step:
            raise ConfigError(f"{self.section}.min_step must not exceed max_step")

    def to_array(self) -> np.ndarray:
        ctrl = np.zeros(K.N_CTRL)
        ctrl[K.C_ADAPTIVE] = 1.0
        ctrl[K.C_RTOL] = self.rtol
        ctrl[K.C_ATOL] = self.atol
        ctrl[K.C_SAFETY] = SAFETY
        ctrl[K.C_FAC_MIN] = MIN_FACTOR
        ctrl[K.C_FAC_MAX] = MAX_FACTOR
        ctrl[K.C_H_MIN] = self.min_step
        ctrl[K.C_H_MAX] = self.max_step
        ctrl[K.C_H_FIXED] = self.first_step
        return ctrl
