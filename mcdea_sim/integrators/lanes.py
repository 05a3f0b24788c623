"""Many integrators advanced in compiled calls (the ensemble's engine).

:func:`run_lanes` gathers the arrays of integrators that share one compiled
loop (same kernel module, same controller kind) into rows (row ``i`` is
lane ``i``), runs ``advance_ensemble_<kind>`` on ranges of lanes (the loop
a single integrator runs, lane after lane; for a method that computes many
lanes' steps at once, ``advance_lanes_<kind>``: groups of lanes in
lockstep, see ``kernels.LANES_SOURCE``) on ``threads`` threads (the
compiled loops release the GIL), and writes each lane's state, workspace
and latched inputs back, so each lane ends exactly as the same call of
:meth:`Integrator.run_kernel` would leave it.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import codes
from ..codes import SAMPLE_COLUMNS
from . import kernels
from .base import AdvanceResult, Integrator

#: pools of worker threads by size (made once: an ensemble advances in many calls)
_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()
#: lanes (rounded to whole groups) one task of a threaded call runs at least
LANES_PER_TASK = 4


def default_threads() -> int:
    """Threads of an ensemble by default: one per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:      # not on Linux
        return max(1, os.cpu_count() or 1)


def _pool(threads: int) -> ThreadPoolExecutor:
    with _POOLS_LOCK:
        if threads not in _POOLS:
            _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="mcdea-lanes")
        return _POOLS[threads]


def _ranges(n: int, group: int, threads: int) -> list[tuple[int, int]]:
    """Lanes 0..n-1 cut into about ``4 threads`` ranges of whole groups (so
    that threads that finish early take more)."""
    groups = -(-n // group)
    tasks = max(1, min(groups, 4 * threads, -(-n // max(LANES_PER_TASK, group))))
    per = -(-groups // tasks)
    return [(g * group, min(n, (g + per) * group)) for g in range(0, groups, per)]


def run_lanes(integrators: Sequence[Integrator], inputs: Sequence[np.ndarray],
              t_end: Sequence[float], exact: Sequence[bool], rows: int,
              threads: int | None = None) -> list[tuple[AdvanceResult, np.ndarray]]:
    """One compiled call of every integrator (all with the same ``loop_lanes``)
    towards its own ``t_end``; ``inputs[i]`` is lane i's input array (the
    latched flags the loop changes are written back into it); ``rows``:
    room for samples per lane; ``threads``: threads to run the lanes on
    (default: :func:`default_threads`). Returns each lane's result and
    sample rows."""
    n = len(integrators)
    first = integrators[0]
    y = _rows([g.y for g in integrators])
    state = _rows([g.state for g in integrators])
    ctrl = np.stack([g.ctrl for g in integrators])
    ctrl[:, codes.C_MAX_STEPS] = 0.0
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
    width = first.method.lanes_width
    arrays = (y, state, ctrl, first.model.state_scale, u, ends, exacts, sample_dt, out, stages,
              work, mat, info, active)
    if width > 1:
        # groups of `width` lanes in lockstep: each group's series workspace, and
        # what each lane keeps between iterations
        groups = -(-n // width)
        arrays += (np.zeros((groups, *stages.shape[1:], width)), np.zeros((n, kernels.N_LANE_MEMO)))
    threads = default_threads() if threads is None else max(1, int(threads))
    ranges = _ranges(n, width, threads)
    if threads == 1 or len(ranges) == 1:
        for lo, hi in ranges:
            first.loop_lanes(lo, hi, *arrays)
    else:
        # each range writes only its own rows of the arrays
        for future in [_pool(threads).submit(first.loop_lanes, lo, hi, *arrays)
                       for lo, hi in ranges]:
            future.result()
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


class LaneBlock:
    """``count`` integrators of one model, method and controller whose arrays
    are the rows of shared arrays: one compiled call advances any of them
    with nothing gathered or written back (many short calls of the same
    lanes: the period map's ``2 n + 1`` trajectories). Each integrator keeps
    its methods (``reset``, ``set_fixed_step``, ...); they act on its rows."""

    def __init__(self, model, method, controller, count: int) -> None:
        self.integrators = [Integrator(model, method, controller, 0.0, None)
                            for _ in range(count)]
        first = self.integrators[0]
        self.y = np.stack([g.y for g in self.integrators])
        self.state = np.stack([g.state for g in self.integrators])
        self.ctrl = np.stack([g.ctrl for g in self.integrators])
        self.stages = np.stack([g.workspace[0] for g in self.integrators])
        self.work = np.stack([g.workspace[1] for g in self.integrators])
        self.mat = np.stack([g.workspace[2] for g in self.integrators])
        self.info = np.zeros((count, 5))
        for i, g in enumerate(self.integrators):
            g.y, g.state, g.ctrl = self.y[i], self.state[i], self.ctrl[i]
            g._stages, g._work, g._mat, g._info = (self.stages[i], self.work[i], self.mat[i],
                                                   self.info[i])
        self.loop = first.loop_lanes
        self.scale = first.model.state_scale
        self.width = first.method.lanes_width
        self.vectors = (np.zeros((-(-count // self.width), *self.stages.shape[1:], self.width)),
                        np.zeros((count, kernels.N_LANE_MEMO))) if self.width > 1 else ()

    def run(self, inputs: np.ndarray, t_end: float, exact: bool, rows: int,
            active: np.ndarray) -> tuple[list[AdvanceResult], np.ndarray]:
        """One call of the lanes with ``active[i] != 0`` towards ``t_end``;
        ``inputs``: one row per lane (the latched flags the loop changes stay
        in it); returns each lane's result and the sample rows (lanes,
        rows, columns)."""
        n = len(self.integrators)
        self.ctrl[:, codes.C_MAX_STEPS] = 0.0
        out = np.zeros((n, rows, len(SAMPLE_COLUMNS)))
        sample_dt = np.array([g.sample_period for g in self.integrators])
        self.loop(0, n, self.y, self.state, self.ctrl, self.scale, inputs, np.full(n, t_end),
                  np.full(n, 1 if exact else 0, dtype=np.int64), sample_dt, out, self.stages,
                  self.work, self.mat, self.info, active, *self.vectors)
        return [Integrator.result_of(self.info[i]) for i in range(n)], out


def _rows(vectors: list[np.ndarray]) -> np.ndarray:
    """One row per lane, zero-padded to the longest (the loop reads only the
    first entries of its row: inputs differ in length with piecewise drives)."""
    out = np.zeros((len(vectors), max(v.shape[0] for v in vectors)))
    for i, v in enumerate(vectors):
        out[i, :v.shape[0]] = v
    return out


__all__ = ["LaneBlock", "run_lanes"]
