"""Taylor's method generated from the effects: the solution's own series.

At every step the Taylor coefficients of the solution through the current
point are computed to order ``p`` by automatic differentiation of the
right-hand side (``integrators.taylor_series``: each effect's code, read
from the model's generated source, becomes the recurrences of its series);
the step is the series summed at ``h``. No stages: one pass over the
right-hand side's operations per order.

- Order: ``p = ceil(-ln(rtol) / 2 + 1)`` (between :data:`MIN_ORDER` and
  :data:`MAX_ORDER`), as Jorba and Zou (2005) and heyoka choose it; with
  fixed steps :data:`FIXED_ORDER`.
- Step size (adaptive): ``h = SAFETY * min_j (1 / |x_j|_w)^(1/j)`` over the
  last two orders ``j = p - 1, p``, in the controller's weighted norm
  ``|x|_w = max_m |x_m| / (atol scale_m + rtol |y_m|)``: the last terms of
  the series at ``h`` are at the tolerance. The step is also cut at the next
  break of a drive signal (a step, a ramp's corner: a series does not cross
  it) and by the controller's ``max_step``; the adaptive controller only
  bounds it. The error estimate reported is the last term of the series.
- Guards: a step whose end state trips a guard of the right-hand side is
  rejected and shrunk, as for the Runge-Kutta methods.
- Dense output: the series itself, at every sample inside a step (no extra
  evaluations).

Effects that are not smooth functions of the state (``contact``,
``tension_only``, ``amplifier``) have no series: ``taylor`` refuses a scene
that enables one (use ``dop853``).
"""

from __future__ import annotations

import math
import re

import numpy as np

from ... import codes as guard_codes
from .base import RMS_ERROR_NORM, Method

#: lowest and highest order of the series
MIN_ORDER = 4
MAX_ORDER = 20
#: order of fixed-step Taylor integration
FIXED_ORDER = 8
#: step safety factor on the radius the last two terms give
SAFETY = 0.9
#: lanes of an ensemble whose series are computed together (AVX2: 4 doubles)
LANES_WIDTH = 4


def order_for(rtol: float) -> int:
    """The series order for relative tolerance ``rtol`` (Jorba and Zou)."""
    return max(MIN_ORDER, min(MAX_ORDER, math.ceil(-math.log(rtol) / 2.0 + 1.0)))


def _program(model):
    from .. import taylor_series  # numba and llvmlite: only when a series is built
    try:
        return taylor_series.program(model)
    except taylor_series.TaylorUnsupported as exc:
        names = ", ".join(getattr(model, "effect_names", ()) or ())
        raise taylor_series.TaylorUnsupported(
            f"integrator.method = 'taylor': the right-hand side has no Taylor series ({exc}); "
            f"effects {names}; use dop853 for scenes with contact, tension_only or "
            "amplifier") from None


#: layouts by the model's source and the helpers it calls (reading the source
#: takes milliseconds; a campaign makes thousands of integrators of one model)
_LAYOUTS: dict[tuple, tuple] = {}


