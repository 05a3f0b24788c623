"""Drive signals: the voltage commanded on each membrane as a function of time.

Each signal is a small frozen dataclass with ``at(t)`` (numpy) and
``frequency(t)`` (the drive frequency, Hz, for analysis). For the compiled
right-hand side a signal is encoded in a fixed slot of the input array
``u`` (kind code plus up to :data:`N_PARAMS` numbers; a piecewise signal's
samples go to the end of ``u``), and :func:`signal_value` evaluates it in
compiled code at the exact stage time, so offline runs see the continuous
signal. The model's parameters follow the two sides' blocks in ``u``
(:data:`U_PARAMETERS`). Real-time commands are :class:`Constant` signals replaced at the
time each command arrives (zero-order hold).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from .params import ConfigError, Params, is_finite_number, param, quote
from .signal_layout import (  # noqa: F401 (the layout of u, named here too)
    CHIRP,
    CONSTANT,
    COSINE,
    N_FLAGS,
    N_PARAMS,
    PIECEWISE,
    RAMP,
    STEP,
    TWO_PI,
    U_ENABLED,
    U_FLAGS,
    U_KIND,
    U_PARAMETERS,
    U_PARAMS,
    U_SIDE,
    WAVEFORM,
)

#: the compiled functions of the signals, in :mod:`mcdea_sim.ground_kernels`
#: (importing numba only when one is used); still importable from here
KERNELS = ("chirp_phase", "signal_value", "waveform_phase", "waveform_weight", "waveform_value",
           "_other_signal_value")


def __getattr__(name: str):
    if name in KERNELS:
        from . import ground_kernels
        return getattr(ground_kernels, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class Signal(Params):
    """Base of all drive signals.

    To add a new signal: a frozen dataclass subclass with its fields, a
    ``kind`` name, ``at``, ``frequency``, ``encode`` and, for a periodic
    drive, ``ac_frequency``; a kind code and a branch in
    :func:`_other_signal_value`; an entry in :data:`SIGNALS`; a case in
    ``tests/test_signals.py`` with its closed form. Scenes, the nodes and
    the bad-input tests take it from :data:`SIGNALS`.
    """

    kind: ClassVar[str] = ""
    code: ClassVar[int] = CONSTANT

    def at(self, t: np.ndarray) -> np.ndarray:
        """Commanded voltage at times ``t``, V (numpy)."""
        raise NotImplementedError

    def frequency(self, t: np.ndarray) -> np.ndarray:
        """Drive frequency, Hz (0 where the signal does not oscillate)."""
        return np.zeros_like(np.asarray(t, dtype=float))

    def encode(self) -> tuple[list[float], np.ndarray | None, np.ndarray | None]:
        """(parameters for u, sample times, sample values)."""
        raise NotImplementedError

    def ac_frequency(self) -> float | None:
        """The one frequency of a periodic drive with an AC part, Hz (what
        a campaign's steady state is measured over); None for any other."""
        return None


@dataclasses.dataclass(frozen=True)
class Constant(Signal):
    """A constant voltage (also how real-time commands are held)."""
    kind = "constant"
    code = CONSTANT
    section = "drive"
    value: float = param(0.0, "V", "voltage", -1e6, 1e6)

    def at(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.value)

    def encode(self):
        return [self.value], None, None


@dataclasses.dataclass(frozen=True)
class Cosine(Signal):
    """``dc + ac cos(2 pi freq t + phase)``: the paper's DC plus AC drive."""
    kind = "cosine"
    code = COSINE
    section = "drive"
    dc: float = param(0.0, "V", "DC voltage", -1e6, 1e6)
    ac: float = param(0.0, "V", "AC amplitude", 0.0, 1e6)
    freq: float = param(0.0, "Hz", "drive frequency", 0.0, 1e6)
    phase: float = param(0.0, "rad", "phase theta", -1e3, 1e3)

    def at(self, t):
        t = np.asarray(t, dtype=float)
        return self.dc + self.ac * np.cos(TWO_PI * self.freq * t + self.phase)

    def frequency(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.freq)

    def encode(self):
        return [self.dc, self.ac, self.freq, self.phase], None, None

    def ac_frequency(self):
        return self.freq if self.ac > 0 and self.freq > 0 else None


@dataclasses.dataclass(frozen=True)
class FixedPower(Signal):
    """DC plus AC at a fixed mean square ``Ea = dc^2 + ac^2/2`` and ratio
    ``ac/dc`` (the paper's case b)."""
    kind = "fixed_power"
    code = COSINE
    section = "drive"
    rms: float = param(2130.0, "V", "sqrt(Ea), root mean square voltage", 0.0, 1e6)
    ratio: float = param(1.0, "-", "AC/DC amplitude ratio", 0.0, 1e3)
    freq: float = param(0.0, "Hz", "drive frequency", 0.0, 1e6)
    phase: float = param(0.0, "rad", "phase theta", -1e3, 1e3)

    def as_cosine(self) -> Cosine:
        dc = self.rms / math.sqrt(1.0 + 0.5 * self.ratio**2)
        return Cosine(dc=dc, ac=self.ratio * dc, freq=self.freq, phase=self.phase)

    def at(self, t):
        return self.as_cosine().at(t)

    def frequency(self, t):
        return self.as_cosine().frequency(t)

    def encode(self):
        return self.as_cosine().encode()

    def ac_frequency(self):
        return self.freq if self.ratio > 0 and self.freq > 0 else None


@dataclasses.dataclass(frozen=True)
class Chirp(Signal):
    """``dc + ac cos(phase(t) + phase0)`` with the frequency going linearly from
    ``f_start`` to ``f_end`` over ``duration`` from ``start``; backward when
    ``f_start > f_end``. Holds ``f_end`` afterwards."""
    kind = "chirp"
    code = CHIRP
    section = "drive"
    dc: float = param(0.0, "V", "DC voltage", -1e6, 1e6)
    ac: float = param(0.0, "V", "AC amplitude", 0.0, 1e6)
    f_start: float = param(0.0, "Hz", "frequency at the start", 0.0, 1e6)
    f_end: float = param(120.0, "Hz", "frequency at the end", 0.0, 1e6)
    duration: float = param(120.0, "s", "sweep duration", 0.0, 1e7, low_open=True)
    start: float = param(0.0, "s", "sweep start time", 0.0, 1e7)
    phase: float = param(0.0, "rad", "phase offset", -1e3, 1e3)

    def _phase(self, t):
        tau = np.asarray(t, dtype=float) - self.start
        inside = np.clip(tau, 0.0, self.duration)
        rate = (self.f_end - self.f_start) / self.duration
        phase = TWO_PI * (self.f_start * inside + 0.5 * rate * inside**2)
        phase = phase + TWO_PI * self.f_start * np.minimum(tau, 0.0)
        return phase + TWO_PI * self.f_end * np.maximum(tau - self.duration, 0.0)

    def at(self, t):
        return self.dc + self.ac * np.cos(self._phase(t) + self.phase)

    def frequency(self, t):
        tau = np.clip(np.asarray(t, dtype=float) - self.start, 0.0, self.duration)
        return self.f_start + (self.f_end - self.f_start) * tau / self.duration

    def encode(self):
        return [self.dc, self.ac, self.f_start, self.f_end, self.start, self.duration,
                self.phase], None, None


@dataclasses.dataclass(frozen=True)
class Step(Signal):
    """``before`` until ``time``, then ``after``."""
    kind = "step"
    code = STEP
    section = "drive"
    before: float = param(0.0, "V", "voltage before the step", -1e6, 1e6)
    after: float = param(0.0, "V", "voltage after the step", -1e6, 1e6)
    time: float = param(0.0, "s", "step time", 0.0, 1e7)

    def at(self, t):
        return np.where(np.asarray(t, dtype=float) >= self.time, self.after, self.before)

    def encode(self):
        return [self.before, self.after, self.time], None, None


@dataclasses.dataclass(frozen=True)
class Ramp(Signal):
    """``start_v`` until ``t_start``, linear to ``end_v`` at ``t_end``, then held."""
    kind = "ramp"
    code = RAMP
    section = "drive"
    start_v: float = param(0.0, "V", "voltage before the ramp", -1e6, 1e6)
    end_v: float = param(0.0, "V", "voltage after the ramp", -1e6, 1e6)
    t_start: float = param(0.0, "s", "ramp start", 0.0, 1e7)
    t_end: float = param(1.0, "s", "ramp end", 0.0, 1e7)

    def __post_init__(self):
        super().__post_init__()
        if self.t_end <= self.t_start:
            raise ConfigError(f"{self.section}.t_end = {self.t_end!r} must be after t_start = {self.t_start!r}")

    def at(self, t):
        return np.interp(np.asarray(t, dtype=float), [self.t_start, self.t_end],
                         [self.start_v, self.end_v])

    def encode(self):
        return [self.start_v, self.end_v, self.t_start, self.t_end], None, None


@dataclasses.dataclass(frozen=True)
class Piecewise(Signal):
    """Voltage from samples: linear between them (``hold: false``) or held
    until the next one (``hold: true``, zero-order hold)."""
    kind = "piecewise"
    code = PIECEWISE
    section = "drive"
    times: tuple = param((0.0,), None, "sample times, s, increasing")
    values: tuple = param((0.0,), None, "sample voltages, V")
    hold: bool = param(False, None, "zero-order hold instead of linear")

    def __post_init__(self):
        times = _float_tuple(f"{self.section}.times", self.times)
        values = _float_tuple(f"{self.section}.values", self.values)
        if len(times) != len(values) or not times:
            raise ConfigError(f"{self.section}.values: need as many values as times "
                              f"(got {len(values)} values, {len(times)} times)")
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise ConfigError(f"{self.section}.times: must be strictly increasing")
        if not isinstance(self.hold, bool):
            raise ConfigError(f"{self.section}.hold = {self.hold!r}: allowed values are true, false")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    def at(self, t):
        t = np.asarray(t, dtype=float)
        times, values = np.array(self.times), np.array(self.values)
        if self.hold:
            idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
            return values[idx]
        return np.interp(t, times, values)

    def encode(self):
        linear = 0.0 if self.hold else 1.0
        return [float(len(self.times)), linear], np.array(self.times), np.array(self.values)


@dataclasses.dataclass(frozen=True)
class Waveform(Signal):
    """One segment of a function generator's output, from ``start`` on:
    ``dc(t) + amplitude(t) cos(phase + 2 pi integral of f)``.

    ``dc`` and ``amplitude`` move linearly from ``dc_from`` and
    ``amplitude_from`` to their values over ``ramp_time`` (0: at once); the
    frequency starts at ``freq`` and changes at ``sweep_rate`` Hz/s
    until it reaches ``sweep_to`` (a linear chirp), then holds. ``phase``
    is the phase at ``start``. This is what the device applies for a
    waveform command (:mod:`mcdea_sim.waveforms` makes it continue the
    running phase and voltage); before ``start`` it is not meant to be used.
    """
    kind = "waveform"
    code = WAVEFORM
    section = "drive"
    dc: float = param(0.0, "V", "DC voltage", -1e6, 1e6)
    amplitude: float = param(0.0, "V", "AC amplitude", 0.0, 1e6)
    freq: float = param(0.0, "Hz", "frequency at the start", 0.0, 1e6)
    phase: float = param(0.0, "rad", "phase at the start", -1e3, 1e3)
    sweep_rate: float = param(0.0, "Hz/s", "rate of the linear frequency sweep", -1e6, 1e6)
    sweep_to: float | None = param(None, None, "frequency where the sweep stops, Hz (default: "
                                   "0 Hz down, none up)")
    ramp_time: float = param(0.0, "s", "time over which dc and amplitude move to their values",
                             0.0, 1e7)
    dc_from: float | None = param(None, None, "DC voltage at the start, V (default: dc)")
    amplitude_from: float | None = param(None, None, "AC amplitude at the start, V (default: "
                                         "amplitude)")
    start: float = param(0.0, "s", "start time", -1e7, 1e7)

    #: the ranges of the optional fields (None: the default)
    OPTIONAL: ClassVar[dict] = {"sweep_to": (0.0, 1e6), "dc_from": (-1e6, 1e6),
                                "amplitude_from": (0.0, 1e6)}

    def __post_init__(self):
        super().__post_init__()
        for name, (low, high) in self.OPTIONAL.items():
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not is_finite_number(value) or not low <= value <= high:
                raise ConfigError(f"{self.section}.{name} = {quote(value)}: expected a number in "
                                  f"[{low:g}, {high:g}] or none")
            object.__setattr__(self, name, float(value))
        if self.sweep_rate != 0 and self.sweep_to is not None and (
                (self.sweep_to - self.freq) * self.sweep_rate < 0):
            raise ConfigError(f"{self.section}.sweep_to = {self.sweep_to!r}: must lie in the "
                              f"direction of sweep_rate = {self.sweep_rate!r} Hz/s from freq = "
                              f"{self.freq!r} Hz")

    @property
    def start_values(self) -> tuple[float, float]:
        """``(dc, amplitude)`` at the start, V."""
        return (self.dc if self.dc_from is None else self.dc_from,
                self.amplitude if self.amplitude_from is None else self.amplitude_from)

    @property
    def sweep_end(self) -> float:
        """How long after the start the frequency stops changing, s (inf: never)."""
        if self.sweep_rate == 0:
            return math.inf
        end = self.sweep_to if self.sweep_to is not None else (0.0 if self.sweep_rate < 0
                                                               else math.inf)
        return (end - self.freq) / self.sweep_rate

    def _tau(self, t):
        return np.asarray(t, dtype=float) - self.start

    def weight(self, t) -> np.ndarray:
        """How far dc and amplitude have moved to their values at ``t`` (0 to 1)."""
        tau = self._tau(t)
        if self.ramp_time == 0:
            return np.where(tau >= 0, 1.0, 0.0)
        return np.clip(tau / self.ramp_time, 0.0, 1.0)

    def levels(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(dc, amplitude)`` at ``t``, V."""
        w = self.weight(t)
        dc0, ac0 = self.start_values
        return dc0 + (self.dc - dc0) * w, ac0 + (self.amplitude - ac0) * w

    def running_phase(self, t) -> np.ndarray:
        """The cosine's argument at ``t``, rad (``phase`` at the start)."""
        tau = self._tau(t)
        end = self.sweep_end
        f0, rate = self.freq, self.sweep_rate
        inside = np.clip(tau, 0.0, end) if math.isfinite(end) else np.maximum(tau, 0.0)
        after = np.maximum(tau - end, 0.0) if math.isfinite(end) else 0.0 * tau
        f_end = f0 + rate * end if math.isfinite(end) else 0.0
        return self.phase + TWO_PI * ((f0 + 0.5 * rate * inside) * inside + f_end * after
                                      + f0 * np.minimum(tau, 0.0))

    def at(self, t):
        dc, ac = self.levels(t)
        return dc + ac * np.cos(self.running_phase(t))

    def frequency(self, t):
        tau = np.clip(self._tau(t), 0.0, self.sweep_end)
        return self.freq + self.sweep_rate * tau

    def encode(self):
        dc0, ac0 = self.start_values
        return [self.dc, self.amplitude, self.freq, self.phase, dc0, ac0, self.start,
                self.ramp_time, self.sweep_rate, self.sweep_end], None, None

    def ac_frequency(self):
        if self.amplitude > 0 and self.freq > 0 and self.sweep_rate == 0:
            return self.freq
        return None


def _float_tuple(path: str, seq: Any) -> tuple[float, ...]:
    if not isinstance(seq, (list, tuple)):
        raise ConfigError(f"{path} = {quote(seq)}: expected a list of numbers")
    out = []
    for i, x in enumerate(seq):
        if not is_finite_number(x):
            raise ConfigError(f"{path}[{i}] = {quote(x)}: expected a finite number")
        out.append(float(x))
    return tuple(out)


SIGNALS: dict[str, type[Signal]] = {
    cls.kind: cls for cls in (Constant, Cosine, FixedPower, Chirp, Step, Ramp, Piecewise, Waveform)}


def signal_from_mapping(data: Mapping[str, Any] | None, section: str) -> Signal:
    """Build a signal from a scene block ``{kind: ..., <fields>}``."""
    if data is None:
        return Constant()
    if not isinstance(data, Mapping):
        raise ConfigError(f"{section}: expected a mapping with a 'kind', got {quote(data)}")
    data = dict(data)
    kind = data.pop("kind", "constant")
    if kind not in SIGNALS:
        raise ConfigError(f"{section}.kind = {quote(kind)}: allowed values are {', '.join(SIGNALS)}")
    cls = SIGNALS[kind]
    return cls.from_mapping(data, section)


def sample_slots(signal: Signal) -> int:
    """Room a signal needs in the tail of ``u``."""
    return 2 * len(getattr(signal, "times", ())) if isinstance(signal, Piecewise) else 0


def make_input_array(signals, parameters: np.ndarray | None = None) -> np.ndarray:
    """The input array ``u`` for two drive signals, fields enabled, no flags.

    Layout: the two sides' blocks (``U_SIDE`` each), then the model's
    parameters (from :data:`U_PARAMETERS`, see ``Model.parameter_names``),
    then the samples of piecewise signals.
    """
    parameters = np.zeros(0) if parameters is None else np.asarray(parameters, dtype=float)
    tail = U_PARAMETERS + parameters.shape[0]
    u = np.zeros(tail + sum(sample_slots(s) for s in signals))
    u[U_PARAMETERS:tail] = parameters
    for side, signal in enumerate(signals):
        encode_into(u, side, signal, tail)
        u[side * U_SIDE + U_ENABLED] = 1.0
        tail += sample_slots(signal)
    return u


def encode_into(u: np.ndarray, side: int, signal: Signal, tail: int) -> None:
    """Write ``signal`` into side ``side``'s block of ``u``; samples of a
    piecewise signal go to ``u[tail:]``."""
    numbers, times, values = signal.encode()
    base = side * U_SIDE
    u[base + U_KIND] = signal.code
    u[base + U_PARAMS:base + U_PARAMS + N_PARAMS] = 0.0
    u[base + U_PARAMS:base + U_PARAMS + len(numbers)] = numbers
    if times is not None:
        n = len(times)
        if tail + 2 * n > u.shape[0]:
            raise ValueError("input array has no room for the samples")
        u[base + U_PARAMS + 2] = tail
        u[tail:tail + n] = times
        u[tail + n:tail + 2 * n] = values
