"""The ``onset_time`` kind: when the subharmonic sets in, in a brute-force
run from the scene's start, against the Floquet growth rate."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ... import scenes
from .. import orbits
from .measurement import Measurement, Point, cache_key, set_args
from .options import OnsetOptions
from .target import Target


def subharmonic_amplitude(t: np.ndarray, x: np.ndarray, drive_hz: float, window_periods: int
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude of the component of ``x`` at half the drive frequency in
    consecutive windows of ``window_periods`` drive periods (an even
    number: whole subharmonic periods, so the drive's harmonics project to
    zero); samples on a grid of whole fractions of the period. Returns
    (window centre times, amplitudes, m)."""
    period = 1.0 / drive_hz
    per_window = round(window_periods * period / (t[1] - t[0]))
    count = len(t) // per_window
    tt = t[:count * per_window].reshape(count, per_window)
    xx = x[:count * per_window].reshape(count, per_window)
    phase = np.pi * drive_hz * tt
    c = 2.0 * np.mean(xx * np.cos(phase), axis=1)
    s = 2.0 * np.mean(xx * np.sin(phase), axis=1)
    return tt.mean(axis=1), np.hypot(c, s)


def growth_rate(times: np.ndarray, amp: np.ndarray, upper: float) -> float:
    """Exponential growth rate (1/s) of ``amp``: a straight line through
    ``log(amp)`` over the windows after the first second and below
    ``upper``; nan when fewer than four such windows."""
    keep = (times > 1.0) & (amp < upper) & (amp > 0)
    if keep.sum() < 4:
        return math.nan
    slope, _ = np.polyfit(times[keep], np.log(amp[keep]), 1)
    return float(slope)


def onset_of(times: np.ndarray, amp: np.ndarray, o: OnsetOptions) -> tuple[float, bool, dict]:
    """``(onset time, found, detail)`` from subharmonic amplitudes in windows."""
    tail = amp[times > times[-1] - 1.0]
    final = float(np.median(tail)) if len(tail) else float(amp[-1])
    settled = final > o.settled_m and float(np.ptp(tail)) < 0.2 * final
    sigma = growth_rate(times, amp, 0.1 * (final if settled else o.reference_m))
    detail = {"final_m": final, "settled": bool(settled), "growth_per_s": sigma,
              "floor_m": float(np.min(amp[times > 1.0])) if (times > 1.0).any() else math.nan}
    if settled:
        level = o.level * final
        i = int(np.argmax(amp >= level))
        if i > 0:
            # log-linear between the windows around the crossing
            a0, a1 = math.log(amp[i - 1]), math.log(amp[i])
            w = (math.log(level) - a0) / (a1 - a0) if a1 != a0 else 0.0
            return float(times[i - 1] + w * (times[i] - times[i - 1])), True, detail
        return float(times[0]), True, detail
    if not math.isfinite(sigma) or sigma <= 0.0:
        return o.cap, False, detail
    level = o.level * o.reference_m
    onset = float(times[-1] + math.log(level / max(amp[-1], 1e-300)) / sigma)
    detail["extrapolated"] = True
    return min(onset, o.cap), True, detail


def measure_onset_time(ev: Point, target: Target) -> Measurement:
    """Time from the start of a brute-force run until the response at half
    the drive frequency reaches ``level`` of its settled amplitude; when
    the run ends first, extrapolated with the measured growth rate to
    ``level * reference_m``; with no growth, ``cap`` and the negative
    growth rate as the gap."""
    o: OnsetOptions = target.measure

    def compute():
        scene = scenes.load(target.scene, ev.overrides(target))
        freq = orbits.ParameterSpace(target.scene, ev.overrides(target)).base_frequency(scene)
        sim = scene.simulator(sample_period=1.0 / (freq * 32))
        if o.seed_m:
            y = sim.y.copy()
            y[0] += o.seed_m
            sim.integrator.reset(sim.t, y)
        samples = sim.advance(o.duration, exact=True)
        if not samples.valid.all():
            raise ArithmeticError("the run failed a step")
        d_i, d_ii = samples.column("d_I"), samples.column("d_II")
        x = {"d_I": d_i, "d_II": d_ii, "in_phase": 0.5 * (d_i + d_ii),
             "antiphase": 0.5 * (d_i - d_ii)}[o.coordinate]
        return freq, subharmonic_amplitude(samples.t, x, freq, o.window_periods)
    freq, (times, amp) = ev.cached(cache_key(target, ev, "onset", o), compute)
    onset, found, detail = onset_of(times, amp, o)
    detail["drive_hz"] = freq
    floquet = ev.cached(cache_key(target, ev, "floquet"), lambda: floquet_growth(target, ev, freq))
    detail["growth_per_s_floquet"] = floquet
    if floquet > 0:
        # the seed that would set in at the published time: this run's seed
        # moved by the growth, or (no seed) the subharmonic amplitude at t = 0
        if o.seed_m and found:
            detail["seed_for_published_m"] = o.seed_m * math.exp(floquet * (onset - target.value))
        else:
            final = detail["final_m"] if detail["settled"] else o.reference_m
            detail["seed_for_published_m"] = o.level * final * math.exp(-floquet * target.value)
    if not found:
        sigma = detail["growth_per_s"]
        gap = -sigma if math.isfinite(sigma) else 1.0
        return Measurement(onset, False, max(gap, 0.0) + 1e-12, "growth", detail,
                           failure="the subharmonic does not grow")
    return Measurement(onset, True, detail=detail)


def floquet_growth(target: Target, ev: Point, freq: float) -> float:
    """Growth rate (1/s) of the fastest-growing perturbation of the
    period-one orbit at the drive frequency, ``f ln|mu|`` of its largest
    multiplier (negative when the orbit is stable): the rate a subharmonic
    grows at from any seed, by continuation's shooting (independent of the
    run's round-off)."""
    space = orbits.ParameterSpace(target.scene, ev.overrides(target))
    result = orbits.compute(space, "drive.freq", freq, freq * 1.0001,
                            orbits.ContinuationOptions(switch=False, max_points=2))
    if not result.branches or not result.branches[0].points:
        raise orbits.OrbitFailure("no period-one orbit at the drive frequency")
    start = result.branches[0].points[0]
    if result.branches[0].period_multiple != 1:
        raise orbits.OrbitFailure("the run settles to a period-two orbit: no period-one orbit "
                                  "to grow from")
    return float(freq * math.log(np.max(np.abs(start.multipliers))))


def command_onset(target: Target, values: Mapping[str, float]) -> str:
    o: OnsetOptions = target.measure
    return (f"mcdea-sim run {target.scene} --duration {o.duration:g} --out onset.npz"
            + set_args({**target.overrides, **values})
            + f" (then the amplitude of {o.coordinate} at half the drive frequency in windows "
              f"of {o.window_periods:g} periods)")
