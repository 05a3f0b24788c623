"""Compiled integration kernels, generated per set of effects and method.

The stepping loop is generated as Python source together with the model's
right-hand side (``Model.source``), the method's step code (see
``methods``) and the step-size controllers' code (see ``control``), then
compiled with numba as one module. Every call inside the
loop is a direct call of a module-level compiled function, so numba and
LLVM specialise (and inline) the loop to the scene's effects, the number of
states and the method's coefficients; no function objects or coefficient
tables are passed at run time. No parameter value is in the code (the model
reads them from ``u``), so one module serves every value of the same
effects; ``advance_ensemble_<kind>`` runs the same loop for many trajectories.

Modules are memoised and cached on disk by ``mcdea_sim.kernel_cache``.

Array conventions
-----------------
The indices (``S_*``, ``C_*``) and the codes are in :mod:`mcdea_sim.codes`.

``state``  ``[t, h, fsal_valid, steps, rejected, rhs_calls, next_sample_k,
           h_fixed_current, last_error_norm]``
``ctrl``   ``[rtol, atol, safety, fac_min, fac_max, h_min, h_max, h_fixed,
           err_order, has_dense, max_steps, order, err_small]`` (filled by the controller,
           see ``control``; ``order``: the series order a method that takes one uses, 0:
           its own choice; ``err_small``: error norms below it grow the step by fac_max)
``info``   ``[status, rows_written, event_code, fail_reason, fail_time]``

Generated function signatures (a method's source defines the first five)
------------------------------------------------------------------------
``step(t, y, h, u, y_new, err, K, fsal_valid, work, mat) -> (status, rhs_calls)``
``after(K) -> fsal_valid`` (after an accepted step)
``error_norm(err, y, y_new, scale, atol, rtol, K, h) -> float`` (1: at tolerance)
``dense_prepare(t, y, y_new, h, u, K, work) -> (status, rhs_calls)``
``dense_eval(y, y_new, h, K, theta, out)``
``choose(t, y, h, u, K, fsal_valid, work, scale, ctrl) -> (status, h, rhs_calls)``: the step the method
takes when the controller proposes ``h`` (a method that sizes its own steps replaces it,
keeping the controller's largest step and its shrinking after a guard; the others keep
it, :data:`KEEP_STEP_SOURCE`)
``<kind>_start``, ``<kind>_propose``, ... of each controller (see ``control``)
``advance_loop_<kind>(y, state, ctrl, scale, u, t_end, exact, sample_dt, out, K, work, mat,
info)``: the stepping loop with controller ``<kind>``
``advance_ensemble_<kind>(first, last, Y, STATE, CTRL, scale, U, T_END, EXACT, SAMPLE_DT, OUT,
KS, WORK, MAT, INFO, ACTIVE)``: ``advance_loop_<kind>`` on row i of each for every active
lane i in first..last-1 (``integrators.lanes`` runs ranges on several threads)
``advance_lanes_<kind>(first, last, ..., ACTIVE, TV, MEMO)`` (methods with ``lanes_width`` >
1): the same, the lanes of each group of ``LANES`` in lockstep, the method's ``lanes_series``
computing their steps' series together

Every controller's loop is in every module; numba compiles a function the
first time it is called, so a module compiles only the loops it runs.
"""

from __future__ import annotations

import types

import numpy as np

from .. import codes, kernel_cache
from ..codes import (  # noqa: F401 (the generated module's constants, see _CONSTANTS)
    C_ATOL,
    C_ERR_ORDER,
    C_ERR_SMALL,
    C_FAC_MAX,
    C_FAC_MIN,
    C_H_FIXED,
    C_H_MAX,
    C_H_MIN,
    C_HAS_DENSE,
    C_MAX_STEPS,
    C_ORDER,
    C_RTOL,
    C_SAFETY,
    DONE,
    EVENT,
    FAILED,
    MAX_HALVINGS,
    MAX_STEPS,
    N_CTRL,
    N_STATE,
    OUT_FULL,
    S_CALLS,
    S_ERR,
    S_FSAL,
    S_H,
    S_HCUR,
    S_REJECTED,
    S_SAMPLE_K,
    S_STEPS,
    S_T,
    TIME_EPS,
    WORK_ROWS,
)
from ..kernel_cache import KernelBuildError, cache_dir
from .control import CONTROLLERS

