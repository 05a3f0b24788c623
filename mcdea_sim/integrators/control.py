"""Step-size control, separate from the methods: each controller generates
its own code, as a method does.

A controller is a frozen description of how step sizes are chosen. Its
values go to the compiled loop as an array (:meth:`Controller.to_array`,
layout ``C_*`` in :mod:`mcdea_sim.codes`), so a new tolerance or step
costs no compile; its behaviour is source (:meth:`Controller.source`)
that ``kernels`` compiles with the method's step into every kernel
module, one stepping loop per controller kind (``advance_loop_<kind>``; numba compiles a loop the first
time it is called, so a module pays only for the controllers it uses). The
real-time loop can force a step end (a command time) without the method
knowing.

The functions a controller's source defines (``<kind>_`` prefixed; ``memory``
is what the controller keeps between steps of one call, a number)::

    start(state, ctrl) -> memory
    propose(t, state, ctrl, memory) -> (t_new, h_proposed)
        the end of the next step before the loop cuts it at a sample time
        or at t_end, and the step size the controller wanted
    accepts(err_norm) -> bool
        whether a step with this error norm (and no guard) will be accepted
        (the loop prepares dense output only for such a step)
    judge(status, err_norm, h, h_proposed, state, ctrl, memory) -> (verdict, reason, memory)
        after a step: ACCEPT (the next step size is set), RETRY (the step
        is shrunk) or GIVE_UP (``reason``: the guard code, see :mod:`mcdea_sim.codes`)
    accepted(t, state, ctrl, memory) -> memory
        after an accepted step has moved the time to ``t``

To add a controller: a :class:`Controller` subclass with a ``kind``, its
``to_array`` and ``source``, registered in :data:`CONTROLLERS`; then a
case in ``tests/test_integrators.py``'s ``SPECS``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from .. import codes
from ..params import ConfigError, Params, param, same_as

#: Safety factor on the optimal step (as scipy's rk.py SAFETY).
SAFETY = 0.9
#: Largest shrink and growth of the step after one error estimate.
MIN_FACTOR = 0.2
MAX_FACTOR = 5.0
#: Shrink of an adaptive step whose right-hand side reported a guard.
GUARD_FACTOR = 0.25
#: Highest series order a controller passes on (``order``).
ORDER_LIMIT = 20.0
#: First step an adaptive integration tries (at most its largest step), s.
FIRST_STEP = 1e-5


@dataclasses.dataclass(frozen=True)
class Controller(Params):
    """A step-size controller (see the module docstring)."""

    section = "integrator"
    #: name of the generated loop (``advance_loop_<kind>``)
    kind: ClassVar[str] = ""
    #: works only with a method that estimates its error
    needs_error_estimate: ClassVar[bool] = False

    def to_array(self) -> np.ndarray:
        """The controller's values as the compiled loop reads them."""
        raise NotImplementedError

    def first_step(self) -> float:
        raise NotImplementedError

    @classmethod
    def source(cls) -> str:
        """Source of the controller's functions (no value written in it)."""
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class FixedStep(Controller):
    """Constant step ``step`` on the global grid ``j * step``; a step that hits
    a guard is halved (up to ``MAX_HALVINGS`` times) and the grid resumed."""

    kind: ClassVar[str] = "fixed_step"
    step: float = param(1e-4, "s", "fixed step", 1e-9, 1.0)
    order: float = param(0.0, "-", "series order of the taylor method (0: from rtol, or 8 "
                         "with fixed steps)", 0.0, ORDER_LIMIT)

    def to_array(self) -> np.ndarray:
        ctrl = np.zeros(codes.N_CTRL)
        ctrl[codes.C_ORDER] = self.order
        ctrl[codes.C_H_FIXED] = self.step
        ctrl[codes.C_H_MIN] = self.step / 2**codes.MAX_HALVINGS
        ctrl[codes.C_H_MAX] = self.step
        return ctrl

    def first_step(self) -> float:
        return self.step

    @classmethod
    def source(cls) -> str:
        return '''
@jit_loop
def fixed_step_start(state, ctrl):
    """Halvings of the grid step still in force: a step halved in an earlier
    call (which ended at an event or t_end) is still halved, so the count
    resumes and the grid step comes back."""
    h_fixed = ctrl[C_H_FIXED]
    halvings = 0
    if state[S_HCUR] < h_fixed:
        halvings = int(round(math.log2(h_fixed / state[S_HCUR])))
    return halvings


@jit_loop
def fixed_step_propose(t, state, ctrl, halvings):
    # the next point of the global grid (t within 1e-6 h of a point is on it)
    h_fixed = ctrl[C_H_FIXED]
    t_grid = (math.floor(t / h_fixed + 1e-6) + 1.0) * h_fixed
    if state[S_HCUR] < t_grid - t:
        t_new = t + state[S_HCUR]
    else:
        t_new = t_grid
    return t_new, t_new - t


@jit_loop
def fixed_step_accepts(err_norm):
    return True


@jit_loop
def fixed_step_judge(status, err_norm, h, h_proposed, state, ctrl, halvings):
    if status != 0:
        state[S_REJECTED] += 1
        if halvings >= MAX_HALVINGS:
            return GIVE_UP, status, halvings
        state[S_HCUR] = state[S_HCUR] * 0.5
        state[S_FSAL] = 0.0
        return RETRY, 0, halvings + 1
    return ACCEPT, 0, halvings


@jit_loop
def fixed_step_accepted(t, state, ctrl, halvings):
    """Back to the grid step once a halved step reaches a grid point."""
    if halvings > 0:
        h_fixed = ctrl[C_H_FIXED]
        if abs(t / h_fixed - math.floor(t / h_fixed + 0.5)) < 1e-6:
            state[S_HCUR] = h_fixed
            return 0
    return halvings
'''


