"""Rosenbrock 2(3) of Shampine & Reichelt (MATLAB's ode23s): L-stable,
linearly implicit, Jacobian by forward differences; for stiff scenes.

A method that is not a Butcher table: its ``source(n)`` is written by
hand (the five functions listed in ``methods.base``).
"""

from __future__ import annotations

import math

import numpy as np

from .base import RMS_ERROR_NORM, Method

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
