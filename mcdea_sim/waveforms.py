"""Waveform commands: what a lab's function generator is set to, and what the device applies.

A DEA in a lab is driven through a high-voltage amplifier by a function
generator: the experimenter sets a DC offset, an AC amplitude, a frequency
and a phase, or a linear sweep, and the amplifier holds that waveform
exactly. A :class:`WaveformCommand` is one such setting; the device turns
it into a :class:`~mcdea_sim.signals.Waveform` segment that continues what
the membrane was doing (:func:`continue_segment`):

- a new frequency or sweep continues the running phase (no jump in the
  voltage); ``phase`` is an offset on that running phase, so changing it
  shifts the cosine by the difference (how the phase between the two
  membranes is set);
- a new ``dc`` or ``amplitude`` ramps linearly from the present values
  over ``ramp_time`` (0: a step);
- after a held voltage (a sample command), the waveform starts at its
  ``phase`` (phase 0 by default) from that voltage.

The same commands travel as ``std_msgs/Float64MultiArray`` messages whose
``layout.dim[0].label`` names the fields, comma-separated
(:func:`from_fields`, :meth:`WaveformCommand.fields`), and every change a
membrane makes is reported as an applied state (:func:`applied_state`,
:data:`APPLIED_STATE_FIELDS`): the recording holds them and a replay
re-applies them bit for bit (:func:`segment_from_state`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .signals import Constant, Cosine, Signal, Waveform

#: the fields of a waveform command, in the order :meth:`WaveformCommand.fields` gives them
FIELDS = ("dc", "amplitude", "frequency", "phase", "sweep_rate", "sweep_to", "ramp_time", "start")
#: the fields a waveform command message must carry; the others default
REQUIRED = ("dc", "amplitude", "frequency")
#: units of each field, for messages and the docs
UNITS = {"dc": "V", "amplitude": "V", "frequency": "Hz", "phase": "rad", "sweep_rate": "Hz/s",
         "sweep_to": "Hz", "ramp_time": "s", "start": "s of simulation time"}
#: the longest ramp a command may ask for, s
MAX_RAMP_TIME = 3600.0
#: the largest magnitude of a phase offset, rad
MAX_PHASE = 1000.0
#: the largest magnitude of a sweep rate, Hz/s
MAX_SWEEP_RATE = 1.0e5

#: the fields of an applied state: ``waveform`` 1 for a waveform segment,
#: 0 for a held voltage (a sample command or a timeout's safe voltage);
#: ``time`` the simulation time it took effect (s); ``volts`` the voltage at
#: that time; then the segment (:class:`~mcdea_sim.signals.Waveform`; a held
#: voltage is dc = dc_from = volts, amplitude 0); ``sweep_to`` is inf where
#: the segment names none (no sweep, or an upward sweep without end)
APPLIED_STATE_FIELDS = ("waveform", "time", "volts", "dc", "amplitude", "frequency", "phase",
                        "sweep_rate", "sweep_to", "ramp_time", "dc_from", "amplitude_from")

#: the kinds of refusal a waveform command can meet (counted per kind)
REFUSALS = ("layout", "not_finite", "frequency", "limits", "sweep", "ramp", "phase")


class CommandRefused(ValueError):
    """A waveform command that cannot be applied: ``kind`` (one of
    :data:`REFUSALS`) and a one-line message naming the field."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclasses.dataclass(frozen=True)