@dataclasses.dataclass(frozen=True)
class Adaptive(Controller):
    """Error-controlled step: accept when the scaled RMS error estimate is at
    most 1, with tolerance ``atol * scale + rtol * |y|`` per state
    (``atol`` in metres for positions; the model scales velocities and
    voltages, see ``Model.state_scale``). The defaults are the default
    integrator's (``IntegratorSpec``: the benchmarked choice)."""

    kind: ClassVar[str] = "adaptive"
    needs_error_estimate: ClassVar[bool] = True
    rtol: float = param(5e-10, "-", "relative tolerance (adaptive)", 1e-15, 1.0)
    atol: float = param(5e-12, "m", "absolute tolerance on positions (adaptive)", 1e-18, 1.0)
    first_step: float = param(FIRST_STEP, "s", "first step tried", 1e-12, 1.0)
    min_step: float = param(1e-12, "s", "smallest step before the integrator gives up",
                            1e-16, 1.0)
    max_step: float = param(2e-3, "s", "largest adaptive step", 1e-9, 10.0)
    order: float = same_as(FixedStep, "order")

    def __post_init__(self):
        super().__post_init__()
        if self.min_step > self.max_step:
            raise ConfigError(f"{self.section}.min_step must not exceed max_step")

    def to_array(self) -> np.ndarray:
        ctrl = np.zeros(codes.N_CTRL)
        ctrl[codes.C_RTOL] = self.rtol
        ctrl[codes.C_ATOL] = self.atol
        ctrl[codes.C_SAFETY] = SAFETY
        ctrl[codes.C_FAC_MIN] = MIN_FACTOR
        ctrl[codes.C_FAC_MAX] = MAX_FACTOR
        ctrl[codes.C_H_MIN] = self.min_step
        ctrl[codes.C_H_MAX] = self.max_step
        ctrl[codes.C_H_FIXED] = self.first_step
        ctrl[codes.C_ORDER] = self.order
        return ctrl

    @classmethod
    def source(cls) -> str:
        return f'''
@jit_loop
def adaptive_start(state, ctrl):
    """The exponent of the optimal step factor, -1 / (error order + 1)."""
    return -1.0 / (ctrl[C_ERR_ORDER] + 1.0)


@jit_loop
def adaptive_propose(t, state, ctrl, exponent):
    h = min(state[S_H], ctrl[C_H_MAX])
    return t + h, h


@jit_loop
def adaptive_accepts(err_norm):
    return err_norm <= 1.0


@jit_loop
def adaptive_judge(status, err_norm, h, h_proposed, state, ctrl, exponent):
    if status != 0:
        err_norm = math.inf
        state[S_FSAL] = 0.0
    if not err_norm <= 1.0:
        state[S_REJECTED] += 1
        if status != 0:
            factor = {GUARD_FACTOR!r}
        else:
            factor = max(ctrl[C_FAC_MIN], ctrl[C_SAFETY] * err_norm ** exponent)
        state[S_H] = h * factor
        if state[S_H] < ctrl[C_H_MIN]:
            return GIVE_UP, status if status != 0 else ERROR_ESTIMATE, exponent
        return RETRY, 0, exponent
    if err_norm <= ctrl[C_ERR_SMALL]:
        # safety * err_norm ** exponent would be at least fac_max (no pow)
        factor = ctrl[C_FAC_MAX]
    else:
        factor = min(ctrl[C_FAC_MAX], ctrl[C_SAFETY] * err_norm ** exponent)
    # a step cut short (at a sample or the end time) does not shrink the next
    clipped = h < h_proposed * (1.0 - 1e-12)
    if clipped and factor >= 1.0:
        state[S_H] = max(h * factor, h_proposed)
    else:
        state[S_H] = h * factor
    return ACCEPT, 0, exponent


@jit_loop
def adaptive_accepted(t, state, ctrl, exponent):
    return exponent
'''


#: every controller kind: each has its loop in every kernel module
CONTROLLERS: tuple[type[Controller], ...] = (FixedStep, Adaptive)
