"""Integration methods: coefficient tables and the compiled functions that
use them. An explicit Runge-Kutta method is only its Butcher table.

To add a method: a :class:`Method` with its table (explicit RK: ``A, B, C``
and, for an embedded pair, ``E`` and a dense-output matrix ``P``), or its own
compiled step/dense functions with the signatures in ``kernels``; then an
entry in :data:`METHODS`. ``tests/test_integrators.py`` checks its order.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from . import kernels


@dataclasses.dataclass(frozen=True, eq=False)
class Method:
    name: str
    #: order of the solution
    order: int
    #: order of the embedded error estimate (0: none, fixed step only)
    error_order: int
    #: dense output between step ends (else steps are cut at sample times)
    has_dense: bool
    #: number of rows of the stage workspace
    stage_rows: int
    step_fn: Callable
    after_fn: Callable
    dense_fn: Callable
    tableau: tuple[Any, ...]
    #: stable on stiff problems (L-stable implicit or linearly implicit)
    stiff: bool = False
    summary: str = ""

    @property
    def adaptive_capable(self) -> bool:
        return self.error_order > 0


def _erk(name, order, A, B, C, E=None, P=None, fsal=False, summary=""):
    s = len(B)
    A = np.array(A, dtype=float)
    E_arr = np.zeros(s + 1) if E is None else np.array(E, dtype=float)
    P_arr = np.zeros((s + 1, 1)) if P is None else np.array(P, dtype=float)
    flags = np.array([1.0 if fsal else 0.0, 0.0 if E is None else 1.0])
    tab = (A, np.array(B, dtype=float), np.array(C, dtype=float), E_arr, P_arr, flags)
    return Method(name=name, order=order, error_order=0 if E is None else order - 1,
                  has_dense=P is not None, stage_rows=s + 1, step_fn=kernels.erk_step,
                  after_fn=kernels.erk_after_accept, dense_fn=kernels.erk_dense,
                  tableau=tab, summary=summary)


RK4 = _erk(
    "rk4", 4,
    A=[[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
    B=[1 / 6, 1 / 3, 1 / 3, 1 / 6], C=[0, 0.5, 0.5, 1],
    summary="classic fixed-step Runge-Kutta, order 4")

# Dormand-Prince 5(4) with Shampine's 4th-order dense output (coefficients
# as in scipy.integrate RK45).
DOPRI5 = _erk(
    "dopri5", 5,
    A=[[0, 0, 0, 0, 0, 0],
       [1 / 5, 0, 0, 0, 0, 0],
       [3 / 40, 9 / 40, 0, 0, 0, 0],
       [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
       [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
       [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0]],
    B=[35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
    C=[0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1],
    E=[-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40],
    P=[[1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
       [0, 0, 0, 0],
       [0, 131558114200 / 32700410799, -68118460800 / 10900136933,
        87487479700 / 32700410799],
       [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
       [0, 127303824393 / 49829197408, -318862633887 / 49829197408,
        701980252875 / 199316789632],
       [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
       [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]],
    fsal=True,
    summary="Dormand-Prince 5(4), embedded error estimate, 4th-order dense output")

_D = 1.0 / (2.0 + math.sqrt(2.0))
ROS23 = Method(
    name="rosenbrock23", order=2, error_order=2, has_dense=True, stage_rows=7,
    step_fn=kernels.ros23_step, after_fn=kernels.ros23_after_accept,
    dense_fn=kernels.ros23_dense, tableau=(np.array([_D, 6.0 + math.sqrt(2.0)]),),
    stiff=True,
    summary="L-stable Rosenbrock 2(3) (ode23s), finite-difference Jacobian, for stiff scenes")

METHODS: dict[str, Method] = {m.name: m for m in (RK4, DOPRI5, ROS23)}