class WaveformCommand:
    """A function generator's setting for one membrane (SI units).

    ``sweep_to`` None: a downward sweep stops at 0 Hz, an upward one never
    (the device stops it at half its internal rate). ``start`` None: at the
    device tick where the command arrives; else at that simulation time
    (a past one at once, reported as late)."""
    dc: float
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0
    sweep_rate: float = 0.0
    sweep_to: float | None = None
    ramp_time: float = 0.0
    start: float | None = None

    def fields(self) -> tuple[tuple[str, ...], tuple[float, ...]]:
        """``(labels, values)`` of the message (unset optional fields left out)."""
        labels, values = [], []
        for name in FIELDS:
            value = getattr(self, name)
            if value is not None:
                labels.append(name)
                values.append(float(value))
        return tuple(labels), tuple(values)

    def check(self, v_min: float, v_max: float, max_frequency: float) -> None:
        """Refuse (:class:`CommandRefused`) a command the device cannot hold:
        a value that is not finite, a frequency below 0 or above
        ``max_frequency`` (half the internal rate), a voltage ``dc +-
        amplitude`` outside ``[v_min, v_max]``, a sweep that leaves the
        allowed frequencies, a negative or too long ramp."""
        for name in FIELDS:
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise CommandRefused("not_finite", f"waveform.{name} = {value!r}: must be a finite "
                                                   "number")
        for name in ("frequency", "sweep_to"):
            value = getattr(self, name)
            if value is not None and not 0.0 <= value <= max_frequency:
                raise CommandRefused("frequency", f"waveform.{name} = {value!r} Hz: allowed 0 to "
                                                  f"{max_frequency:g} Hz (half the internal rate)")
        if self.amplitude < 0:
            raise CommandRefused("limits", f"waveform.amplitude = {self.amplitude!r} V: must be 0 "
                                           "or more")
        low, high = self.dc - self.amplitude, self.dc + self.amplitude
        if low < v_min or high > v_max:
            raise CommandRefused("limits", f"waveform dc = {self.dc:g} V, amplitude = "
                                           f"{self.amplitude:g} V: the voltage {low:g} to {high:g} V "
                                           f"leaves the limits [{v_min:g}, {v_max:g}] V")
        if abs(self.sweep_rate) > MAX_SWEEP_RATE:
            raise CommandRefused("sweep", f"waveform.sweep_rate = {self.sweep_rate!r} Hz/s: allowed "
                                          f"-{MAX_SWEEP_RATE:g} to {MAX_SWEEP_RATE:g}")
        if (self.sweep_rate != 0 and self.sweep_to is not None
                and (self.sweep_to - self.frequency) * self.sweep_rate < 0):
            raise CommandRefused("sweep", f"waveform.sweep_to = {self.sweep_to:g} Hz: a sweep at "
                                          f"{self.sweep_rate:g} Hz/s from {self.frequency:g} Hz "
                                          "never reaches it")
        if not 0.0 <= self.ramp_time <= MAX_RAMP_TIME:
            raise CommandRefused("ramp", f"waveform.ramp_time = {self.ramp_time!r} s: allowed 0 to "
                                         f"{MAX_RAMP_TIME:g} s")
        if abs(self.phase) > MAX_PHASE:
            raise CommandRefused("phase", f"waveform.phase = {self.phase!r} rad: allowed "
                                          f"-{MAX_PHASE:g} to {MAX_PHASE:g}")

    def same_setting(self, other: WaveformCommand | None) -> bool:
        """Whether ``other`` sets the generator the same way (a refresh:
        the device keeps its running segment)."""
        return other is not None and dataclasses.replace(other, start=self.start) == self


def from_fields(labels: Sequence[str], values: Sequence[float]) -> WaveformCommand:
    """The command a message carries: ``labels`` (from ``layout.dim[0].label``,
    comma-separated) name ``values`` one for one. Refuses (kind
    ``layout``) a length that does not match, an unknown or repeated label,
    a missing required field."""
    labels = [label.strip() for label in labels]
    if len(labels) != len(values):
        raise CommandRefused("layout", f"waveform: {len(values)} values for {len(labels)} labels "
                                       f"({','.join(labels)}); label them with "
                                       f"layout.dim[0].label = '{','.join(FIELDS[:4])}'")
    unknown = [label for label in labels if label not in FIELDS]
    if unknown:
        raise CommandRefused("layout", f"waveform: unknown label {unknown[0]!r}; allowed labels: "
                                       f"{', '.join(FIELDS)}")
    if len(set(labels)) != len(labels):
        raise CommandRefused("layout", f"waveform: a label appears twice in {','.join(labels)}")
    missing = [name for name in REQUIRED if name not in labels]
    if missing:
        raise CommandRefused("layout", f"waveform: no {missing[0]!r}; the labels "
                                       f"{', '.join(REQUIRED)} are required")
    return WaveformCommand(**{label: float(v) for label, v in zip(labels, values, strict=True)})


