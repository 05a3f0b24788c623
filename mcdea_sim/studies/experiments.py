"""Experiments built from a scene: offline runs and frequency sweeps."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np

from .. import analysis, waveforms
from ..params import ConfigError, check_number, is_finite_number, quote
from ..scenes import Scene, read_yaml_file
from ..signals import Chirp, Cosine, FixedPower, Signal
from ..simulator import Samples, Simulator

#: most samples an experiment holds in memory at once: 7 float64 columns and
#: a validity flag, 57 B a sample, so about 0.6 GB. A run whose output needs
#: them all (a sweep, .npz, .rrd, a recording's returned samples) is refused
#: past it before anything is allocated; a run that streams (CSV, summary)
#: holds one chunk
MAX_HELD_SAMPLES = 10_000_000
#: bytes per held sample (for the message)
SAMPLE_BYTES = 57
#: samples per chunk of a streamed run
STREAM_CHUNK = 100_000
#: sweep limits: frequencies (Hz) and rates (Hz/s) a sweep accepts
MAX_SWEEP_HZ = 1.0e5
MAX_SWEEP_RATE = 1.0e5
#: the sweep's sample rate must exceed this multiple of the highest drive
#: frequency (the superharmonic response is at twice the drive; Nyquist twice that)
SWEEP_OVERSAMPLING = 4.0


def check_option(option: str, value, unit: str, doc: str, low: float | None = None,
                 high: float | None = None, low_open: bool = False) -> float:
    """A command-line number checked like a scene field: finite and in range,
    or a :class:`ConfigError` naming ``option`` and what is allowed."""
    meta = {"unit": unit, "doc": doc, "low": low, "high": high, "low_open": low_open,
            "high_open": False, "choices": None}
    return check_number(option, value, meta)


def check_sample_budget(duration: float, sample_rate: float, what: str, options: str) -> int:
    """The number of samples ``duration`` s at ``sample_rate`` Hz makes; a
    :class:`ConfigError` naming ``options`` (what set them) when ``what``
    would hold more than :data:`MAX_HELD_SAMPLES` (checked before allocating
    anything)."""
    count = duration * sample_rate
    if not count <= MAX_HELD_SAMPLES:
        raise ConfigError(
            f"{options}: {duration:g} s at {sample_rate:g} Hz is {count:.3g} samples; {what} holds them all "
            f"in memory and at most {MAX_HELD_SAMPLES:.3g} are allowed (about "
            f"{MAX_HELD_SAMPLES * SAMPLE_BYTES / 1e9:.1f} GB): shorten the run or lower the "
            "sample rate")
    return int(count)


@dataclasses.dataclass
class SweepResult:
    samples: Samples
    drive_hz: np.ndarray
    peaks: list[analysis.Peak]
    f_from: float
    f_to: float
    rate: float
    simulator: Simulator


def sweep_signal(signal: Signal, f_from: float, f_to: float, duration: float) -> Signal:
    """The chirp that sweeps an AC drive from ``f_from`` to ``f_to``; drives
    without AC are kept."""
    if isinstance(signal, FixedPower):
        signal = signal.as_cosine()
    if isinstance(signal, Cosine) and signal.ac > 0:
        return Chirp(dc=signal.dc, ac=signal.ac, f_start=f_from, f_end=f_to,
                     duration=duration, phase=signal.phase)
    if isinstance(signal, Chirp):
        return dataclasses.replace(signal, f_start=f_from, f_end=f_to, duration=duration, start=0.0)
    return signal


def sweep(scene: Scene, f_from: float, f_to: float, rate: float,
          sample_rate: float = 2000.0, window_s: float | None = None,
          progress=None) -> SweepResult:
    """Linear chirp sweep of every AC-driven membrane of ``scene``.

    Parameters
    ----------
    f_from, f_to:
        Start and end frequency, Hz (backward sweep when ``f_from > f_to``).
    rate:
        Sweep rate, Hz/s (positive).
    sample_rate:
        Output sample rate, Hz (must resolve twice the highest drive frequency).
    progress:
        Optional callable ``progress(fraction)``.
    """
    sim, duration, chirp = sweep_setup(scene, f_from, f_to, rate, sample_rate)
    samples = run_with_progress(sim, duration, progress)
    drive_hz = chirp.frequency(samples.t)
    peaks = sweep_peaks(samples, chirp, rate, window_s)
    return SweepResult(samples, drive_hz, peaks, f_from, f_to, rate, sim)


def sweep_setup(scene: Scene, f_from: float, f_to: float, rate: float,
                sample_rate: float = 2000.0) -> tuple[Simulator, float, Chirp]:
    """The simulator of a sweep (every AC drive a chirp), its duration (s)
    and the chirp whose frequency the peaks are read against."""
    duration = check_sweep(f_from, f_to, rate, sample_rate)
    signals = [sweep_signal(s, f_from, f_to, duration) for s in scene.drive]
    if not any(isinstance(s, Chirp) for s in signals):
        raise ConfigError(f"scene {scene.name!r} has no AC drive to sweep (drive.I/II need ac > 0)")
    swept = dataclasses.replace(scene, drive=tuple(signals))
    chirp = next(s for s in signals if isinstance(s, Chirp))
    return swept.simulator(sample_period=1.0 / sample_rate), duration, chirp


def check_sweep(f_from: float, f_to: float, rate: float, sample_rate: float = 2000.0) -> float:
    """The duration (s) of a sweep, its options checked (a
    :class:`ConfigError` naming the option) and its samples within
    :data:`MAX_HELD_SAMPLES`, before anything is built."""
    rate = check_option("--rate", rate, "Hz/s", "sweep rate", 0.0, MAX_SWEEP_RATE, low_open=True)
    f_from = check_option("--from", f_from, "Hz", "start frequency", 0.0, MAX_SWEEP_HZ)
    f_to = check_option("--to", f_to, "Hz", "end frequency", 0.0, MAX_SWEEP_HZ)
    if f_from == f_to:
        raise ConfigError(f"--from/--to = {f_from!r}/{f_to!r}: need two different frequencies")
    sample_rate = check_option("--sample-rate", sample_rate, "Hz", "output sample rate", 0.0,
                               1.0e7, low_open=True)
    highest = max(f_from, f_to)
    if sample_rate <= SWEEP_OVERSAMPLING * highest:
        raise ConfigError(f"--sample-rate = {sample_rate!r}: must exceed {SWEEP_OVERSAMPLING:g} x "
                          f"the highest drive frequency ({highest:g} Hz), as the response at "
                          "twice the drive must be resolved")
    duration = abs(f_to - f_from) / rate
    check_sample_budget(duration, sample_rate, "a sweep", "--from/--to/--rate/--sample-rate")
    return duration


def sweep_peaks(samples: Samples, chirp: Chirp, rate: float, window_s: float | None = None
                ) -> list[analysis.Peak]:
    """Resonance peaks of a sweep's samples (envelope windows of ``window_s``,
    by default 0.5 Hz of sweep, between 0.1 and 1 s)."""
    if window_s is None:
        window_s = min(1.0, max(0.1, 0.5 / rate))
    return analysis.find_peaks(samples.t, samples.column("d_I"), samples.column("d_II"),
                               chirp.frequency(samples.t), window_s=window_s)


def run_chunks(sim: Simulator, duration: float, chunk_samples: int = STREAM_CHUNK,
               progress=None, min_chunks: int = 50) -> Iterator[Samples]:
    """Run for ``duration`` s from the current time, yielding the samples in
    pieces of at most about ``chunk_samples`` (``min_chunks`` pieces at least
    when there is a ``progress(fraction)`` to call). The pieces are cut
    without ``exact`` and only the end is exact, so the steps, and the
    samples, are those of one ``sim.run(duration)``."""
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"duration = {duration!r}: must be a finite positive time (s)")
    start = sim.t
    period = sim.sample_period if sim.sample_period > 0 else duration
    chunks = max(1, math.ceil(duration / (chunk_samples * period)))
    if progress is not None:
        chunks = max(chunks, min_chunks)
    for i in range(1, chunks + 1):
        target = start + duration * i / chunks if i < chunks else start + duration
        yield sim.advance(target, exact=i == chunks)
        if progress is not None:
            progress(i / chunks)


def run_with_progress(sim: Simulator, duration: float, progress=None, chunks: int = 50) -> Samples:
    """Run for ``duration`` s in pieces, calling ``progress(fraction)``; the
    samples are those of one ``sim.run(duration)``."""
    return Samples.concat(list(run_chunks(sim, duration, progress=progress, min_chunks=chunks)))


#: the sides by name, in a command file
MEMBRANES = {"I": 0, "II": 1}


def read_command_file(path, v_limits: tuple[float, float] = (-1e6, 1e6),
                      max_frequency: float = math.inf) -> list[tuple[float, int, object]]:
    """The timed commands of a YAML file, in time order: a list of
    ``{time: S, membrane: I|II, volts: V}`` (a sample, held from then on) or
    ``{time: S, membrane: I|II, waveform: {dc: ..., amplitude: ...,
    frequency: ..., phase, sweep_rate, sweep_to, ramp_time}}`` (a function
    generator's setting from then on). ``(time, side, volts or
    WaveformCommand)``; any problem is one ConfigError naming the entry and
    the field."""
    data = read_yaml_file(path, "--commands")
    if not isinstance(data, list):
        raise ConfigError(f"--commands {path}: expected a list of commands, got {quote(data)}")
    out = []
    for i, entry in enumerate(data):
        where = f"--commands {path}: entry {i}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a mapping with time, membrane and volts or "
                              f"waveform, got {quote(entry)}")
        unknown = set(entry) - {"time", "membrane", "volts", "waveform"}
        if unknown:
            raise ConfigError(f"{where}: unknown field {min(unknown)!r}; allowed: time, "
                              "membrane, volts, waveform")
        at = entry.get("time")
        if isinstance(at, bool) or not is_finite_number(at) or at < 0:
            raise ConfigError(f"{where}.time = {quote(at)}: expected a time in s, 0 or more")
        side = MEMBRANES.get(str(entry.get("membrane")))
        if side is None:
            raise ConfigError(f"{where}.membrane = {quote(entry.get('membrane'))}: allowed values "
                              "are I, II")
        if ("volts" in entry) == ("waveform" in entry):
            raise ConfigError(f"{where}: give either volts or waveform")
        if "volts" in entry:
            volts = entry["volts"]
            if isinstance(volts, bool) or not is_finite_number(volts):
                raise ConfigError(f"{where}.volts = {quote(volts)}: expected a number of volts")
            out.append((float(at), side, float(volts)))
            continue
        fields = entry["waveform"]
        if not isinstance(fields, dict) or "start" in fields:
            raise ConfigError(f"{where}.waveform: expected a mapping of "
                              f"{', '.join(f for f in waveforms.FIELDS if f != 'start')} (its time is "
                              "the entry's time)")
        try:
            command = waveforms.from_fields(list(map(str, fields)), [_number(v) for v in fields.values()])
            command.check(*v_limits, max_frequency)
        except waveforms.CommandRefused as exc:
            raise ConfigError(f"{where}: {exc}") from None
        out.append((float(at), side, command))
    return sorted(out, key=lambda c: c[0])


def _number(value) -> float:
    try:
        return float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError):
        return math.nan