_CONSTANTS = {name: value for name, value in globals().items()
              if name.isupper() and isinstance(value, (int, float)) and not name.startswith("_")
              } | codes.LOOP_CODES

# Helpers of the loop. The loop refers to the generated module's functions
# (rhs, post, voltages, step, after, error_norm, dense_prepare, dense_eval,
# and the controller's) and constants by name.
HELPER_SOURCE = '''
@jit_loop
def write_row(t, y, u, scratch, phi, out, row):
    voltages(t, y, u, scratch, phi)
    out[row, 0] = t
    out[row, 1] = y[0]
    out[row, 2] = y[1]
    out[row, 3] = y[2]
    out[row, 4] = y[3]
    out[row, 5] = phi[0]
    out[row, 6] = phi[1]


@jit_loop
def all_finite(x):
    for m in range(N_STATES):
        if not math.isfinite(x[m]):
            return False
    return True


'''

# The stepping loop, once per controller kind (CONTROLLER_ -> the kind's
# functions, see ``control``).
LOOP_SOURCE = '''
@jit_loop
def advance_loop_CONTROLLER(y, state, ctrl, scale, u, t_end, exact, sample_dt, out, K, work, mat,
                            info):
    """Integrate from state[S_T] towards t_end (see kernels.advance_loop_doc)."""
    max_steps = ctrl[C_MAX_STEPS]
    y_new = work[3]
    err = work[4]
    scratch = work[5]
    phi = work[6]
    t = state[S_T]
    rows = 0
    taken = 0
    info[0] = DONE
    info[2] = 0.0
    memory = CONTROLLER_start(state, ctrl)
    if sample_dt > 0.0:
        t_sample = state[S_SAMPLE_K] * sample_dt
    else:
        t_sample = math.inf
    while True:
        t_new, h_proposed = CONTROLLER_propose(t, state, ctrl, memory)
        if CHOOSES_STEP:
            status, h_own, calls = choose(t, y, t_new - t, u, K, state[S_FSAL], work, scale, ctrl)
            state[S_CALLS] += calls
            if status != 0:
                # past a limit (after a restart or new inputs), or no step possible
                info[0] = FAILED
                info[3] = status
                info[4] = t
                break
            t_new = t + h_own
            h_proposed = h_own
        if not HAS_DENSE and t_sample < t_new - TIME_EPS:
            t_new = t_sample
        if t_new > t_end - TIME_EPS:
            if exact or t_new <= t_end:
                t_new = t_end
            else:
                break
        h = t_new - t
        if h <= TIME_EPS:
            break
        if sample_dt > 0.0:
            due = math.floor((t_new + TIME_EPS) / sample_dt) - state[S_SAMPLE_K] + 1.0
            if due > 0.0 and rows + due > out.shape[0]:
                info[0] = OUT_FULL
                break
        status, calls = step(t, y, h, u, y_new, err, K, state[S_FSAL], work, mat)
        state[S_CALLS] += calls
        if status == 0 and not all_finite(y_new):
            status = NONFINITE
        err_norm = 0.0
        if status == 0 and HAS_ERROR:
            err_norm = error_norm(err, y, y_new, scale, ctrl[C_ATOL], ctrl[C_RTOL], K, h)
        if status == 0 and HAS_DENSE and t_sample < t_new - TIME_EPS:
            if CONTROLLER_accepts(err_norm):
                status, calls = dense_prepare(t, y, y_new, h, u, K, work)
                state[S_CALLS] += calls
        verdict, reason, memory = CONTROLLER_judge(status, err_norm, h, h_proposed, state, ctrl,
                                                   memory)
        if verdict == RETRY:
            continue
        if verdict == GIVE_UP:
            info[0] = FAILED
            info[3] = reason
            info[4] = t
            break
        state[S_ERR] = err_norm
        # accepted: samples inside the step, then move on
        while t_sample <= t_new + TIME_EPS:
            if abs(t_sample - t_new) <= TIME_EPS:
                write_row(t_sample, y_new, u, scratch, phi, out, rows)
            else:
                dense_eval(y, y_new, h, K, (t_sample - t) / h, scratch)
                write_row(t_sample, scratch, u, work[7], phi, out, rows)
            rows += 1
            state[S_SAMPLE_K] += 1.0
            t_sample = state[S_SAMPLE_K] * sample_dt
        for m in range(N_STATES):
            y[m] = y_new[m]
        t = t_new
        state[S_T] = t
        state[S_STEPS] += 1
        taken += 1
        state[S_FSAL] = after(K)
        memory = CONTROLLER_accepted(t, state, ctrl, memory)
        event = post(t, y, u, scratch)
        if event != 0:
            state[S_FSAL] = 0.0
            info[0] = EVENT
            info[2] = event
            break
        if max_steps > 0 and taken >= max_steps:
            info[0] = MAX_STEPS
            break
    state[S_T] = t
    info[1] = rows
    return rows
'''

