"""Integration methods: coefficient tables and the code generated from them.

An explicit Runge-Kutta method is only its Butcher table: :func:`erk`
generates its step, error norm and dense output as straight-line source
with the coefficients as literals and zero terms left out; ``kernels``
compiles that source together with the model and the stepping loop.

To add a method: an :class:`ERKTable` (``A, B, C`` and, for an embedded
pair, ``E`` and a dense-output matrix ``P``) passed to :func:`erk`, or a
:class:`Method` whose ``source(n)`` returns the five functions listed in
``kernels`` (see :func:`_ros23_source`); then an entry in :data:`METHODS`.
``tests/test_integrators.py`` checks the order of every entry.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from . import dop853_table as _dop853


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

    @property
    def adaptive_capable(self) -> bool:
        return self.error_order > 0


def _lit(x: float) -> str:
    return repr(float(x))


def _combination(coefficients: Sequence[float], rows: Sequence[int] | None = None) -> str:
    """``c0 * K[0, m] + c2 * K[2, m] + ...`` without the zero terms."""
    rows = range(len(coefficients)) if rows is None else rows
    terms = []
    for j, c in zip(rows, coefficients):
        if c == 0.0:
            continue
        terms.append(f"K[{j}, m]" if c == 1.0 else f"{_lit(c)} * K[{j}, m]")
    return " + ".join(terms) if terms else "0.0"


def _time(c: float) -> str:
    if c == 0.0:
        return "t"
    if c == 1.0:
        return "t + h"
    return f"t + {_lit(c)} * h"


def _stage_loop(stages: Sequence[tuple[int, list[str], float]], first: str = "0") -> list[str]:
    """A loop over stages with ONE call of ``rhs``: each branch computes the
    stage state, the call follows. (The right-hand side is inlined at its
    call sites; one site keeps the compiled code and compile time small.)

    ``stages``: ``(row of K, lines computing `stage`, c)`` in order.
    """
    lines = [f"    for i in range({first}, {len(stages)}):"]
    for j, (row, body, c) in enumerate(stages):
        lines.append(f"        {'if' if j == 0 else 'elif'} i == {j}:")
        lines += [f"            {line}" for line in body]
        lines += [f"            row = {row}", f"            c = {_lit(c)}"]
    lines += ["        status = rhs(t + c * h, stage, u, K[row])",
              "        calls += 1",
              "        if status != 0:",
              "            return status, calls"]
    return lines


def _stage_body(a_row: Sequence[float]) -> list[str]:
    return ["for m in range(N_STATES):",
            f"    stage[m] = y[m] + h * ({_combination(a_row)})"]


@dataclasses.dataclass(frozen=True)
class ERKTable:
    """Butcher table of an explicit Runge-Kutta method (``s`` stages).

    ``E`` (length ``s + 1``): error-estimate weights on the stages and on
    ``f(t + h, y_new)`` (stage row ``s``). ``P`` (``s + 1`` rows): dense
    output ``y0 + h sum_i K_i sum_p P[i, p] theta^(p+1)``. ``fsal``:
    ``f(t + h, y_new)`` is the next step's first stage.
    """
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E: np.ndarray | None = None
    P: np.ndarray | None = None
    fsal: bool = False


def _erk_step_source(tab: ERKTable, with_last: bool) -> list[str]:
    s = len(tab.B)
    stages = [(0, ["for m in range(N_STATES):", "    stage[m] = y[m]"], 0.0)]
    stages += [(i, _stage_body(tab.A[i, :i]), tab.C[i]) for i in range(1, s)]
    new_state = ["for m in range(N_STATES):",
                 f"    y_new[m] = y[m] + h * ({_combination(tab.B)})"]
    if with_last:
        stages.append((s, new_state + ["for m in range(N_STATES):", "    stage[m] = y_new[m]"],
                       1.0))
    lines = ["@jit_kernel",
             "def step(t, y, h, u, y_new, err, K, fsal_valid, work, mat):",
             "    calls = 0",
             "    stage = work[0]",
             "    first = 1 if fsal_valid != 0.0 else 0"]
    lines += _stage_loop(stages, first="first")
    if not with_last:
        lines += [f"    {line}" for line in new_state]
    if tab.E is not None:
        lines += ["    for m in range(N_STATES):",
                  f"        err[m] = h * ({_combination(tab.E)})"]
    lines.append("    return 0, calls")
    return lines


def _after_source(s: int, fsal: bool) -> list[str]:
    if not fsal:
        return ["@jit_kernel", "def after(K):", "    return 0.0"]
    return ["@jit_kernel", "def after(K):",
            "    for m in range(N_STATES):",
            f"        K[0, m] = K[{s}, m]",
            "    return 1.0"]


RMS_ERROR_NORM = """
@jit_kernel
def error_norm(err, y, y_new, scale, atol, rtol, K, h):
    acc = 0.0
    for m in range(N_STATES):
        tol = atol * scale[m] + rtol * max(abs(y[m]), abs(y_new[m]))
        acc += (err[m] / tol) ** 2
    return math.sqrt(acc / N_STATES)
