"""Dormand-Prince 8(5,3) (Hairer's DOP853) with its 7th-order dense output.

Coefficients from ``integrators/dop853_table.py`` (scipy's, checked against
scipy in ``tests/test_integrators.py``): 12 stages plus ``f(t + h, y_new)``
(FSAL), errors of order 5 and 3 combined as in Hairer's code, 7th-order
dense output from 3 extra stages, evaluated only in steps that hold a sample.
"""

from __future__ import annotations

from .. import dop853_table as _dop853
from .base import Method
from .erk import (
    after_source,
    combination,
    erk_step_source,
    stage_body,
    stage_loop,
    table,
    tableau_tuple,
)

_D853_STAGES = _dop853.N_STAGES            # 12
_D853_DENSE_ROW = _D853_STAGES + 4          # first row of the 7 interpolant rows F
_D853 = table(A=_dop853.A[:_D853_STAGES, :_D853_STAGES], B=_dop853.B,
              C=_dop853.C[:_D853_STAGES], E=_dop853.E5, fsal=True)


def _dop853_source(n: int) -> str:
    s = _D853_STAGES
    lines = ["\n".join(erk_step_source(_D853, with_last=True)), "",
             "\n".join(after_source(s, True)), ""]
    lines += ["@jit_kernel",
              "def error_norm(err, y, y_new, scale, atol, rtol, K, h):",
              "    e5 = 0.0",
              "    e3 = 0.0",
              "    for m in range(N_STATES):",
              "        tol = atol * scale[m] + rtol * max(abs(y[m]), abs(y_new[m]))",
              f"        a5 = ({combination(_dop853.E5)}) / tol",
              f"        a3 = ({combination(_dop853.E3)}) / tol",
              "        e5 += a5 * a5",
              "        e3 += a3 * a3",
              "    if e5 == 0.0 and e3 == 0.0:",
              "        return 0.0",
              "    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * N_STATES)",
              "", ""]
    F = _D853_DENSE_ROW
    lines += ["@jit_kernel", "def dense_prepare(t, y, y_new, h, u, K, work):",
              "    calls = 0", "    stage = work[0]"]
    lines += stage_loop([(i, stage_body(_dop853.A[i, :i]), _dop853.C[i])
                          for i in range(s + 1, s + 4)])
    lines += ["    for m in range(N_STATES):",
              "        delta = y_new[m] - y[m]",
              f"        K[{F}, m] = delta",
              f"        K[{F + 1}, m] = h * K[0, m] - delta",
              f"        K[{F + 2}, m] = 2.0 * delta - h * (K[{s}, m] + K[0, m])"]
    for j, row in enumerate(_dop853.D):
        lines.append(f"        K[{F + 3 + j}, m] = h * ({combination(row)})")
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
    source=_dop853_source, evaluations=_D853_STAGES, tableau=tableau_tuple(_D853), dense_order=7,
    summary="Dormand-Prince 8(5,3) (Hairer's DOP853), 7th-order dense output")
