"""Ensembles: many trajectories advanced in one compiled call.

An :class:`Ensemble` holds N :class:`~mcdea_sim.simulator.Simulator` lanes
of the same set of effects (so one compiled module serves them all), each
with its own parameter values, drive, initial state and step size. Each
round gathers the lanes' next call of the compiled loop into arrays (row
``i`` is lane ``i``), runs them in parallel over numba's threads
(``advance_ensemble``, a ``prange`` over lanes of the same loop a single
simulator runs) and hands each lane its result, so guard events, failed
steps, resets, the stability guard and switches to ``rosenbrock23`` happen
per lane exactly as they would alone: each lane's samples are bit for bit
those of the same simulator run alone (``tests/test_ensemble.py``).

Lanes that stop for an event are given their next call in the next round
while the others wait; a lane whose step fails is held and restarted as a
single simulator would be, and does not stop the others.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np

from .integrators import kernels as K
from .integrators.base import Integrator
from .model import SAMPLE_COLUMNS
from .simulator import KernelRequest, Samples, Simulator


class Ensemble:
    """N simulators of one set of effects, advanced together.

    Parameters
    ----------
    lanes:
        The simulators (each keeps its own state, events and counters;
        ``lanes[i].events`` are lane i's guard events).
    threads:
        numba threads for the parallel loop (default: numba's, one per core).
    """

    def __init__(self, lanes: Sequence[Simulator], threads: int | None = None) -> None:
        if not lanes:
            raise ValueError("an ensemble needs at least one lane")
        sources = {lane.model.source for lane in lanes}
        if len(sources) != 1:
            raise ValueError("ensemble lanes must enable the same effects (one compiled model)")
        self.lanes = list(lanes)
        self.threads = threads

    @classmethod
    def from_scene(cls, scene, overrides: Sequence[Mapping[str, Any]],
                   sample_period: float | None = None, threads: int | None = None) -> Ensemble:
        """One lane per mapping of scene overrides (``{"device.gap": 1.3e-3,
        "drive.I.freq": 40.0}``, as ``--set`` takes them)."""
        from . import scenes
        lanes = [scenes.with_overrides(scene, dict(o)).simulator(sample_period) for o in overrides]
        return cls(lanes, threads)

    def __len__(self) -> int:
        return len(self.lanes)

    @property
    def t(self) -> np.ndarray:
        return np.array([lane.t for lane in self.lanes])

    def run(self, duration: float) -> list[Samples]:
        """Offline run of every lane for ``duration`` s from its current time."""
        return self.advance([lane.t + duration for lane in self.lanes], exact=True)

    def advance(self, to_time: float | Sequence[float], exact: bool = False) -> list[Samples]:
        """Advance every lane towards ``to_time`` (one time, or one per lane);
        returns each lane's samples (see :meth:`Simulator.advance`)."""
        ends = np.broadcast_to(np.asarray(to_time, dtype=float), (len(self.lanes),))
        plans = [lane.advance_plan(float(end), exact) for lane, end in zip(self.lanes, ends)]
        results: list[Samples | None] = [None] * len(self.lanes)
        pending: dict[int, KernelRequest] = {}
        for i, plan in enumerate(plans):
            self._start(i, plan, pending, results)
        saved_threads = numba.get_num_threads()
        if self.threads is not None:
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
        try:
            while pending:
                # lanes that switched method (stiff_switch) run in their own group
                groups: dict[int, list[int]] = {}
                for i in pending:
                    groups.setdefault(id(self.lanes[i].integrator.kernels), []).append(i)
                for members in groups.values():
                    replies = self._run_group(members, pending)
                    for i, reply in zip(members, replies):
                        del pending[i]
                        self._send(i, plans[i], reply, pending, results)
        finally:
            numba.set_num_threads(saved_threads)
        return results  # type: ignore[return-value]

    @staticmethod
    def _start(i, plan, pending, results) -> None:
        try:
            pending[i] = next(plan)
        except StopIteration as done:
            results[i] = done.value

    @staticmethod
    def _send(i, plan, reply, pending, results) -> None:
        try:
            pending[i] = plan.send(reply)
        except StopIteration as done:
            results[i] = done.value

    def _run_group(self, members: list[int], pending: dict[int, KernelRequest]) -> list[tuple]:
        """One compiled call for lanes ``members`` (all with the same kernels)."""
        sims = [self.lanes[i] for i in members]
        integrators: list[Integrator] = [s.integrator for s in sims]
        requests = [pending[i] for i in members]
        n = len(members)
        first = integrators[0]
        y = _rows([g.y for g in integrators])
        state = _rows([g.state for g in integrators])
        ctrl = np.stack([g.ctrl for g in integrators])
        ctrl[:, K.C_MAX_STEPS] = 0.0
        u = _rows([s.inputs for s in sims])
        t_end = np.array([r.t_end for r in requests])
        exact = np.array([1 if r.exact else 0 for r in requests], dtype=np.int64)
        sample_dt = np.array([g.sample_period for g in integrators])
        rows = max(r.rows for r in requests)
        out = np.zeros((n, rows, len(SAMPLE_COLUMNS)))
        stages = np.stack([g.workspace[0] for g in integrators])
        work = np.stack([g.workspace[1] for g in integrators])
        mat = np.stack([g.workspace[2] for g in integrators])
        info = _rows([np.zeros(5)] * n)
        active = np.ones(n, dtype=np.int64)
        first.kernels.advance_ensemble(y, state, ctrl, first.model.state_scale, u, t_end, exact,
                                       sample_dt, out, stages, work, mat, info, active)
        replies = []
        for row, (sim, g) in enumerate(zip(sims, integrators)):
            g.y[:] = y[row, :g.y.shape[0]]
            g.state[:] = state[row, :g.state.shape[0]]
            sim.inputs[:] = u[row, :sim.inputs.shape[0]]   # latched flags the loop changed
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


__all__ = ["Ensemble"]
