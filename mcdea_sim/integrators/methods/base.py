"""What a method is to the rest of the integrators, and source shared by methods.

A :class:`Method` carries its properties (order, error estimate, dense
output, workspace) and ``source(n)``, the generated source of the five
functions the stepping loop calls (see ``integrators.kernels``)::

    step(t, y, h, u, y_new, err, K, fsal_valid, work, mat) -> (status, rhs_calls)
    after(K) -> fsal_valid
    error_norm(err, y, y_new, scale, atol, rtol, K, h) -> float
    dense_prepare(t, y, y_new, h, u, K, work) -> (status, rhs_calls)
    dense_eval(y, y_new, h, K, theta, out)

A method that chooses its own step size (``taylor``: from the size of its
series) also defines ``choose`` (see ``kernels``); the others get one that
keeps the controller's step. A method whose code depends on the model's
right-hand side (not only on the number of states) gives ``model_source``
and ``workspace_shape`` instead of relying on ``source(n)`` and
``stage_rows``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable


@dataclasses.dataclass(frozen=True, eq=False)
class Method:
    name: str
    #: order of the solution
    order: int
    #: order of the embedded error estimate (0: none, fixed step only)
    error_order: int
    #: dense output between step ends (else steps are cut at sample times)
    has_dense: bool
    #: number of rows of the stage workspace ``K``
    stage_rows: int
    #: ``source(n)`` -> source of step, after, error_norm, dense_prepare, dense_eval
    source: Callable[[int], str]
    #: stable on stiff problems (L-stable implicit or linearly implicit)
    stiff: bool = False
    #: uses the ``mat`` workspace (n x n matrices)
    needs_matrix: bool = False
    #: inline the right-hand side into the step (for code with few call sites:
    #: faster, but every site is compiled again)
    inline_rhs: bool = True
    #: right-hand side evaluations per accepted step (FSAL counted once)
    evaluations: int = 0
    #: coefficients: explicit RK ``(A, B, C, E, P, flags)`` (``flags``: fsal,
    #: has an error estimate); read by ``stability`` for the stability function
    tableau: tuple = ()
    #: order of the dense output's global error (0: no dense output)
    dense_order: int = 0
    summary: str = ""
    #: ``model_source(model)`` -> the source of the five functions (and
    #: ``choose``) for that model; None: ``source(n)``
    model_source: Callable | None = None
    #: ``workspace_shape(model)`` -> shape of ``K``; None: ``(stage_rows, n)``
    workspace_shape: Callable | None = None
    #: sizes its own steps (its ``choose`` may shorten the controller's step)
    chooses_step: bool = False
    #: lanes an ensemble advances in lockstep (> 1: the method's source has
    #: ``choose_begin``, ``choose_end``, ``lanes_series``, ``step_start``,
    #: ``taylor_signals``, ``lanes_point``, ``lanes_inputs``, ``step_finish`` and
    #: ``INFO_ROW``,
    #: see ``kernels.LANES_SOURCE``)
    lanes_width: int = 1

    @property
    def adaptive_capable(self) -> bool:
        return self.error_order > 0


def lit(x: float) -> str:
    """A float as a source literal that reads back to the same value."""
    return repr(float(x))


#: scaled RMS norm of the error estimate (1: at tolerance)
RMS_ERROR_NORM = """
@jit_kernel
def error_norm(err, y, y_new, scale, atol, rtol, K, h):
    acc = 0.0
    for m in range(N_STATES):
        tol = atol * scale[m] + rtol * max(abs(y[m]), abs(y_new[m]))
        acc += (err[m] / tol) ** 2
    return math.sqrt(acc / N_STATES)
"""

#: no dense output: linear interpolation (never used for samples: steps are
#: cut at sample times)
NO_DENSE = """
@jit_kernel
def dense_prepare(t, y, y_new, h, u, K, work):
    return 0, 0


@jit_kernel
def dense_eval(y, y_new, h, K, theta, out):
    for m in range(N_STATES):
        out[m] = y[m] + theta * (y_new[m] - y[m])
"""
