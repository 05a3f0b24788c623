"""Experiments built from a scene: offline runs and frequency sweeps."""

from __future__ import annotations

import dataclasses

import numpy as np

from . import analysis
from .params import ConfigError
from .scenes import Scene
from .signals import Chirp, Cosine, FixedPower, Signal
from .simulator import Samples, Simulator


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
    if rate <= 0:
        raise ConfigError(f"--rate = {rate!r}: must be positive (Hz/s)")
    if f_from < 0 or f_to < 0 or f_from == f_to:
        raise ConfigError(f"--from/--to = {f_from!r}/{f_to!r}: need two different non-negative frequencies")
    duration = abs(f_to - f_from) / rate
    signals = [sweep_signal(s, f_from, f_to, duration) for s in scene.drive]
    if not any(isinstance(s, Chirp) for s in signals):
        raise ConfigError(f"scene {scene.name!r} has no AC drive to sweep (drive.I/II need ac > 0)")
    swept = dataclasses.replace(scene, drive=tuple(signals))
    chirp = next(s for s in signals if isinstance(s, Chirp))
    return swept.simulator(sample_period=1.0 / sample_rate), duration, chirp


def sweep_peaks(samples: Samples, chirp: Chirp, rate: float, window_s: float | None = None
                ) -> list[analysis.Peak]:
    """Resonance peaks of a sweep's samples (envelope windows of ``window_s``,
    by default 0.5 Hz of sweep, between 0.1 and 1 s)."""
    if window_s is None:
        window_s = min(1.0, max(0.1, 0.5 / rate))
    return analysis.find_peaks(samples.t, samples.column("d_I"), samples.column("d_II"),
                               chirp.frequency(samples.t), window_s=window_s)


def run_with_progress(sim: Simulator, duration: float, progress=None, chunks: int = 50) -> Samples:
    """Run for ``duration`` s in chunks, calling ``progress(fraction)``."""
    if progress is None:
        return sim.run(duration)
    parts = []
    start = sim.t
    for i in range(1, chunks + 1):
        parts.append(sim.advance(start + duration * i / chunks, exact=True))
        progress(i / chunks)
    return Samples.concat(parts)
