"""Ensembles: many trajectories advanced in one compiled call.

An :class:`Ensemble` holds N :class:`~mcdea_sim.simulator.Simulator` lanes
of the same set of effects (so one compiled module serves them all), each
with its own parameter values, drive, initial state and step size. Each
round gathers the lanes' next call of the compiled loop into arrays (row
``i`` is lane ``i``), runs them on several threads (``integrators.lanes``:
ranges of lanes of the same loop a single simulator runs; ``taylor`` steps
groups of lanes in lockstep, their series on vectors) and hands each lane
its result, so guard events, failed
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

import numpy as np

from .integrators import lanes
from .simulator import KernelRequest, Samples, Simulator


class Ensemble:
    """N simulators of one set of effects, advanced together.

    Parameters
    ----------
    lanes:
        The simulators (each keeps its own state, events and counters;
        ``lanes[i].events`` are lane i's guard events).
    threads:
        threads the lanes run on (default: one per core this process may use).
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
        while pending:
            # one group per compiled loop: lanes that switched method
            # (stiff_switch) or have another controller run in their own
            groups: dict[int, list[int]] = {}
            for i in pending:
                groups.setdefault(id(self.lanes[i].integrator.loop_lanes), []).append(i)
            for members in groups.values():
                replies = self._run_group(members, pending)
                for i, reply in zip(members, replies):
                    del pending[i]
                    self._send(i, plans[i], reply, pending, results)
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
        """One compiled call for lanes ``members`` (all with the same loop)."""
        sims = [self.lanes[i] for i in members]
        requests = [pending[i] for i in members]
        return lanes.run_lanes([s.integrator for s in sims], [s.inputs for s in sims],
                               [r.t_end for r in requests], [r.exact for r in requests],
                               max(r.rows for r in requests), threads=self.threads)


__all__ = ["Ensemble"]