def _layout(model):
    """(program, IR spec, names of its order-0 numbers, rows of K, the inputs
    order 0 reads): K's rows are the series, one of bookkeeping, the order-0
    numbers, and (for lanes) the inputs read by order 0."""
    namespace = getattr(model, "namespace", None) or {}
    key = (model.source, int(model.n_states),
           tuple(sorted((k, id(v)) for k, v in namespace.items())))
    if key not in _LAYOUTS:
        from .. import taylor_ir  # numba and llvmlite: only when a series is built
        prog = _program(model)
        spec, names = taylor_ir.spec_of(prog)
        columns = MAX_ORDER + 1
        z_rows = -(-len(names) // columns)
        inputs = sorted({int(i) for i in re.findall(r"\bu\[(\d+)\]", "\n".join(prog.order0))})
        u_rows = -(-len(inputs) // columns)
        _LAYOUTS[key] = (prog, spec, names, prog.n_rows + 1 + z_rows + u_rows, inputs)
    return _LAYOUTS[key]


def workspace_shape(model) -> tuple[int, int]:
    """``K``: rows of the series (only the states' are written), one of
    bookkeeping (order, guard met) and the order-0 numbers of the higher
    orders, by orders 0..MAX_ORDER."""
    return (_layout(model)[3], MAX_ORDER + 1)


def model_source(model) -> str:
    prog, spec, names, _rows, inputs = _layout(model)
    info = prog.n_rows           # bookkeeping: [order, guard met, t of order 0, its order]
    z_row = info + 1
    columns = MAX_ORDER + 1
    u_row = z_row + -(-len(names) // columns)
    u_slots = {index: divmod(j, columns) for j, index in enumerate(inputs)}
    u_slots = {index: (u_row + r, c) for index, (r, c) in u_slots.items()}
    codes = {name.upper(): code for code, name in guard_codes.NAMES.items()}
    outputs = [out.name for out in prog.outputs]
    point = (f"make_point({prog.order0!r}, {outputs!r}, {names!r}, {z_row}, {MAX_ORDER}, "
             f"CODES, {{width}}, {prog.time_row}, {{slots}})")
    signals = [f"signal_series(t, u, {side}, T, {row}, order)" for row, side in prog.signals]
    if prog.time_row >= 0:
        signals.append(f"T[{prog.time_row}, 0] = t")
    lines = [("from mcdea_sim.integrators.taylor_series import fma, signal_next_break, "
              "signal_series"),
             "from mcdea_sim.integrators.taylor_ir import make_point, make_series", "",
             f"CODES = {codes!r}",
             f"INFO_ROW = {info}",
             f"TAYLOR_SPEC = {spec!r}",
             f"taylor_series_ir = make_series(TAYLOR_SPEC, {MAX_ORDER}, {z_row})",
             f"lanes_series = make_series(TAYLOR_SPEC, {MAX_ORDER}, {z_row}, {LANES_WIDTH})",
             f"taylor_point_ir = {point.format(width=1, slots=None)}",
             f"lanes_point = {point.format(width=LANES_WIDTH, slots=u_slots)}", "",
             "@jit_kernel",
             "def lanes_inputs(TV, u, w):",
             "    \"\"\"The inputs order 0 reads, of lane w, into the group's TV.\"\"\"",
             *[f"    TV[{r}, {c}, w] = u[{index}]" for index, (r, c) in u_slots.items()],
             "    return 0", "",
             "@jit_kernel",
             "def taylor_signals(t, u, T, order):",
             "    \"\"\"The signals' series (and the time) at t into their rows of T.\"\"\"",
             *[f"    {line}" for line in signals or ["pass"]], "",
             "",
             "@jit_kernel",
             "def taylor_order0(t, y, u, T, order):",
             "    taylor_signals(t, u, T, order)",
             "    return int(taylor_point_ir(T, y, u))", "",
             _STEP_SOURCE.replace("INFO", str(info)).replace("FIXED_ORDER", str(FIXED_ORDER))
             .replace("MIN_ORDER", str(MIN_ORDER)).replace("MAX_ORDER", str(MAX_ORDER))
             .replace("SAFETY", repr(SAFETY)).replace("RMS_ERROR_NORM_SOURCE", RMS_ERROR_NORM)]
    return "\n".join(lines)


#: the method's functions around the series (INFO: row of bookkeeping in K:
#: order, guard met at the last end point, time and order of the order-0
#: values in K)
_STEP_SOURCE = '''
@jit_kernel
def taylor_order(ctrl):
    if ctrl[C_ORDER] > 0.0:
        return max(2, min(MAX_ORDER, int(ctrl[C_ORDER])))
    rtol = ctrl[C_RTOL]
    if rtol <= 0.0:
        return FIXED_ORDER
    return max(MIN_ORDER, min(MAX_ORDER, math.ceil(-math.log(rtol) / 2.0 + 1.0)))


@jit_kernel
def taylor_point(t, y, u, K, order):
    """Order 0 at (t, y): the guards there, and what the series needs."""
    status = taylor_order0(t, y, u, K, order)
    K[INFO, 2] = t if status == 0 else math.nan
    K[INFO, 3] = order
    return status


@jit_kernel
def choose_begin(t, y, u, K, fsal_valid, ctrl):
    """The first part of ``choose``: the order, and order 0 at (t, y) unless
    the last step's end left it. Returns (status, order, calls)."""
    order = taylor_order(ctrl)
    K[INFO, 0] = order
    if fsal_valid == 0.0 or K[INFO, 2] != t or K[INFO, 3] != order:
        return taylor_point(t, y, u, K, order), order, 1
    return 0, order, 0


@jit_kernel
def choose_end(t, y, h, u, K, work, scale, ctrl, order):
    """The last part of ``choose``, once the series is in K: (status, step);
    status ERROR_ESTIMATE when the series allows no step of at least the
    controller's smallest (a singularity ahead: magnets about to collide)."""
    rtol = ctrl[C_RTOL]
    if rtol <= 0.0:
        return 0, h
    atol = ctrl[C_ATOL]
    for m in range(N_STATES):
        work[1, m] = 1.0 / (atol * scale[m] + rtol * abs(y[m]))
    # log of the radius the last two terms allow: min_j -log(|x_j|_w) / j
    log_radius = math.inf
    for j in range(order - 1, order + 1):
        norm = 0.0
        for m in range(N_STATES):
            w = abs(K[m, j]) * work[1, m]
            if w > norm:
                norm = w
        if norm > 0.0:
            log_radius = min(log_radius, -math.log(norm) / j)
    own = ctrl[C_H_MAX]
    if log_radius < math.inf:
        own = min(own, SAFETY * math.exp(log_radius))
    if K[INFO, 1] != 0.0 and h < own:
        # the last step tried here met a guard: the controller's shrunk step
        own = h
    if not own >= ctrl[C_H_MIN]:
        return ERROR_ESTIMATE, own
    for side in range(2):
        brk = signal_next_break(t, u, side)
        if brk - t < own and brk - t > TIME_EPS:
            own = brk - t
    return 0, own


@jit_kernel
def choose(t, y, h, u, K, fsal_valid, work, scale, ctrl):
    status, order, calls = choose_begin(t, y, u, K, fsal_valid, ctrl)
    if status != 0:
        return status, h, calls
    taylor_series_ir(K, order)
    status, own = choose_end(t, y, h, u, K, work, scale, ctrl, order)
    return status, own, calls


@jit_kernel
def step_start(y, h, y_new, err, K):
    """The series summed at h (and its last term, the error estimate)."""
    order = int(K[INFO, 0])
    hp = h
    for k in range(1, order):
        hp *= h
    for m in range(N_STATES):
        acc = K[m, order]
        for k in range(order - 1, 0, -1):
            acc = fma(acc, h, K[m, k])
        y_new[m] = fma(acc, h, y[m])
        # the last term of the series: the size of what was left out
        err[m] = K[m, order] * hp
    return order


@jit_kernel
def step_finish(t_end, K, status, order):
    """Book-keeping of order 0 at the end of a step (see taylor_point)."""
    K[INFO, 2] = t_end if status == 0 else math.nan
    K[INFO, 3] = order
    K[INFO, 1] = 1.0 if status != 0 else 0.0


@jit_kernel
def step(t, y, h, u, y_new, err, K, fsal_valid, work, mat):
    order = step_start(y, h, y_new, err, K)
    # order 0 at the end of the step: its guards (as a Runge-Kutta stage
    # would meet them), and the next step's start if this one is accepted
    status = taylor_order0(t + h, y_new, u, K, order)
    step_finish(t + h, K, status, order)
    return status, 1


@jit_kernel
def after(K):
    return 1.0

RMS_ERROR_NORM_SOURCE

@jit_kernel
def dense_prepare(t, y, y_new, h, u, K, work):
    return 0, 0


@jit_kernel
def dense_eval(y, y_new, h, K, theta, out):
    order = int(K[INFO, 0])
    tau = theta * h
    for m in range(N_STATES):
        acc = K[m, order]
        for k in range(order - 1, 0, -1):
            acc = fma(acc, tau, K[m, k])
        out[m] = fma(acc, tau, y[m])
'''


def _linear_tableau(order: int) -> tuple:
    """An explicit Runge-Kutta table with the stability function of a Taylor
    method of ``order``, ``sum_k z^k / k!`` (what ``stability`` reads): stage
    ``i`` feeds stage ``i + 1`` with weight ``1 / (order - i + 1)``."""
    A = np.zeros((order, order))
    for i in range(1, order):
        A[i, i - 1] = 1.0 / (order - i + 1)
    B = np.zeros(order)
    B[-1] = 1.0
    C = np.zeros(order)
    return (A, B, C, np.zeros(order + 1), np.zeros((order + 1, 1)), np.array([0.0, 1.0]))


def _no_source(n: int) -> str:
    raise NotImplementedError("taylor's code depends on the model: model_source(model)")


TAYLOR = Method(
    name="taylor", order=FIXED_ORDER, error_order=FIXED_ORDER, has_dense=True, stage_rows=0,
    source=_no_source, evaluations=1, tableau=_linear_tableau(FIXED_ORDER),
    dense_order=FIXED_ORDER, model_source=model_source, workspace_shape=workspace_shape,
    chooses_step=True, inline_rhs=False, lanes_width=LANES_WIDTH,
    summary="Taylor series of the solution by automatic differentiation of the effects' "
            "code; order from rtol, step from the series; dense output from the series")