# The ensemble: the same loop for N trajectories (lanes), each with its own
# state, step size, controller, inputs (parameters and drive), end time and
# sample grid; lanes first..last-1 of the arrays (row i is lane i), one after
# the other; ``integrators.lanes`` runs ranges of lanes on several threads.
ENSEMBLE_SOURCE = '''
@jit_loop
def advance_ensemble_CONTROLLER(first, last, Y, STATE, CTRL, scale, U, T_END, EXACT, SAMPLE_DT,
                                OUT, KS, WORK, MAT, INFO, ACTIVE):
    for i in range(first, last):
        if ACTIVE[i] != 0:
            advance_loop_CONTROLLER(Y[i], STATE[i], CTRL[i], scale, U[i], T_END[i],
                                    EXACT[i] != 0, SAMPLE_DT[i], OUT[i], KS[i], WORK[i], MAT[i],
                                    INFO[i])
'''

# Ensembles of a method that computes its step for many lanes at once (taylor:
# its series on vectors of LANES lanes): the lanes of a group advance in
# lockstep, one iteration of advance_loop_CONTROLLER each, with the series of
# all of them computed together (lanes_series) between the iteration's head
# (up to the series) and its tail (the rest). Each lane does exactly what it
# does alone: the head and tail are the scalar loop's code on the lane's
# slice of the group's workspace, the series the same operations on every
# lane of a vector. A lane whose call ends waits for the others.
LANES_SOURCE = '''
@jit_lane
def lane_head_CONTROLLER(y, state, ctrl, u, K, info, memo):
    t = state[S_T]
    t_new, h_proposed = CONTROLLER_propose(t, state, ctrl, memo[0])
    status, order, calls = choose_begin(t, y, u, K, state[S_FSAL], ctrl)
    state[S_CALLS] += calls
    if status != 0:
        info[0] = FAILED
        info[3] = status
        info[4] = t
        info[1] = memo[1]
        return 0
    memo[4] = t_new
    memo[5] = h_proposed
    memo[6] = order
    return 1


@jit_lane
def lane_tail_a_CONTROLLER(y, state, ctrl, scale, u, t_end, sample_dt, out, K, work, info,
                           memo, exact):
    """The iteration from the series to the step's end state (step_start):
    2 when order 0 is needed there, 0 when the lane's call ends."""
    t = state[S_T]
    rows = int(memo[1])
    t_new = memo[4]
    order = int(memo[6])
    if sample_dt > 0.0:
        t_sample = state[S_SAMPLE_K] * sample_dt
    else:
        t_sample = math.inf
    status, h_own = choose_end(t, y, t_new - t, u, K, work, scale, ctrl, order)
    if status != 0:
        info[0] = FAILED
        info[3] = status
        info[4] = t
        info[1] = rows
        return 0
    t_new = t + h_own
    memo[5] = h_own
    if not HAS_DENSE and t_sample < t_new - TIME_EPS:
        t_new = t_sample
    if t_new > t_end - TIME_EPS:
        if exact or t_new <= t_end:
            t_new = t_end
        else:
            info[1] = rows
            return 0
    h = t_new - t
    if h <= TIME_EPS:
        info[1] = rows
        return 0
    if sample_dt > 0.0:
        due = math.floor((t_new + TIME_EPS) / sample_dt) - state[S_SAMPLE_K] + 1.0
        if due > 0.0 and rows + due > out.shape[0]:
            info[0] = OUT_FULL
            info[1] = rows
            return 0
    memo[4] = t_new
    memo[7] = h
    step_start(y, h, work[3], work[4], K)
    return 2


@jit_lane
def lane_tail_b_CONTROLLER(y, state, ctrl, scale, u, sample_dt, out, K, work, mat, info, memo,
                           status):
    """The iteration from order 0 at the step's end (its guard code
    ``status``) to its end: 1 to go on, 0 when the lane's call ends."""
    max_steps = ctrl[C_MAX_STEPS]
    y_new = work[3]
    err = work[4]
    scratch = work[5]
    phi = work[6]
    t = state[S_T]
    memory = memo[0]
    rows = int(memo[1])
    taken = int(memo[2])
    t_new = memo[4]
    h_proposed = memo[5]
    h = memo[7]
    order = int(memo[6])
    if sample_dt > 0.0:
        t_sample = state[S_SAMPLE_K] * sample_dt
    else:
        t_sample = math.inf
    step_finish(t + h, K, status, order)
    state[S_CALLS] += 1
    go_on = 1
    while True:
        if status == 0 and not all_finite(y_new):
            status = NONFINITE
        err_norm = 0.0
        if status == 0 and HAS_ERROR:
            err_norm = error_norm(err, y, y_new, scale, ctrl[C_ATOL], ctrl[C_RTOL], K, h)
        if status == 0 and HAS_DENSE and t_sample < t_new - TIME_EPS:
            if CONTROLLER_accepts(err_norm):
                status, calls = dense_prepare(t, y, y_new, h, u, K, work)
                state[S_CALLS] += calls
        verdict, reason, memory = CONTROLLER_judge(status, err_norm, h, h_proposed, state, ctrl,
                                                   memory)
        if verdict == RETRY:
            break
        if verdict == GIVE_UP:
            info[0] = FAILED
            info[3] = reason
            info[4] = t
            go_on = 0
            break
        state[S_ERR] = err_norm
        while t_sample <= t_new + TIME_EPS:
            if abs(t_sample - t_new) <= TIME_EPS:
                write_row(t_sample, y_new, u, scratch, phi, out, rows)
            else:
                dense_eval(y, y_new, h, K, (t_sample - t) / h, scratch)
                write_row(t_sample, scratch, u, work[7], phi, out, rows)
            rows += 1
            state[S_SAMPLE_K] += 1.0
            t_sample = state[S_SAMPLE_K] * sample_dt
        for m in range(N_STATES):
            y[m] = y_new[m]
        t = t_new
        state[S_T] = t
        state[S_STEPS] += 1
        taken += 1
        state[S_FSAL] = after(K)
        memory = CONTROLLER_accepted(t, state, ctrl, memory)
        event = post(t, y, u, scratch)
        if event != 0:
            state[S_FSAL] = 0.0
            info[0] = EVENT
            info[2] = event
            go_on = 0
            break
        if max_steps > 0 and taken >= max_steps:
            info[0] = MAX_STEPS
            go_on = 0
        break
    memo[0] = memory
    memo[1] = rows
    memo[2] = taken
    if go_on == 0:
        state[S_T] = t
        info[1] = rows
    return go_on


@jit_loop
def lanes_group_CONTROLLER(first, last, Y, STATE, CTRL, scale, U, T_END, EXACT, SAMPLE_DT, OUT,
                           KS, WORK, MAT, INFO, ACTIVE, TV, MEMO):
    POINT = MEMO[:, 8]
    running = 0
    for i in range(first, last):
        MEMO[i, 3] = 0.0
        if ACTIVE[i] != 0:
            INFO[i, 0] = DONE
            INFO[i, 2] = 0.0
            MEMO[i, 0] = CONTROLLER_start(STATE[i], CTRL[i])
            MEMO[i, 1] = 0.0
            MEMO[i, 2] = 0.0
            MEMO[i, 3] = 1.0
            running += 1
    # lane i's workspace is TV[:, :, i - first] (its K while the group runs: the
    # series of all lanes are computed in place, nothing is copied per step)
    while running > 0:
        order = 0
        for i in range(first, last):
            if MEMO[i, 3] != 0.0:
                if lane_head_CONTROLLER(Y[i], STATE[i], CTRL[i], U[i], TV[:, :, i - first],
                                        INFO[i], MEMO[i]) == 0:
                    MEMO[i, 3] = 0.0
                else:
                    order = max(order, int(MEMO[i, 6]))
        if order > 0:
            lanes_series(TV, order)
        points = 0
        for i in range(first, last):
            if MEMO[i, 3] != 0.0:
                K = TV[:, :, i - first]
                if lane_tail_a_CONTROLLER(Y[i], STATE[i], CTRL[i], scale, U[i], T_END[i],
                                          SAMPLE_DT[i], OUT[i], K, WORK[i], INFO[i], MEMO[i],
                                          EXACT[i] != 0) == 0:
                    MEMO[i, 3] = 0.0
                else:
                    taylor_signals(STATE[i, S_T] + MEMO[i, 7], U[i], K, int(MEMO[i, 6]))
                    points += 1
        if points > 0:
            # order 0 at every lane's step end at once (the lanes that stopped
            # get theirs too: marked stale below, they compute it again)
            lanes_point(TV, WORK[:, 3, :], U, first, last, POINT)
        running = 0
        for i in range(first, last):
            if MEMO[i, 3] != 0.0:
                if lane_tail_b_CONTROLLER(Y[i], STATE[i], CTRL[i], scale, U[i], SAMPLE_DT[i],
                                          OUT[i], TV[:, :, i - first], WORK[i], MAT[i],
                                          INFO[i], MEMO[i], int(POINT[i])) == 0:
                    MEMO[i, 3] = 0.0
                else:
                    running += 1
            elif points > 0:
                TV[INFO_ROW, 2, i - first] = math.nan


@jit_loop
def advance_lanes_CONTROLLER(first, last, Y, STATE, CTRL, scale, U, T_END, EXACT, SAMPLE_DT, OUT,
                             KS, WORK, MAT, INFO, ACTIVE, TV, MEMO):
    """Lanes first..last-1 (first a multiple of LANES), a group of LANES at a time;
    each lane's K is moved into its group's TV for the call and back after."""
    n = Y.shape[0]
    for start in range(first, last, LANES):
        stop = min(last, n, start + LANES)
        group = TV[start // LANES]
        for i in range(start, stop):
            for r in range(KS.shape[1]):
                for c in range(KS.shape[2]):
                    group[r, c, i - start] = KS[i, r, c]
            lanes_inputs(group, U[i], i - start)
        lanes_group_CONTROLLER(start, stop, Y, STATE, CTRL, scale, U, T_END, EXACT, SAMPLE_DT,
                               OUT, KS, WORK, MAT, INFO, ACTIVE, group, MEMO)
        for i in range(start, stop):
            for r in range(KS.shape[1]):
                for c in range(KS.shape[2]):
                    KS[i, r, c] = group[r, c, i - start]
'''

