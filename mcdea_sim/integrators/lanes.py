"""Many integrators advanced in one compiled call (the ensemble's engine).

:func:`run_lanes` gathers the arrays of integrators that share one compiled
loop (same kernel module, same controller kind) into rows (row ``i`` is
lane ``i``), runs ``advance_ensemble_<kind>`` (numba ``prange`` over the
lanes of the loop a single integrator runs) and writes each lane's state,
workspace and latched inputs back, so each lane ends exactly as the same
call of :meth:`Integrator.run_kernel` would leave it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model import SAMPLE_COLUMNS
from . import kernels as K
from .base import AdvanceResult, Integrator


def run_lanes(integrators: Sequence[Integrator], inputs: Sequence[np.ndarray],
              t_end: Sequence[float], exact: Sequence[bool], rows: int
              ) -> list[tuple[AdvanceResult, np.ndarray]]:
    """One compiled call of every integrator (all with the same ``loop_lanes``)
    towards its own ``t_end``; ``inputs[i]`` is lane i's input array (the
    latched flags the loop changes are written back into it); ``rows``:
    room for samples per lane. Returns each lane's result and sample rows."""
    n = len(integrators)
    first = integrators[0]
    y = _rows([g.y for g in integrators])
    state = _rows([g.state for g in integrators])
    ctrl = np.stack([g.ctrl for g in integrators])
    ctrl[:, K.C_MAX_STEPS] = 0.0
    u = _rows(list(inputs))
    ends = np.array([float(t) for t in t_end])
    exacts = np.array([1 if e else 0 for e in exact], dtype=np.int64)
    sample_dt = np.array([g.sample_period for g in integrators])
    out = np.zeros((n, rows, len(SAMPLE_COLUMNS)))
    stages = np.stack([g.workspace[0] for g in integrators])
    work = np.stack([g.workspace[1] for g in integrators])
    mat = np.stack([g.workspace[2] for g in integrators])
    info = _rows([np.zeros(5)] * n)
    active = np.ones(n, dtype=np.int64)
    first.loop_lanes(y, state, ctrl, first.model.state_scale, u, ends, exacts, sample_dt, out,
                     stages, work, mat, info, active)
    replies = []
    for row, (g, lane_inputs) in enumerate(zip(integrators, inputs)):
        g.y[:] = y[row, :g.y.shape[0]]
        g.state[:] = state[row, :g.state.shape[0]]
        lane_inputs[:] = u[row, :lane_inputs.shape[0]]   # latched flags the loop changed
        own_stages, own_work, own_mat = g.workspace
        own_stages[:] = stages[row]
        own_work[:] = work[row]
        own_mat[:] = mat[row]
        # a lane may fill more rows than it asked for (room is the largest
        # request): the samples are the same ones a single call writes later
        replies.append((Integrator.result_of(info[row]), out[row]))
    return replies


def _rows(vectors: list[np.ndarray]) -> np.ndarray:
    """One row per lane, zero-padded to the longest (the loop reads only the
    first entries of its row: inputs differ in length with piecewise drives)."""
    out = np.zeros((len(vectors), max(v.shape[0] for v in vectors)))
    for i, v in enumerate(vectors):
        out[i, :v.shape[0]] = v
    return out


__all__ = ["run_lanes"]
