"""The command model of a twin: what every member gets as the voltage of
each membrane (:class:`CommandModel`).

Two kinds of commands. **Exact** ones, the device's own record of what it
applied and when (``applied_command`` and ``applied_state`` of our device,
the applied changes of our recordings): held voltages as a zero-order hold
that changes at their effect times, and waveform segments evaluated as the
device evaluates them, so the members get exactly the device's input.
**Requested** ones, commands whose time is only when they were sent (a
foreign device, the command topics): the knots of a piecewise-linear
voltage, a stream's samples at the middle of their hold intervals."""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence

import numpy as np

from ...signals import Constant, Piecewise, Signal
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
#: exact commands remembered per membrane to drop a second copy (the device
#: reports each change on two topics, which may come hundreds apart)
SEEN = 4096
#: an exact command this soon after the start of a window is applied at its
#: start, s (the times of a window and of a command, sums of floats, differ
#: by ulps where they are meant to be equal; a break of a command table
#: closer than the Taylor series' BREAK_EPS to the start of a step is taken
#: for the current one, and the command then came a whole step late: the
#: twin's coverage fell from 99 % to 59 %)
SNAP_S = 1e-9
#: two reports of one change are this close in time at most, s (a float64
#: ROS time in seconds is exact to 0.24 us; a stamp in ns exactly)
SAME_CHANGE_S = 1e-6