#: per-lane numbers the lanes loop keeps between iterations: controller memory,
#: rows written, steps taken, running, step end, proposed step, order, step,
#: guard code at the step's end
N_LANE_MEMO = 9


advance_loop_doc = """Integrate from ``state[S_T]`` towards ``t_end``.

With ``exact`` the last step is cut to land on ``t_end``; without, the loop
stops before a step that would pass ``t_end`` (so where a run is split into
calls does not change the steps taken). Samples are written to ``out`` at
the times ``k * sample_dt`` passed; methods without dense output cut their
steps at sample times. Fixed steps end on the global grid ``j * h_fixed``.
A step whose right-hand side reports a guard, or whose result is not
finite, is rejected (adaptive: shrunk by 4; fixed: halved, at most
``MAX_HALVINGS`` times, then the grid is resumed). ``post`` runs after each
accepted step; an event it reports ends the call (status ``EVENT``).
"""


#: ``choose`` of a method that takes the step the controller proposes
KEEP_STEP_SOURCE = """
@jit_kernel
def choose(t, y, h, u, K, fsal_valid, work, scale, ctrl):
    return 0, h, 0
"""


def _model_namespace(model) -> dict:
    """Names the generated model source refers to."""
    namespace = getattr(model, "namespace", None)
    if namespace is None:
        # a hand-written model (tests): the globals its rhs was compiled in
        namespace = getattr(getattr(model.rhs, "py_func", None), "__globals__", None)
        if namespace is None:
            raise KernelBuildError("model needs a namespace or a numba rhs of generated source")
    skip = {"rhs", "post", "voltages", "__builtins__"}
    return {k: v for k, v in namespace.items() if k not in skip and not k.startswith("__")}