def running_state(signal: Signal, t: float) -> tuple[float, float, float, float]:
    """``(dc, amplitude, phase, frequency)`` of what ``signal`` does at ``t``
    (phase: the cosine's argument, rad). A signal without an AC part is its
    voltage with amplitude 0."""
    if isinstance(signal, Waveform):
        dc, ac = signal.levels(t)
        return (float(dc), float(ac), float(signal.running_phase(t)),
                float(signal.frequency(np.array(t))))
    if isinstance(signal, Cosine):
        return signal.dc, signal.ac, 2.0 * math.pi * signal.freq * t + signal.phase, signal.freq
    return float(signal.at(np.array(t))), 0.0, 0.0, 0.0


def continue_segment(previous: Signal, previous_offset: float, command: WaveformCommand,
                     t: float, max_frequency: float = math.inf) -> Waveform:
    """The segment membrane takes from ``t`` for ``command``, continuing
    ``previous`` (its signal until ``t``; ``previous_offset``: the phase
    offset of the command that made it, 0 after a held voltage). An upward
    sweep without ``sweep_to`` stops at ``max_frequency``."""
    dc_from, ac_from, theta, _ = running_state(previous, t)
    if isinstance(previous, Waveform | Cosine):
        phase = theta + (command.phase - previous_offset)
    else:
        phase = command.phase   # from a held voltage: the cosine starts at its phase
    # the phase kept within +-pi: the same cosine, and the segment's numbers stay small
    phase = math.remainder(phase, 2.0 * math.pi)
    sweep_to = command.sweep_to
    if command.sweep_rate > 0 and sweep_to is None and math.isfinite(max_frequency):
        sweep_to = max_frequency
    ramp = command.ramp_time
    return Waveform(dc=command.dc, amplitude=command.amplitude, freq=command.frequency,
                    phase=phase, sweep_rate=command.sweep_rate,
                    sweep_to=None if command.sweep_rate == 0 else sweep_to,
                    ramp_time=ramp, dc_from=dc_from if ramp > 0 else command.dc,
                    amplitude_from=max(ac_from, 0.0) if ramp > 0 else command.amplitude, start=t)


def applied_state(signal: Signal, t: float) -> tuple[float, ...]:
    """The values of :data:`APPLIED_STATE_FIELDS` for ``signal`` applied at ``t``
    (a :class:`~mcdea_sim.signals.Waveform` or a held :class:`Constant`)."""
    if isinstance(signal, Waveform):
        dc0, ac0 = signal.start_values
        sweep_to = math.inf if signal.sweep_to is None else signal.sweep_to
        return (1.0, t, float(signal.at(np.array(t))), signal.dc, signal.amplitude, signal.freq,
                signal.phase, signal.sweep_rate, sweep_to, signal.ramp_time, dc0, ac0)
    volts = float(signal.at(np.array(t)))
    return (0.0, t, volts, volts, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, volts, 0.0)


def segment_from_state(values: Sequence[float]) -> Signal:
    """The signal an applied state describes (the inverse of
    :func:`applied_state`): the same numbers, so a replay applies the same
    segment bit for bit."""
    state = dict(zip(APPLIED_STATE_FIELDS, (float(v) for v in values), strict=True))
    if state["waveform"] == 0.0:
        return Constant(value=state["volts"])
    sweep_to = state["sweep_to"] if math.isfinite(state["sweep_to"]) else None
    return Waveform(dc=state["dc"], amplitude=state["amplitude"], freq=state["frequency"],
                    phase=state["phase"], sweep_rate=state["sweep_rate"], sweep_to=sweep_to,
                    ramp_time=state["ramp_time"], dc_from=state["dc_from"],
                    amplitude_from=state["amplitude_from"], start=state["time"])


