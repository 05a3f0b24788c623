"""The integrator object: owns time, state, step counting and status; the
method does the step, the controller chooses its size.

The arrays the compiled loop reads and writes (``state``, ``ctrl``, the
workspace) are the integrator's own: callers use its methods (a new fixed
step, a restart, the sample grid, the counters), and :mod:`.lanes` runs many
integrators in one call.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import codes
from ..codes import SAMPLE_COLUMNS
from ..model import Model
from ..params import ConfigError, Params, param, same_as
from . import kernels
from .control import FIRST_STEP, Adaptive, Controller, FixedStep
from .methods import METHODS, Method


@dataclasses.dataclass(frozen=True)
class IntegratorSpec(Params):
    """What a scene says about integration: method and its controller settings.

    The settings are the controllers' fields, declared once in
    ``control`` (``step`` and ``order`` of :class:`FixedStep`, the
    tolerances and ``max_step`` of :class:`Adaptive`, with their defaults).
    ``step`` is used by fixed-step integration (``rk4``, or ``dopri5`` with
    ``adaptive: false``); the tolerances by adaptive integration. The
    defaults are the one default integrator, the benchmarked choice
    (adaptive ``dop853``, rtol 5e-10, atol 5e-12 m, max_step 2 ms: 5e-10 m
    over the 120 s case-(a) sweep; docs/performance.md): the shipped scenes outside ``hard/`` carry no
    ``integrator`` block and use them; ``step`` is the default for a
    fixed-step method.
    """

    section = "integrator"
    method: str = param("dop853", "", "integration method", choices=tuple(METHODS))
    adaptive: bool = param(None, None, "error-controlled steps (default: when the method has an error estimate)")
    step: float = same_as(FixedStep, "step")
    rtol: float = same_as(Adaptive, "rtol")
    atol: float = same_as(Adaptive, "atol")
    max_step: float = same_as(Adaptive, "max_step")
    order: float = same_as(FixedStep, "order")

    def __post_init__(self):
        super().__post_init__()
        if self.adaptive not in (None, True, False):
            raise ConfigError(f"{self.section}.adaptive = {self.adaptive!r}: allowed values are true, false")
        if self.order != int(self.order):
            raise ConfigError(f"{self.section}.order = {self.order!r}: a whole number (0: the "
                              "method's own)")
        if self.adaptive and not METHODS[self.method].adaptive_capable:
            raise ConfigError(f"{self.section}.adaptive = true: method {self.method!r} has no error "
                              f"estimate; adaptive methods: "
                              f"{', '.join(m for m, v in METHODS.items() if v.adaptive_capable)}")

    @property
    def is_adaptive(self) -> bool:
        if self.adaptive is None:
            return METHODS[self.method].adaptive_capable
        return bool(self.adaptive)

    def controller(self) -> Controller:
        if self.is_adaptive:
            return Adaptive(rtol=self.rtol, atol=self.atol, max_step=self.max_step,
                            first_step=min(FIRST_STEP, self.max_step), order=self.order)
        return FixedStep(step=self.step, order=self.order)

    def label(self) -> str:
        order = f" order={int(self.order)}" if self.order else ""
        if self.is_adaptive:
            return f"{self.method} rtol={self.rtol:g} atol={self.atol:g}{order}"
        return f"{self.method} h={self.step:g}{order}"


@dataclasses.dataclass
class AdvanceResult:
    """What one call of the compiled loop did."""
    status: int          # guards.DONE, EVENT, FAILED, OUT_FULL, MAX_STEPS
    rows: int            # sample rows written
    event: int           # event code when status is EVENT
    fail_reason: int     # guard code (or guards.ERROR_ESTIMATE) when status is FAILED
    fail_time: float


class Integrator:
    """Integrates a :class:`Model` with a method and a step controller.

    The public methods own time, state and counters; the compiled kernels do
    the work. :meth:`step` takes exactly one step; :meth:`run_kernel` runs the
    compiled loop towards a time, writing samples on the global grid
    ``k * sample_period``.
    """

    def __init__(self, model: Model, method: Method | str, controller: Controller,
                 t0: float = 0.0, y0: np.ndarray | None = None) -> None:
        self.model = model
        self.method = METHODS[method] if isinstance(method, str) else method
        if controller.needs_error_estimate and not self.method.adaptive_capable:
            raise ConfigError(f"integrator.method = {self.method.name!r} has no error estimate; "
                              "use a fixed step")
        self.controller = controller
        n = model.n_states
        self.y = np.zeros(n) if y0 is None else np.array(y0, dtype=float)
        self.state = np.zeros(codes.N_STATE)
        self.state[codes.S_T] = t0
        self.ctrl = controller.to_array()
        self.state[codes.S_H] = self.ctrl[codes.C_H_FIXED]
        self.state[codes.S_HCUR] = self.state[codes.S_H]
        self.ctrl[codes.C_ERR_ORDER] = max(self.method.error_order, 1)
        if self.method.chooses_step:
            # the method sizes its steps: the controller's next step only bounds it
            self.ctrl[codes.C_ERR_SMALL] = 1.0
        elif self.ctrl[codes.C_SAFETY] > 0.0:
            # error norms at or below this give the largest growth (no pow)
            exponent = -1.0 / (self.ctrl[codes.C_ERR_ORDER] + 1.0)
            self.ctrl[codes.C_ERR_SMALL] = 0.5 * (self.ctrl[codes.C_FAC_MAX]
                                              / self.ctrl[codes.C_SAFETY]) ** (1.0 / exponent)
        self.ctrl[codes.C_HAS_DENSE] = 1.0 if self.method.has_dense else 0.0
        self._stages, self._work, self._mat = kernels.workspace(self.method, n, model)
        self._info = np.zeros(5)
        #: the compiled model and loop for this method (generated, cached on disk)
        self.kernels = kernels.build(model, self.method)
        #: the compiled loop of this controller, one trajectory and many
        self.loop = getattr(self.kernels, f"advance_loop_{controller.kind}")
        self.loop_lanes = getattr(self.kernels, f"advance_lanes_{controller.kind}"
                                  if self.method.lanes_width > 1
                                  else f"advance_ensemble_{controller.kind}")
        self.sample_period = 0.0

    @property
    def t(self) -> float:
        return float(self.state[codes.S_T])

    @property
    def steps(self) -> int:
        return int(self.state[codes.S_STEPS])

    @property
    def rejected(self) -> int:
        return int(self.state[codes.S_REJECTED])

    @property
    def rhs_calls(self) -> int:
        return int(self.state[codes.S_CALLS])

    @property
    def last_error_norm(self) -> float:
        """Scaled error estimate of the last accepted step (1: at tolerance;
        0 for methods without an estimate)."""
        return float(self.state[codes.S_ERR])

    @property
    def last_error(self) -> np.ndarray:
        """Error estimate vector of the last step taken (state units; zeros
        for methods without an estimate)."""
        return self._work[4].copy()

    def reset(self, t: float, y: np.ndarray) -> None:
        """Continue from ``(t, y)`` (first stage recomputed, step size kept)."""
        self.state[codes.S_T] = t
        self.y[:] = y
        self.invalidate()
        self.set_sample_period(self.sample_period)

    def restart(self, t: float, y: np.ndarray) -> None:
        """Start over from ``(t, y)`` as at the beginning: the step size back
        to the first step (after a failed step it is tiny: adaptive below
        the smallest step, so no step would be taken again)."""
        self.reset(t, y)
        self.state[codes.S_H] = self.ctrl[codes.C_H_FIXED]
        self.state[codes.S_HCUR] = self.ctrl[codes.C_H_FIXED]

    def set_fixed_step(self, h: float) -> None:
        """Fixed steps of ``h`` from now on (the grid ``j * h``; halving of a
        step that hits a guard still allowed ``MAX_HALVINGS`` times)."""
        if not isinstance(self.controller, FixedStep):
            raise TypeError(f"set_fixed_step: the integrator's controller is "
                             f"{type(self.controller).__name__}, not FixedStep")
        self.ctrl[codes.C_H_FIXED] = h
        self.ctrl[codes.C_H_MAX] = h
        self.ctrl[codes.C_H_MIN] = h / 2**codes.MAX_HALVINGS
        self.state[codes.S_H] = h
        self.state[codes.S_HCUR] = h

    def invalidate(self) -> None:
        """Inputs changed: the last stage can no longer serve as the next first."""
        self.state[codes.S_FSAL] = 0.0

    def set_sample_period(self, period: float) -> None:
        """Samples at the times ``k * period`` after the current time."""
        self.sample_period = float(period)
        if period > 0:
            self.state[codes.S_SAMPLE_K] = math.floor(self.t / period + 1e-9) + 1.0

    def continue_samples(self, other: Integrator) -> None:
        """Take over ``other``'s sample grid where it stands (a switch of
        method: the next sample is the one ``other`` would have written)."""
        self.sample_period = other.sample_period
        self.state[codes.S_SAMPLE_K] = other.state[codes.S_SAMPLE_K]

    def skip_samples(self, t_end: float) -> np.ndarray:
        """The sample times from the next one up to ``t_end``, and the grid
        moved past them (samples the caller fills itself: a held state)."""
        times = []
        period = self.sample_period
        if period > 0:
            k = self.state[codes.S_SAMPLE_K]
            while k * period <= t_end + codes.TIME_EPS:
                times.append(k * period)
                k += 1
            self.state[codes.S_SAMPLE_K] = k
        return np.array(times, dtype=float)

    def sample_rows(self, t_end: float) -> int:
        """Rows enough for the samples up to ``t_end``."""
        if self.sample_period > 0 and math.isfinite(t_end):
            return max(2, int(math.floor(t_end / self.sample_period) - self.state[codes.S_SAMPLE_K]) + 3)
        return 2

    def sample_buffer(self, t_end: float) -> np.ndarray:
        return np.zeros((self.sample_rows(t_end), len(SAMPLE_COLUMNS)))

    @property
    def workspace(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled loop's stage rows, scratch rows and matrices (kept
        between calls: the last stage is the next step's first)."""
        return self._stages, self._work, self._mat

    @staticmethod
    def result_of(info: np.ndarray) -> AdvanceResult:
        """What a call of the compiled loop reported in its ``info`` row."""
        return AdvanceResult(int(info[0]), int(info[1]), int(info[2]), int(info[3]),
                             float(info[4]))

    def run_kernel(self, t_end: float, inputs, exact: bool, out: np.ndarray,
                   max_steps: int = 0) -> AdvanceResult:
        """One call of the compiled loop (see :data:`kernels.advance_loop_doc`);
        ``max_steps``: stop after that many accepted steps (0: no limit)."""
        u = inputs
        self.ctrl[codes.C_MAX_STEPS] = max_steps
        self.loop(self.y, self.state, self.ctrl, self.model.state_scale, u, float(t_end),
                  bool(exact), self.sample_period, out, self._stages, self._work, self._mat,
                  self._info)
        return self.result_of(self._info)

    def step(self, inputs) -> AdvanceResult:
        """Take exactly one accepted step (or report why it failed)."""
        out = np.zeros((0, len(SAMPLE_COLUMNS)))
        saved = self.sample_period
        self.sample_period = 0.0
        try:
            return self.run_kernel(math.inf, inputs, False, out, max_steps=1)
        finally:
            self.sample_period = saved
