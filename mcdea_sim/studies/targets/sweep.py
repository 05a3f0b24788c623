"""The ``sweep_peak`` kind: the drive frequency of a sweep's largest peak
of one harmonic and mode."""

from __future__ import annotations

from collections.abc import Mapping

from ... import scenes
from .. import experiments
from .measurement import Measurement, Point, cache_key, set_args
from .options import SweepPeakOptions
from .target import Target


def _sweep(ev: Point, target: Target):
    o: SweepPeakOptions = target.measure

    def compute():
        scene = scenes.load(target.scene, ev.overrides(target))
        return experiments.sweep(scene, o.start, o.end, o.rate, o.sample_rate).peaks
    return ev.cached(cache_key(target, ev, "sweep", o.start, o.end, o.rate, o.sample_rate), compute)


def measure_sweep_peak(ev: Point, target: Target) -> Measurement:
    """The drive frequency of the largest peak of the harmonic and mode asked for."""
    o: SweepPeakOptions = target.measure
    peaks = _sweep(ev, target)
    match = [p for p in peaks if p.harmonic == o.harmonic and p.mode == o.mode]
    detail = {"peaks": [[p.drive_hz, p.amplitude_m, p.harmonic, p.mode] for p in peaks]}
    if not match:
        return Measurement(None, False, detail=detail,
                           failure=f"no {o.harmonic}/{o.mode} peak in the sweep")
    best = max(match, key=lambda p: p.amplitude_m)
    detail["amplitude_m"] = best.amplitude_m
    return Measurement(float(best.drive_hz), True, detail=detail)


def command_sweep_peak(target: Target, values: Mapping[str, float]) -> str:
    o: SweepPeakOptions = target.measure
    return (f"mcdea-sim sweep {target.scene} --from {o.start:g} --to {o.end:g} "
            f"--rate {o.rate:g}" + set_args({**target.overrides, **values}))