def module_source(model, method, cache: bool) -> str:
    """Source of the kernel module for ``model`` and ``method`` (without the
    lines that import the model's names, see ``kernel_cache.build``)."""
    n = int(model.n_states)
    lines = ["# Generated by mcdea_sim.integrators.kernels (format 4): the compiled model and",
             f"# stepping loop of one set of effects ({n} states) with method {method.name!r}.",
             "import math", "", "from numba import njit", ""]
    for name, value in sorted(_CONSTANTS.items()):
        lines.append(f"{name} = {value!r}")
    lines += [f"N_STATES = {n}",
              f"HAS_DENSE = {bool(method.has_dense)!r}",
              f"HAS_ERROR = {bool(method.error_order > 0)!r}",
              f"CHOOSES_STEP = {bool(method.chooses_step)!r}"]
    lines += kernel_cache.jit_header(cache, method.inline_rhs)
    lines.append(model.source)
    lines += ["rhs = jit_rhs(rhs)", "post = jit_loop(post)", "voltages = jit_loop(voltages)", ""]
    own = method.model_source(model) if method.model_source is not None else method.source(n)
    lines.append(own)
    if "def choose(" not in own:
        lines.append(KEEP_STEP_SOURCE)
    lines.append(HELPER_SOURCE)
    templates = (LOOP_SOURCE, ENSEMBLE_SOURCE)
    if method.lanes_width > 1:
        lines.append(f"LANES = {int(method.lanes_width)}")
        templates += (LANES_SOURCE,)
    for controller in CONTROLLERS:
        lines.append(controller.source())
        for template in templates:
            lines.append(template.replace("CONTROLLER", controller.kind))
    return "\n".join(lines) + "\n"


def build(model, method, use_disk_cache: bool = True) -> types.ModuleType:
    """The compiled kernel module of ``model`` with ``method`` (memoised).

    ``model`` needs ``source`` (defining ``rhs``, ``post``, ``voltages``),
    ``n_states`` and ``namespace`` (or a numba ``rhs`` whose globals name
    what the source uses); ``method`` needs ``name``, ``has_dense``,
    ``error_order`` and ``source(n)``.
    """
    namespace = _model_namespace(model)
    memo = (model.source, int(model.n_states), id(method)) if hasattr(model, "namespace") else None
    return kernel_cache.build(lambda cache: module_source(model, method, cache),
                              f"kernel {method.name}", namespace, use_disk_cache, memo_key=memo)


def workspace(method, n: int, model=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage rows ``K``, scratch rows ``work`` and matrices ``mat`` for one integrator."""
    shape = (method.workspace_shape(model) if method.workspace_shape is not None
             else (method.stage_rows, n))
    return (np.zeros(shape), np.zeros((WORK_ROWS, n)),
            np.zeros((2, n, n)) if method.needs_matrix else np.zeros((2, 1, 1)))


__all__ = ["KernelBuildError", "build", "cache_dir", "module_source", "workspace"]