"""

NO_DENSE = """
@jit_kernel
def dense_prepare(t, y, y_new, h, u, K, work):
    return 0, 0


@jit_kernel
def dense_eval(y, y_new, h, K, theta, out):
    for m in range(N_STATES):
        out[m] = y[m] + theta * (y_new[m] - y[m])
"""


def _poly_dense_source(P: np.ndarray) -> str:
    lines = ["", "@jit_kernel", "def dense_prepare(t, y, y_new, h, u, K, work):", "    return 0, 0",
             "", "", "@jit_kernel", "def dense_eval(y, y_new, h, K, theta, out):"]
    weights = []
    rows = []
    for i, row in enumerate(P):
        if not np.any(row):
            continue
        # Horner form of sum_p row[p] theta^(p+1)
        poly = _lit(row[-1])
        for c in row[-2::-1]:
            poly = f"({_lit(c)} + theta * {poly})"
        lines.append(f"    q{i} = theta * {poly}")
        weights.append(f"q{i}")
        rows.append(i)
    terms = " + ".join(f"{w} * K[{i}, m]" for w, i in zip(weights, rows))
    lines += ["    for m in range(N_STATES):", f"        out[m] = y[m] + h * ({terms})"]
    return "\n".join(lines) + "\n"


def erk(name: str, order: int, tab: ERKTable, summary: str = "", dense_order: int = 0) -> Method:
    """A :class:`Method` from a Butcher table (generated straight-line code)."""
    s = len(tab.B)
    with_last = tab.E is not None or tab.fsal
    has_dense = tab.P is not None

    def source(n: int) -> str:
        parts = ["\n".join(_erk_step_source(tab, with_last)), "",
                 "\n".join(_after_source(s, tab.fsal)), RMS_ERROR_NORM,
                 _poly_dense_source(tab.P) if has_dense else NO_DENSE]
        return "\n".join(parts)

    evaluations = s + (1 if with_last else 0) - (1 if tab.fsal else 0)
    return Method(name=name, order=order, error_order=0 if tab.E is None else order - 1,
                  has_dense=has_dense, stage_rows=s + 1, source=source,
                  evaluations=evaluations, tableau=_tableau_tuple(tab), summary=summary,
                  dense_order=dense_order if has_dense else 0)


def _tableau_tuple(tab: ERKTable) -> tuple:
    s = len(tab.B)
    E = np.zeros(s + 1) if tab.E is None else tab.E
    P = np.zeros((s + 1, 1)) if tab.P is None else tab.P
    flags = np.array([1.0 if tab.fsal else 0.0, 0.0 if tab.E is None else 1.0])
    return (tab.A, tab.B, tab.C, E, P, flags)


# ---- the methods -------------------------------------------------------------
def _table(A, B, C, E=None, P=None, fsal=False) -> ERKTable:
    return ERKTable(np.array(A, dtype=float), np.array(B, dtype=float), np.array(C, dtype=float),
                    None if E is None else np.array(E, dtype=float),
                    None if P is None else np.array(P, dtype=float), fsal)


# fsal: f(t + h, y_new) is evaluated (and reused as the next first stage, so
# it costs nothing), so a step that ends past a physical limit is rejected
# and halved instead of accepted.
RK4 = erk("rk4", 4, _table(
    A=[[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
    B=[1 / 6, 1 / 3, 1 / 3, 1 / 6], C=[0, 0.5, 0.5, 1], fsal=True),
    summary="classic fixed-step Runge-Kutta, order 4")

# Dormand-Prince 5(4) with Shampine's 4th-order dense output (coefficients
# as in scipy.integrate RK45).
DOPRI5 = erk("dopri5", 5, _table(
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
    fsal=True),
    summary="Dormand-Prince 5(4), embedded error estimate, 4th-order dense output",
    dense_order=4)


# Dormand-Prince 8(5,3) as in Hairer's DOP853 (coefficients from
# scipy.integrate._ivp.dop853_coefficients): 12 stages plus f(t + h, y_new)
# (FSAL), errors of order 5 and 3 combined as in Hairer's code, 7th-order
# dense output from 3 extra stages, evaluated only in steps that hold a sample.
_D853_STAGES = _dop853.N_STAGES            # 12
_D853_DENSE_ROW = _D853_STAGES + 4          # first row of the 7 interpolant rows F
_D853 = _table(A=_dop853.A[:_D853_STAGES, :_D853_STAGES], B=_dop853.B,
               C=_dop853.C[:_D853_STAGES], E=_dop853.E5, fsal=True)


def _dop853_source(n: int) -> str:
    s = _D853_STAGES
    lines = ["\n".join(_erk_step_source(_D853, with_last=True)), "",
             "\n".join(_after_source(s, True)), ""]
    lines += ["@jit_kernel",
              "def error_norm(err, y, y_new, scale, atol, rtol, K, h):",
              "    e5 = 0.0",
              "    e3 = 0.0",
              "    for m in range(N_STATES):",
              "        tol = atol * scale[m] + rtol * max(abs(y[m]), abs(y_new[m]))",
              f"        a5 = ({_combination(_dop853.E5)}) / tol",
              f"        a3 = ({_combination(_dop853.E3)}) / tol",
              "        e5 += a5 * a5",
              "        e3 += a3 * a3",
              "    if e5 == 0.0 and e3 == 0.0:",
              "        return 0.0",
              "    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * N_STATES)",
              "", ""]
    F = _D853_DENSE_ROW
    lines += ["@jit_kernel", "def dense_prepare(t, y, y_new, h, u, K, work):",
              "    calls = 0", "    stage = work[0]"]
    lines += _stage_loop([(i, _stage_body(_dop853.A[i, :i]), _dop853.C[i])
                          for i in range(s + 1, s + 4)])
    lines += ["    for m in range(N_STATES):",
              "        delta = y_new[m] - y[m]",
              f"        K[{F}, m] = delta",
              f"        K[{F + 1}, m] = h * K[0, m] - delta",
              f"        K[{F + 2}, m] = 2.0 * delta - h * (K[{s}, m] + K[0, m])"]
    for j, row in enumerate(_dop853.D):
        lines.append(f"        K[{F + 3 + j}, m] = h * ({_combination(row)})")
    lines += ["    return 0, calls", "", "",
              "@jit_kernel", "def dense_eval(y, y_new, h, K, theta, out):",
              "    x = theta", "    w = 1.0 - theta",
              "    for m in range(N_STATES):",
              f"        acc = K[{F + 6}, m] * x",
              f"        acc = (acc + K[{F + 5}, m]) * w",
              f"        acc = (acc + K[{F + 4}, m]) * x",
              f"        acc = (acc + K[{F + 3}, m]) * w",
              f"        acc = (acc + K[{F + 2}, m]) * x",
              f"        acc = (acc + K[{F + 1}, m]) * w",
              f"        acc = (acc + K[{F}, m]) * x",
              "        out[m] = y[m] + acc", ""]
    return "\n".join(lines)


DOP853 = Method(
    name="dop853", order=8, error_order=7, has_dense=True, stage_rows=_D853_DENSE_ROW + 7,
    source=_dop853_source, evaluations=_D853_STAGES, tableau=_tableau_tuple(_D853), dense_order=7,
    summary="Dormand-Prince 8(5,3) (Hairer's DOP853), 7th-order dense output")


# ---- Rosenbrock (Shampine & Reichelt's ode23s) ---------------------------
_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)

_ROS23_SOURCE = '''
@jit_kernel
def lu_solve_inplace(M, b):
    """Solve M x = b (Gaussian elimination, partial pivoting); M and b are
    destroyed, x is left in b."""
    for col in range(N_STATES):
        pivot = col
        best = abs(M[col, col])
        for r in range(col + 1, N_STATES):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                pivot = r
        if pivot != col:
            for c in range(N_STATES):
                tmp = M[col, c]
                M[col, c] = M[pivot, c]
                M[pivot, c] = tmp
            tmp = b[col]
            b[col] = b[pivot]
            b[pivot] = tmp
        diag = M[col, col]
        for r in range(col + 1, N_STATES):
            factor = M[r, col] / diag
            if factor != 0.0:
                for c in range(col, N_STATES):
                    M[r, c] -= factor * M[col, c]
                b[r] -= factor * b[col]
    for r in range(N_STATES - 1, -1, -1):
        acc = b[r]
        for c in range(r + 1, N_STATES):
            acc -= M[r, c] * b[c]
        b[r] = acc / M[r, r]


@jit_kernel
def solve_w(W, rhs_vec, out, mat_copy):
    for i in range(N_STATES):
        for j in range(N_STATES):
            mat_copy[i, j] = W[i, j]
        out[i] = rhs_vec[i]
    lu_solve_inplace(mat_copy, out)


@jit_kernel
def step(t, y, h, u, y_new, err, K, fsal_valid, work, mat):
    """One step of the L-stable Rosenbrock pair of order 2(3) (MATLAB's ode23s).
    Jacobian and time derivative by forward differences.
    K rows: F0, k1, F1, k2, F2, k3, T; mat: W and a copy."""
    d = ROS_D
    e32 = ROS_E32
    calls = 0
    F0 = K[0]
    status = rhs(t, y, u, F0)
    calls += 1
    if status != 0:
        return status, calls
    ypert = work[0]
    fpert = work[1]
    tmp = work[2]
    W = mat[0]
    Wc = mat[1]
    for j in range(N_STATES):
        for m in range(N_STATES):
            ypert[m] = y[m]
        delta = math.sqrt(2.2e-16) * max(abs(y[j]), 1e-6)
        ypert[j] = y[j] + delta
        status = rhs(t, ypert, u, fpert)
        calls += 1
        if status != 0:
            ypert[j] = y[j] - delta
            status = rhs(t, ypert, u, fpert)
            calls += 1
            if status != 0:
                return status, calls
            delta = -delta
        for m in range(N_STATES):
            W[m, j] = -h * d * (fpert[m] - F0[m]) / delta
        W[j, j] += 1.0
    dt = math.sqrt(2.2e-16) * max(abs(t), 1e-3)
    T = K[6]
    status = rhs(t + dt, y, u, T)
    calls += 1
    if status != 0:
        return status, calls
    for m in range(N_STATES):
        T[m] = (T[m] - F0[m]) / dt
    k1 = K[1]
    for m in range(N_STATES):
        tmp[m] = F0[m] + h * d * T[m]
    solve_w(W, tmp, k1, Wc)
    for m in range(N_STATES):
        ypert[m] = y[m] + 0.5 * h * k1[m]
    F1 = K[2]
    status = rhs(t + 0.5 * h, ypert, u, F1)
    calls += 1
    if status != 0:
        return status, calls
    k2 = K[3]
    for m in range(N_STATES):
        tmp[m] = F1[m] - k1[m]
    solve_w(W, tmp, k2, Wc)
    for m in range(N_STATES):
        k2[m] += k1[m]
        y_new[m] = y[m] + h * k2[m]
    F2 = K[4]
    status = rhs(t + h, y_new, u, F2)
    calls += 1
    if status != 0:
        return status, calls
    k3 = K[5]
    for m in range(N_STATES):
        tmp[m] = F2[m] - e32 * (k2[m] - F1[m]) - 2.0 * (k1[m] - F0[m]) + h * d * T[m]
    solve_w(W, tmp, k3, Wc)
    for m in range(N_STATES):
        err[m] = h / 6.0 * (k1[m] - 2.0 * k2[m] + k3[m])
    return 0, calls


@jit_kernel
def after(K):
    return 0.0


@jit_kernel
def dense_prepare(t, y, y_new, h, u, K, work):
    return 0, 0


@jit_kernel
def dense_eval(y, y_new, h, K, theta, out):
    d = ROS_D
    a = theta * (1.0 - theta) / (1.0 - 2.0 * d)
    b = theta * (theta - 2.0 * d) / (1.0 - 2.0 * d)
    for m in range(N_STATES):
        out[m] = y[m] + h * (a * K[1, m] + b * K[3, m])
'''


def _ros23_source(n: int) -> str:
    return f"ROS_D = {_D!r}\nROS_E32 = {_E32!r}\n" + _ROS23_SOURCE + RMS_ERROR_NORM


ROS23 = Method(
    name="rosenbrock23", order=2, error_order=2, has_dense=True, stage_rows=7,
    source=_ros23_source, stiff=True, needs_matrix=True, evaluations=0, inline_rhs=False,
    tableau=(np.array([_D, _E32]),), dense_order=2,
    summary="L-stable Rosenbrock 2(3) (ode23s), finite-difference Jacobian, for stiff scenes")

METHODS: dict[str, Method] = {m.name: m for m in (RK4, DOPRI5, DOP853, ROS23)}