class CommandModel:
    """Per membrane, what the members get: the device's exact commands (a
    time line of held voltages and waveform segments, :meth:`add_exact`,
    :meth:`add_signal`) or requested ones (the knots ``(t, V)`` of a
    piecewise-linear voltage, :meth:`add`; None: the scene's drive, until
    the first command).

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
        #: per membrane, the exact commands ``(t, volts or Signal)`` in time
        #: order, from the one in force at the twin's time on
        self.exact: list[list[tuple[float, float | Signal]]] = [[], []]
        #: per membrane, the exact command's signal the lanes hold now (None:
        #: none given yet)
        self._exact_given: list[Signal | None] = [None, None]
        #: every held voltage its own piece (an exact cut at its time): for
        #: members whose steps do not stop at a table's breaks (``dop853``
        #: steps across each jump of a hold table, and its error there
        #: biased the viscosity: 51 % coverage on a device of the set)
        self.cut_every_change = False
        #: per membrane, the latest exact commands received (a second copy is dropped)
        self._seen = [({}, collections.deque()), ({}, collections.deque())]
        #: per membrane, the time of the latest exact command, s
        self._newest = [-math.inf, -math.inf]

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
        on a stream the two differ by the hold's ripple. On a membrane that
        has exact commands (the device's record, :meth:`add_exact`) a
        requested one is only counted (``commands_superseded``)."""
        if side not in (0, 1) or not math.isfinite(volts) or not math.isfinite(t):
            return
        if self.exact[side]:   # the device's own record of this membrane rules
            self.counts["commands_superseded"] += 1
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

    def add_exact(self, t: float, side: int, value: float | Signal, now: float) -> None:
        """An exact command on membrane ``side``: the device applied ``value``
        (held volts, or a waveform segment that starts at ``t``) at ``t`` (s),
        the twin being at ``now``. Commands may come out of order within the
        window not yet run, and twice (two topics: the second is dropped).
        One older than ``now`` (its window is assimilated) is applied at
        ``now``, counted as late, unless a later command is known already
        (then it no longer holds: counted as late, dropped)."""
        if side not in (0, 1) or not math.isfinite(t):
            return
        if not isinstance(value, Signal) and not math.isfinite(value):
            return
        entry = (float(t), value if isinstance(value, Signal) else float(value))
        if self._seen_before(side, entry):   # the same change from a second topic
            return
        self.counts["commands"] += 1
        if t < now:
            if t < now - SNAP_S:   # not an ulp of float noise: late
                self.counts["commands_late"] += 1
            if t < self._newest[side]:   # a newer one is known: it holds
                return
            t = now   # a segment is time-absolute: from now on, as the device ran it
        self._newest[side] = max(self._newest[side], entry[0])
        # the device's record replaces the requested commands on this side
        self.knots[side], self._knots_changed[side] = None, False
        timeline = self.exact[side]
        at = len(timeline)
        while at > 0 and timeline[at - 1][0] > t:
            at -= 1
        timeline.insert(at, (float(t), entry[1]))

    def _seen_before(self, side: int, entry: tuple[float, float | Signal]) -> bool:
        """Whether ``entry`` (t, value) is a change already received (the same
        value within :data:`SAME_CHANGE_S`); remembers it if not."""
        seen, order = self._seen[side]
        slot = math.floor(entry[0] / SAME_CHANGE_S)
        for near in (slot - 1, slot, slot + 1):
            for t in seen.get((near, entry[1]), ()):
                if abs(t - entry[0]) <= SAME_CHANGE_S:
                    return True
        key = (slot, entry[1])
        seen.setdefault(key, []).append(entry[0])
        order.append(key)
        if len(order) > SEEN:
            old = order.popleft()
            times = seen[old]
            times.pop(0)
            if not times:
                del seen[old]
        return False

    def add_signal(self, t: float, side: int, signal: Signal, now: float) -> None:
        """A waveform segment the device applied on membrane ``side`` at ``t``
        (s): :meth:`add_exact`."""
        self.add_exact(t, side, signal, now)

    def exact_pieces(self, now: float, t_end: float) -> list[tuple[float, list[Signal | None]]]:
        """The window ``[now, t_end)`` of the exact commands as pieces
        ``(t_from, [signal of I, signal of II])``, each piece running to the
        next one's ``t_from`` (the last to ``t_end``); None: the side keeps
        the signal it has. Held voltages in a row are one zero-order-hold
        table (one piece for a whole stream); a waveform segment, and the
        first held voltage after one, start a piece. With
        :attr:`cut_every_change` every held voltage starts one."""
        cuts: dict[float, list[Signal | None]] = {}
        for side in (0, 1):
            timeline = self.exact[side]
            first = 0   # the command in force at now
            while first + 1 < len(timeline) and timeline[first + 1][0] <= now:
                first += 1
            del timeline[:first]
            if not timeline:
                continue
            runs: list[tuple[float, list[tuple[float, float]] | Signal]] = []
            for t, value in timeline:
                if t >= t_end:
                    break
                if t - now < SNAP_S:   # at the window's start (float noise of the times)
                    t = now
                if isinstance(value, Signal):
                    runs.append((t, value))
                elif runs and isinstance(runs[-1][1], list) and not self.cut_every_change:
                    held = runs[-1][1]
                    if held[-1][0] == t:
                        held[-1] = (t, value)
                    else:
                        held.append((t, value))
                else:
                    runs.append((t, [(t, value)]))
            for t, run in runs:
                if isinstance(run, list):
                    if len(run) == 1:
                        signal: Signal = Constant(value=run[0][1])
                    else:
                        signal = Piecewise(times=tuple(k[0] for k in run),
                                           values=tuple(k[1] for k in run), hold=True)
                else:
                    signal = run
                if t == now and signal == self._exact_given[side]:
                    continue   # the lanes hold it already
                cuts.setdefault(t, [None, None])[side] = signal
        return sorted(cuts.items())

    def give(self, side: int, signal: Signal) -> None:
        """Every lane takes ``signal`` on membrane ``side`` now (one encoding,
        :func:`~.members.share_signal`)."""
        if isinstance(signal, Constant):   # each lane's hot path: only the held value changes
            for lane in self.lanes:
                lane.set_command(side, signal.value)
        else:
            share_signal(self.lanes, side, signal)
        self._exact_given[side] = signal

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
            self._exact_given[side] = None

