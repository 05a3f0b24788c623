"""Explicit Runge-Kutta methods: a method is its Butcher table.

:func:`erk` generates a method's step, error norm and dense output from an
:class:`ERKTable` as straight-line source with the coefficients as literals
and zero terms left out; ``kernels`` compiles that source together with the
model and the stepping loop. The pieces (:func:`stage_loop`,
:func:`erk_step_source`, ...) are also used by methods that need more than
a table gives (``dop853``'s error norm and dense output).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .base import NO_DENSE, RMS_ERROR_NORM, Method, lit


def combination(coefficients: Sequence[float], rows: Sequence[int] | None = None) -> str:
    """``c0 * K[0, m] + c2 * K[2, m] + ...`` without the zero terms."""
    rows = range(len(coefficients)) if rows is None else rows
    terms = []
    for j, c in zip(rows, coefficients):
        if c == 0.0:
            continue
        terms.append(f"K[{j}, m]" if c == 1.0 else f"{lit(c)} * K[{j}, m]")
    return " + ".join(terms) if terms else "0.0"


def stage_loop(stages: Sequence[tuple[int, list[str], float]], first: str = "0") -> list[str]:
    """A loop over stages with ONE call of ``rhs``: each branch computes the
    stage state, the call follows. (The right-hand side is inlined at its
    call sites; one site keeps the compiled code and compile time small.)

    ``stages``: ``(row of K, lines computing `stage`, c)`` in order.
    """
    lines = [f"    for i in range({first}, {len(stages)}):"]
    for j, (row, body, c) in enumerate(stages):
        lines.append(f"        {'if' if j == 0 else 'elif'} i == {j}:")
        lines += [f"            {line}" for line in body]
        lines += [f"            row = {row}", f"            c = {lit(c)}"]
    lines += ["        status = rhs(t + c * h, stage, u, K[row])",
              "        calls += 1",
              "        if status != 0:",
              "            return status, calls"]
    return lines


def stage_body(a_row: Sequence[float]) -> list[str]:
    """Lines computing the stage state ``y + h sum_j a_j K_j``."""
    return ["for m in range(N_STATES):",
            f"    stage[m] = y[m] + h * ({combination(a_row)})"]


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


def table(A, B, C, E=None, P=None, fsal=False) -> ERKTable:
    """An :class:`ERKTable` from nested lists."""
    return ERKTable(np.array(A, dtype=float), np.array(B, dtype=float), np.array(C, dtype=float),
                    None if E is None else np.array(E, dtype=float),
                    None if P is None else np.array(P, dtype=float), fsal)


def erk_step_source(tab: ERKTable, with_last: bool) -> list[str]:
    """Lines of ``step``: the stages (from the second when the first is
    valid), the new state, ``f(t + h, y_new)`` if ``with_last``, the error."""
    s = len(tab.B)
    stages = [(0, ["for m in range(N_STATES):", "    stage[m] = y[m]"], 0.0)]
    stages += [(i, stage_body(tab.A[i, :i]), tab.C[i]) for i in range(1, s)]
    new_state = ["for m in range(N_STATES):",
                 f"    y_new[m] = y[m] + h * ({combination(tab.B)})"]
    if with_last:
        stages.append((s, new_state + ["for m in range(N_STATES):", "    stage[m] = y_new[m]"],
                       1.0))
    lines = ["@jit_kernel",
             "def step(t, y, h, u, y_new, err, K, fsal_valid, work, mat):",
             "    calls = 0",
             "    stage = work[0]",
             "    first = 1 if fsal_valid != 0.0 else 0"]
    lines += stage_loop(stages, first="first")
    if not with_last:
        lines += [f"    {line}" for line in new_state]
    if tab.E is not None:
        lines += ["    for m in range(N_STATES):",
                  f"        err[m] = h * ({combination(tab.E)})"]
    lines.append("    return 0, calls")
    return lines


def after_source(s: int, fsal: bool) -> list[str]:
    """Lines of ``after``: the last stage becomes the next first (FSAL)."""
    if not fsal:
        return ["@jit_kernel", "def after(K):", "    return 0.0"]
    return ["@jit_kernel", "def after(K):",
            "    for m in range(N_STATES):",
            f"        K[0, m] = K[{s}, m]",
            "    return 1.0"]


def _poly_dense_source(P: np.ndarray) -> str:
    lines = ["", "@jit_kernel", "def dense_prepare(t, y, y_new, h, u, K, work):", "    return 0, 0",
             "", "", "@jit_kernel", "def dense_eval(y, y_new, h, K, theta, out):"]
    weights = []
    rows = []
    for i, row in enumerate(P):
        if not np.any(row):
            continue
        # Horner form of sum_p row[p] theta^(p+1)
        poly = lit(row[-1])
        for c in row[-2::-1]:
            poly = f"({lit(c)} + theta * {poly})"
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
        parts = ["\n".join(erk_step_source(tab, with_last)), "",
                 "\n".join(after_source(s, tab.fsal)), RMS_ERROR_NORM,
                 _poly_dense_source(tab.P) if has_dense else NO_DENSE]
        return "\n".join(parts)

    evaluations = s + (1 if with_last else 0) - (1 if tab.fsal else 0)
    return Method(name=name, order=order, error_order=0 if tab.E is None else order - 1,
                  has_dense=has_dense, stage_rows=s + 1, source=source,
                  evaluations=evaluations, tableau=tableau_tuple(tab), summary=summary,
                  dense_order=dense_order if has_dense else 0)


def tableau_tuple(tab: ERKTable) -> tuple:
    """``Method.tableau`` of an explicit method: ``(A, B, C, E, P, flags)``."""
    s = len(tab.B)
    E = np.zeros(s + 1) if tab.E is None else tab.E
    P = np.zeros((s + 1, 1)) if tab.P is None else tab.P
    flags = np.array([1.0 if tab.fsal else 0.0, 0.0 if tab.E is None else 1.0])
    return (tab.A, tab.B, tab.C, E, P, flags)
