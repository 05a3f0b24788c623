"""The command model of a twin: the voltage commands of each membrane as
the knots of a piecewise-linear voltage that every member gets
(:class:`CommandModel`)."""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence

import numpy as np

from ...signals import Constant, Piecewise
from .members import share_signal

#: a step command becomes a ramp this short, s (the members' input stays
#: continuous; the adaptive step shrinks over it as over a jump); knots of
#: the command model are at least this far apart (a command late or out of
#: order is put after the last knot by this much: a segment of a few ulp
#: with a voltage change across it is a slope of 1e20 V/s, whose Taylor
#: series wrecked the members' state)
JUMP_S = 1e-6
#: the scene's drive before the first command is sampled this often, s
DRIVE_KNOT_S = 1e-4


class CommandModel:
    """Per membrane, the knots ``(t, V)`` of the piecewise-linear voltage the
    members get (None: the scene's drive, until the first command).

    Parameters
    ----------
    lanes:
        The members (the first one's drive gives the knots before the first
        command).
    counts:
        The twin's counters (``commands``, ``commands_late`` are counted here).
    dense_interval:
        A command this soon after the previous one is a sample of a stream, s.
    """

    def __init__(self, lanes: Sequence, counts: collections.Counter, dense_interval: float) -> None:
        self.lanes = lanes
        self.counts = counts
        self.dense_interval = dense_interval
        #: per membrane, the knots (t, V) (None: the scene's drive, until the first command)
        self.knots: list[list[tuple[float, float]] | None] = [None, None]
        self._last_command: list[tuple[float, float] | None] = [None, None]
        self._knots_changed = [False, False]
        self._streaming = [False, False]

    def add(self, t: float, side: int, volts: float, now: float) -> None:
        """A voltage command on membrane ``side`` (0 = I) from ``t`` on (s), the
        twin being at ``now`` (s); commands come in time order (one arriving
        before the last is applied at the last one's time, counted as late).

        The members get the commands as a piecewise-linear voltage (one
        compiled call per update, however many commands): a command that
        follows the previous one within ``dense_interval`` is a sample of a
        stream (a knot at the middle of its hold interval, the interval
        estimated from the previous one), any other a step (a jump within
        :data:`JUMP_S`). The device holds each command (zero-order hold);
        on a stream the two differ by the hold's ripple."""
        if side not in (0, 1) or not math.isfinite(volts) or not math.isfinite(t):
            return
        self.counts["commands"] += 1
        floor = now
        last = self._last_command[side]
        if last is not None:
            floor = max(floor, last[0])
        if t < floor:   # its window is assimilated (or it is older than the last command)
            self.counts["commands_late"] += 1
            t = floor
        knots = self.knots[side]
        if knots is None:
            knots = self.knots[side] = self._drive_knots(side, t, now)
        start = max(now, knots[-1][0])
        self._streaming[side] = last is not None and 0.0 < t - last[0] <= self.dense_interval
        if self._streaming[side]:
            at = max(t + 0.5 * (t - last[0]), start + JUMP_S)
            knots.append((at, float(volts)))
        else:
            before = knots[-1][1]
            at = max(t, start + JUMP_S)
            knots.append((at, before))
            knots.append((at + JUMP_S, float(volts)))
        self._last_command[side] = (float(t), float(volts))
        self._knots_changed[side] = True

    def _drive_knots(self, side: int, t: float, now: float) -> list[tuple[float, float]]:
        """Knots of the scene's drive from the twin's time ``now`` to ``t`` (the
        first command on ``side``), every :data:`DRIVE_KNOT_S` (one when it is
        constant)."""
        signal = self.lanes[0].signals[side]
        times = [now]
        if not isinstance(signal, Constant) and t > now:
            times = list(np.arange(now, t, DRIVE_KNOT_S))
        values = signal.at(np.array(times))
        return [(float(a), float(b)) for a, b in zip(times, values)]

    @property
    def streaming(self) -> bool:
        """Whether the last commands on a membrane came as a stream (within
        ``dense_interval`` of each other)."""
        return any(self._streaming)

    def apply(self, now: float) -> None:
        """Give every lane the knots from the twin's time ``now`` on (one table
        per membrane, only when commands came)."""
        for side in (0, 1):
            knots = self.knots[side]
            if knots is None or not self._knots_changed[side]:
                continue
            times = np.array([k[0] for k in knots])
            values = np.array([k[1] for k in knots])
            first = max(int(np.searchsorted(times, now, side="right")) - 1, 0)
            times, values = times[first:], values[first:]
            if times[0] < now:   # the value now, as the first knot
                values[0] = np.interp(now, times, values) if len(times) > 1 else values[0]
                times[0] = now
            self.knots[side] = list(zip(times.tolist(), values.tolist()))
            if len(times) == 1:
                signal = Constant(value=float(values[0]))
            else:
                signal = Piecewise(times=tuple(times.tolist()), values=tuple(values.tolist()),
                                   hold=False)
            share_signal(self.lanes, side, signal)
            self._knots_changed[side] = False