class Pending:
    """Waveform commands that name a future start, per membrane, in time
    order (the order of arrival among equal starts)."""

    def __init__(self) -> None:
        self._items: list[tuple[float, int, int, WaveformCommand]] = []
        self._arrivals = 0

    def __len__(self) -> int:
        return len(self._items)

    def add(self, side: int, start: float, command: WaveformCommand) -> None:
        self._arrivals += 1
        self._items.append((start, self._arrivals, side, command))
        self._items.sort(key=lambda item: item[:2])

    def clear(self, side: int) -> int:
        """Drop membrane ``side``'s pending commands; how many there were."""
        before = len(self._items)
        self._items = [item for item in self._items if item[2] != side]
        return before - len(self._items)

    def commands(self, side: int) -> list[WaveformCommand]:
        return [item[3] for item in self._items if item[2] == side]

    def next_start(self) -> float:
        """The earliest pending start, s (inf: none)."""
        return self._items[0][0] if self._items else math.inf

    def pop_due(self, until: float) -> tuple[float, int, WaveformCommand] | None:
        """The earliest command starting at or before ``until``, removed; None if none."""
        if not self._items or self._items[0][0] > until:
            return None
        start, _, side, command = self._items.pop(0)
        return start, side, command


def schedule(signal: Signal) -> list[tuple[float, WaveformCommand]]:
    """A scene's drive signal as a function generator's settings: ``(time,
    command)`` pairs, time in s from the drive's start (the first at 0), so
    that the segments :func:`continue_segment` makes from them give the
    signal from its time 0 on (a cosine as dc, amplitude, frequency and
    phase, a chirp as a sweep, a step, a ramp and held or linear samples as
    dc steps and ramps)."""
    from .signals import Chirp, FixedPower, Piecewise, Ramp, Step

    if isinstance(signal, FixedPower):
        signal = signal.as_cosine()
    if isinstance(signal, Constant):
        return [(0.0, WaveformCommand(dc=signal.value))]
    if isinstance(signal, Cosine):
        return [(0.0, WaveformCommand(dc=signal.dc, amplitude=signal.ac, frequency=signal.freq,
                                      phase=signal.phase))]
    if isinstance(signal, Chirp):
        # the chirp's phase at time 0 (before its start it runs at f_start)
        phase = math.remainder(signal.phase - 2.0 * math.pi * signal.f_start * signal.start,
                               2.0 * math.pi)
        hold = WaveformCommand(dc=signal.dc, amplitude=signal.ac, frequency=signal.f_start,
                               phase=phase)
        sweep = dataclasses.replace(hold, sweep_rate=(signal.f_end - signal.f_start)
                                    / signal.duration, sweep_to=signal.f_end)
        return ([(0.0, hold)] if signal.start > 0 else []) + [(signal.start, sweep)]
    if isinstance(signal, Step):
        return [(0.0, WaveformCommand(dc=signal.before)),
                (signal.time, WaveformCommand(dc=signal.after))]
    if isinstance(signal, Ramp):
        return [(0.0, WaveformCommand(dc=signal.start_v)),
                (signal.t_start, WaveformCommand(dc=signal.end_v,
                                                 ramp_time=signal.t_end - signal.t_start))]
    if isinstance(signal, Piecewise):
        times, values = signal.times, signal.values
        out = [(0.0, WaveformCommand(dc=values[0]))]
        if signal.hold:
            return out + [(t, WaveformCommand(dc=v)) for t, v in zip(times[1:], values[1:],
                                                                     strict=True)]
        return out + [(times[i], WaveformCommand(dc=values[i + 1],
                                                 ramp_time=times[i + 1] - times[i]))
                      for i in range(len(times) - 1)]
    if isinstance(signal, Waveform):
        return [(0.0, WaveformCommand(dc=signal.dc, amplitude=signal.amplitude,
                                      frequency=signal.freq, phase=signal.phase,
                                      sweep_rate=signal.sweep_rate, sweep_to=signal.sweep_to))]
    raise ValueError(f"a {signal.kind} signal has no waveform schedule")
