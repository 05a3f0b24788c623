"""Compiled integration kernels: one step of each method, dense output, and
the stepping loop shared by all methods.

Everything here is numba-compiled. The loop takes the model's compiled
right-hand side and a method's step and dense-output functions as
arguments, so numba specialises it to each scene's effects and each method.

Array conventions
-----------------
``state``  ``[t, h, fsal_valid, steps, rejected, rhs_calls, next_sample_k, h_fixed_current]``
``ctrl``   ``[adaptive, rtol, atol, safety, fac_min, fac_max, h_min, h_max, h_fixed,
           err_order, has_dense, max_steps]``
``info``   ``[status, rows_written, event_code, fail_reason, fail_time]``
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# state indices
S_T, S_H, S_FSAL, S_STEPS, S_REJECTED, S_CALLS, S_SAMPLE_K, S_HCUR = range(8)
N_STATE = 8
# ctrl indices
C_ADAPTIVE, C_RTOL, C_ATOL, C_SAFETY, C_FAC_MIN, C_FAC_MAX, C_H_MIN, C_H_MAX, C_H_FIXED, \
    C_ERR_ORDER, C_HAS_DENSE, C_MAX_STEPS = range(12)
N_CTRL = 12
# loop results
DONE, EVENT, FAILED, OUT_FULL, MAX_STEPS = range(5)
#: fixed-step integration halves a failing step at most this many times
MAX_HALVINGS = 10
#: a step shorter than this fraction of the time is treated as no step (s)
TIME_EPS = 1e-12


# ---- explicit Runge-Kutta ------------------------------------------------
@njit(cache=True)
def erk_step(rhs, tab, t, y, h, u, y_new, err, K, fsal_valid, work, mat):
    """One explicit Runge-Kutta step given by its Butcher table.

    ``tab = (A, B, C, E, P, flags)``; ``flags[0]``: first-same-as-last,
    ``flags[1]``: has an embedded error estimate. Returns (status, rhs calls).
    """
    A, B, C, E, P, flags = tab
    n = y.shape[0]
    s = B.shape[0]
    calls = 0
    if fsal_valid == 0.0:
        status = rhs(t, y, u, K[0])
        calls += 1
        if status != 0:
            return status, calls
    stage = work[0]
    for i in range(1, s):
        for m in range(n):
            acc = 0.0
            for j in range(i):
                acc += A[i, j] * K[j, m]
            stage[m] = y[m] + h * acc
        status = rhs(t + C[i] * h, stage, u, K[i])
        calls += 1
        if status != 0:
            return status, calls
    for m in range(n):
        acc = 0.0
        for i in range(s):
            acc += B[i] * K[i, m]
        y_new[m] = y[m] + h * acc
    if flags[1] != 0.0:
        status = rhs(t + h, y_new, u, K[s])
        calls += 1
        if status != 0:
            return status, calls
        for m in range(n):
            acc = 0.0
            for i in range(s + 1):
                acc += E[i] * K[i, m]
            err[m] = h * acc
    return 0, calls


@njit(cache=True)
def erk_after_accept(tab, K):
    """Carry the last stage over as the next first stage (FSAL methods)."""
    A, B, C, E, P, flags = tab
    if flags[0] != 0.0:
        s = B.shape[0]
        K[0, :] = K[s, :]
        return 1.0
    return 0.0


@njit(cache=True)
def erk_dense(tab, y0, h, K, theta, out):
    """Continuous extension ``y0 + h sum_i K_i sum_p P[i, p] theta^(p+1)``."""
    A, B, C, E, P, flags = tab
    n = y0.shape[0]
    for m in range(n):
        acc = 0.0
        for i in range(P.shape[0]):
            power = theta
            coef = 0.0
            for p in range(P.shape[1]):
                coef += P[i, p] * power
                power *= theta
            acc += K[i, m] * coef
        out[m] = y0[m] + h * acc


# ---- Rosenbrock (Shampine & Reichelt's ode23s) ---------------------------
@njit(cache=True)
def _lu_solve_inplace(M, b, n):
    """Solve M x = b by Gaussian elimination with partial pivoting on copies
    of small dense arrays; returns x (M and b are destroyed)."""
    for col in range(n):
        pivot = col
        best = abs(M[col, col])
        for r in range(col + 1, n):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                pivot = r
        if pivot != col:
            for c in range(n):
                tmp = M[col, c]
                M[col, c] = M[pivot, c]
                M[pivot, c] = tmp
            tmp = b[col]
            b[col] = b[pivot]
            b[pivot] = tmp
        diag = M[col, col]
        for r in range(col + 1, n):
            factor = M[r, col] / diag
            if factor != 0.0:
                for c in range(col, n):
                    M[r, c] -= factor * M[col, c]
                b[r] -= factor * b[col]
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for c in range(r + 1, n):
            acc -= M[r, c] * b[c]
        b[r] = acc / M[r, r]
    return b


@njit(cache=True)
def _solve_w(W, rhs_vec, out, n, mat_copy):
    for i in range(n):
        for j in range(n):
            mat_copy[i, j] = W[i, j]
        out[i] = rhs_vec[i]
    _lu_solve_inplace(mat_copy, out, n)


@njit(cache=True)
def ros23_step(rhs, tab, t, y, h, u, y_new, err, K, fsal_valid, work, mat):
    """One step of the L-stable Rosenbrock pair of order 2(3) (MATLAB's ode23s).

    The Jacobian and the time derivative come from forward differences.
    ``K`` rows: F0, k1, F1, k2, F2, k3, T. ``mat`` holds W and a copy.
    """
    d = tab[0][0]
    e32 = tab[0][1]
    n = y.shape[0]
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
    for j in range(n):
        for m in range(n):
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
        for m in range(n):
            W[m, j] = -h * d * (fpert[m] - F0[m]) / delta
        W[j, j] += 1.0
    dt = math.sqrt(2.2e-16) * max(abs(t), 1e-3)
    T = K[6]
    status = rhs(t + dt, y, u, T)
    calls += 1
    if status != 0:
        return status, calls
    for m in range(n):
        T[m] = (T[m] - F0[m]) / dt
    k1 = K[1]
    for m in range(n):
        tmp[m] = F0[m] + h * d * T[m]
    _solve_w(W, tmp, k1, n, Wc)
    for m in range(n):
        ypert[m] = y[m] + 0.5 * h * k1[m]
    F1 = K[2]
    status = rhs(t + 0.5 * h, ypert, u, F1)
    calls += 1
    if status != 0:
        return status, calls
    k2 = K[3]
    for m in range(n):
        tmp[m] = F1[m] - k1[m]
    _solve_w(W, tmp, k2, n, Wc)
    for m in range(n):
        k2[m] += k1[m]
        y_new[m] = y[m] + h * k2[m]
    F2 = K[4]
    status = rhs(t + h, y_new, u, F2)
    calls += 1
    if status != 0:
        return status, calls
    k3 = K[5]
    for m in range(n):
        tmp[m] = F2[m] - e32 * (k2[m] - F1[m]) - 2.0 * (k1[m] - F0[m]) + h * d * T[m]
    _solve_w(W, tmp, k3, n, Wc)
    for m in range(n):
        err[m] = h / 6.0 * (k1[m] - 2.0 * k2[m] + k3[m])
    return 0, calls


@njit(cache=True)
def ros23_after_accept(tab, K):
    return 0.0


@njit(cache=True)
def ros23_dense(tab, y0, h, K, theta, out):
    d = tab[0][0]
    a = theta * (1.0 - theta) / (1.0 - 2.0 * d)
    b = theta * (theta - 2.0 * d) / (1.0 - 2.0 * d)
    for m in range(y0.shape[0]):
        out[m] = y0[m] + h * (a * K[1, m] + b * K[3, m])


# ---- the stepping loop ---------------------------------------------------
@njit(cache=True)
def _error_norm(err, y, y_new, scale, atol, rtol):
    acc = 0.0
    n = y.shape[0]
    for m in range(n):
        tol = atol * scale[m] + rtol * max(abs(y[m]), abs(y_new[m]))
        acc += (err[m] / tol) ** 2
    return math.sqrt(acc / n)


@njit(cache=True)
def _all_finite(x):
    for m in range(x.shape[0]):
        if not math.isfinite(x[m]):
            return False
    return True


@njit(cache=True)
def _write_row(model_volt, t, y, u, scratch, phi, out, row):
    model_volt(t, y, u, scratch, phi)
    out[row, 0] = t
    out[row, 1] = y[0]
    out[row, 2] = y[1]
    out[row, 3] = y[2]
    out[row, 4] = y[3]
    out[row, 5] = phi[0]
    out[row, 6] = phi[1]


@njit(cache=True)
def advance_loop(rhs, post, volt, step_fn, after_fn, dense_fn, tab, y, state, ctrl, scale,
                 u, t_end, exact, sample_dt, out, K, work, mat, info):
    """Integrate from ``state[S_T]`` towards ``t_end``.

    With ``exact`` the last step is cut to land on ``t_end``; without, the loop
    stops before a step that would pass ``t_end`` (so where a run is split into
    calls does not change the steps taken). Samples are written to ``out`` at
    the times ``k * sample_dt`` passed; methods without dense output cut their
    steps at sample times. Fixed steps end on the global grid ``j * h_fixed``.
    """
    n = y.shape[0]
    adaptive = ctrl[C_ADAPTIVE] != 0.0
    has_dense = ctrl[C_HAS_DENSE] != 0.0
    h_fixed = ctrl[C_H_FIXED]
    exponent = -1.0 / (ctrl[C_ERR_ORDER] + 1.0)
    y_new = work[3]
    err = work[4]
    scratch = work[5]
    phi = work[6]
    t = state[S_T]
    rows = 0
    taken = 0
    info[0] = DONE
    info[2] = 0.0
    halvings = 0
    while True:
        if sample_dt > 0.0:
            t_sample = state[S_SAMPLE_K] * sample_dt
        else:
            t_sample = math.inf
        if adaptive:
            h = min(state[S_H], ctrl[C_H_MAX])
            t_new = t + h
        else:
            # the next point of the global grid (t within 1e-6 h of a point is on it)
            t_grid = (math.floor(t / h_fixed + 1e-6) + 1.0) * h_fixed
            if state[S_HCUR] < t_grid - t:
                t_new = t + state[S_HCUR]
            else:
                t_new = t_grid
            h = t_new - t
        if not has_dense and t_sample < t_new - TIME_EPS:
            t_new = t_sample
        if t_new > t_end - TIME_EPS:
            if exact or t_new <= t_end:
                t_new = t_end
            else:
                break
        h_proposed = h
        h = t_new - t
        if h <= TIME_EPS:
            break
        if sample_dt > 0.0:
            due = math.floor((t_new + TIME_EPS) / sample_dt) - state[S_SAMPLE_K] + 1.0
            if due > 0.0 and rows + due > out.shape[0]:
                info[0] = OUT_FULL
                break
        status, calls = step_fn(rhs, tab, t, y, h, u, y_new, err, K,
                                state[S_FSAL], work, mat)
        state[S_CALLS] += calls
        if status == 0 and not _all_finite(y_new):
            status = 3
        if adaptive:
            if status == 0:
                err_norm = _error_norm(err, y, y_new, scale, ctrl[C_ATOL], ctrl[C_RTOL])
            else:
                err_norm = math.inf
                state[S_FSAL] = 0.0
            if not err_norm <= 1.0:
                state[S_REJECTED] += 1
                if status != 0:
                    factor = 0.25
                else:
                    factor = max(ctrl[C_FAC_MIN], ctrl[C_SAFETY] * err_norm ** exponent)
                state[S_H] = h * factor
                if state[S_H] < ctrl[C_H_MIN]:
                    info[0] = FAILED
                    info[3] = status if status != 0 else 5
                    info[4] = t
                    break
                continue
            if err_norm == 0.0:
                factor = ctrl[C_FAC_MAX]
            else:
                factor = min(ctrl[C_FAC_MAX], ctrl[C_SAFETY] * err_norm ** exponent)
            clipped = h < h_proposed * (1.0 - 1e-12)
            if clipped and factor >= 1.0:
                state[S_H] = max(h * factor, h_proposed)
            else:
                state[S_H] = h * factor
        else:
            if status != 0:
                state[S_REJECTED] += 1
                if halvings >= MAX_HALVINGS:
                    info[0] = FAILED
                    info[3] = status
                    info[4] = t
                    break
                halvings += 1
                state[S_HCUR] = state[S_HCUR] * 0.5
                state[S_FSAL] = 0.0
                continue
        # accepted: samples inside the step, then move on
        while t_sample <= t_new + TIME_EPS:
            if abs(t_sample - t_new) <= TIME_EPS:
                _write_row(volt, t_sample, y_new, u, scratch, phi, out, rows)
            else:
                dense_fn(tab, y, h, K, (t_sample - t) / h, scratch)
                _write_row(volt, t_sample, scratch, u, work[7], phi, out, rows)
            rows += 1
            state[S_SAMPLE_K] += 1.0
            t_sample = state[S_SAMPLE_K] * sample_dt
        for m in range(n):
            y[m] = y_new[m]
        t = t_new
        state[S_T] = t
        state[S_STEPS] += 1
        taken += 1
        state[S_FSAL] = after_fn(tab, K)
        if not adaptive and halvings > 0:
            if abs(t / h_fixed - math.floor(t / h_fixed + 0.5)) < 1e-6:
                state[S_HCUR] = h_fixed
                halvings = 0
        event = post(t, y, u, scratch)
        if event != 0:
            state[S_FSAL] = 0.0
            info[0] = EVENT
            info[2] = event
            break
        if ctrl[C_MAX_STEPS] > 0 and taken >= ctrl[C_MAX_STEPS]:
            info[0] = MAX_STEPS
            break
    state[S_T] = t
    info[1] = rows
    return rows
