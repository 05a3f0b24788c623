"""Rerun recordings of frequency sweeps (``mcdea-sim sweep --rerun``).

A sweep recording holds the time series of each direction under
``/<direction>/timeseries/...`` (the return sweep starts afresh at
``t = 0``) with the drive frequency, and the frequency response: the
amplitude of ``d_I`` against the drive frequency, forward and backward on
the same axes, each peak labelled with its frequency, harmonic and mode,
and a peak table. The recording is opened, its time series logged and its
notes written by :mod:`.rerun_log` (the run logger); its layout is the sweep
blueprint of :mod:`.layout`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from .. import analysis
from ..params import ConfigError
from . import plot2d
from .layout import DRIVE_SERIES, FREQ_RESPONSE, PEAKS_TABLE, TIMELINE
from .rerun_log import (
    MM,
    RunLogger,
    close_recording,
    log_events,
    log_notes,
    open_recording,
    run_notes,
    time_span,
)

#: the series of a sweep direction (the drive is the drive frequency series; a chirp's
#: voltage is one band of constant amplitude, the same in both directions)
SWEEP_SERIES = ("timeseries/displacement/d_I", "timeseries/displacement/d_II")
DIRECTION_COLOURS = {"forward": (31, 119, 180), "backward": (255, 127, 14)}
DRIVE_RATE_HZ = 50.0                     # samples per second of the logged drive frequency


def sweep_window_s(rate: float) -> float:
    """Envelope window of a sweep at ``rate`` Hz/s, s: half a hertz of drive
    change, within 0.1..1 s (the default of :func:`mcdea_sim.studies.experiments.sweep`)."""
    return min(1.0, max(0.1, 0.5 / rate))


def harmonic_name(harmonic: str) -> str:
    return {"super": "superharmonic (2f)", "primary": "primary (f)", "sub": "subharmonic (f/2)"}.get(
        harmonic, harmonic)


def peak_label(direction: str, k: int, peak: analysis.Peak) -> str:
    """``forward P1: 32.01 Hz, super in-phase (response 63.89 Hz)``."""
    return (f"{direction} P{k}: {peak.drive_hz:.2f} Hz, {peak.harmonic} {peak.mode} "
            f"(response {peak.response_hz:.2f} Hz)")


#: peaks of two directions closer than this (Hz), of the same harmonic and mode, share a label
PAIR_HZ = 5.0


def peak_labels(peaks_by_direction: dict[str, Sequence[analysis.Peak]]) -> list[tuple[float, float, str]]:
    """(drive Hz, amplitude mm, text) of each label of the frequency response:
    a peak seen in both directions (same harmonic and mode, within
    :data:`PAIR_HZ`) gets one label with both frequencies."""
    directions = list(peaks_by_direction)
    pending = {d: list(enumerate(peaks_by_direction[d], start=1)) for d in directions}
    labels = []
    first = directions[0] if directions else None
    for k, peak in pending.get(first, []):
        twin = None
        for other in directions[1:]:
            for j, (m, candidate) in enumerate(pending[other]):
                if (candidate.harmonic, candidate.mode) == (peak.harmonic, peak.mode) \
                        and abs(candidate.drive_hz - peak.drive_hz) < PAIR_HZ:
                    twin = (other, m, candidate)
                    del pending[other][j]
                    break
            if twin:
                break
        lines = [f"{first} {peak.drive_hz:.2f} Hz"]
        amplitude = peak.amplitude_m
        if twin:
            lines.append(f"{twin[0]} {twin[2].drive_hz:.2f} Hz")
            amplitude = max(amplitude, twin[2].amplitude_m)
        lines.append(f"{harmonic_name(peak.harmonic)}, {peak.mode}")
        labels.append((peak.drive_hz, amplitude * MM, "\n".join(lines)))
    for other in directions[1:]:
        for _, peak in pending[other]:
            labels.append((peak.drive_hz, peak.amplitude_m * MM,
                           f"{other} {peak.drive_hz:.2f} Hz\n{harmonic_name(peak.harmonic)}, {peak.mode}"))
    return sorted(labels)


def log_frequency_response(rec: rr.RecordingStream, curves: dict[str, tuple[np.ndarray, np.ndarray]],
                           peaks_by_direction: dict[str, Sequence[analysis.Peak]],
                           sweeps: dict[str, tuple[float, float]]) -> plot2d.Frame:
    """The frequency response plot: ``curves`` maps a direction to (drive Hz,
    amplitude of d_I in mm); ``sweeps`` to its (from, to) Hz. Static."""
    frame = plot2d.Frame(FREQ_RESPONSE, "drive frequency (Hz)", "amplitude of d_I (mm)")
    f_all = np.concatenate([c[0] for c in curves.values()])
    a_all = np.concatenate([c[1] for c in curves.values()])
    labels = peak_labels(peaks_by_direction)
    top = float(np.nanmax(a_all)) if len(a_all) else 1.0
    f_lo, f_hi = float(np.nanmin(f_all)), float(np.nanmax(f_all))
    # each label's anchor above its peak (the text hangs below the anchor, about a fifth
    # of the height of a panel for three lines); a label closer to the previous one than
    # a label's width (a quarter of the axis) goes above it
    anchors, leaders, texts = [], [], []
    last_f, last_y = -math.inf, -math.inf
    for f, a, text in labels:
        y = a + 0.32 * top
        if f - last_f < (f_hi - f_lo) / 4:
            y = max(y, last_y + 0.28 * top)
        last_f, last_y = f, y
        anchors.append([f, y])
        leaders.append([[f, a], [f, y]])
        texts.append(text)
    highest = max([top] + [y for _, y in anchors])
    frame.fit(rec, (f_lo, f_hi), (0.0, highest * 1.05), pad=0.0, min_span=(1.0, 1e-3))
    (x0, x1), (y0, y1) = frame.x_range, frame.y_range
    for row, (direction, (freq, amp)) in enumerate(curves.items()):
        colour = DIRECTION_COLOURS.get(direction, (200, 200, 200))
        rec.log(f"{frame.data}/{direction}", rr.LineStrips2D([np.column_stack([freq, amp])], colors=[colour],
                                                             radii=[rr.Radius.ui_points(1.2)]), static=True)
        found = peaks_by_direction.get(direction, [])
        if found:
            rec.log(f"{frame.data}/peaks/{direction}", rr.Points2D(
                [[p.drive_hz, p.amplitude_m * MM] for p in found], colors=[colour],
                radii=[rr.Radius.ui_points(3.5)]), static=True)
        f_from, f_to = sweeps[direction]
        # the legend: each direction's name in its colour, top left inside the box
        rec.log(f"{frame.data}/legend/{direction}", rr.Points2D(
            [[x0 + 0.17 * (x1 - x0), y1 - (0.02 + 0.07 * row) * (y1 - y0)]], radii=[plot2d.ANCHOR_RADIUS],
            colors=[colour], labels=[f"{direction} sweep {f_from:g} -> {f_to:g} Hz"], show_labels=True),
            static=True)
    if anchors:
        rec.log(f"{frame.data}/labels", rr.Points2D(anchors, radii=[plot2d.ANCHOR_RADIUS],
                                                    colors=[(230, 230, 230)], labels=texts, show_labels=True),
                static=True)
        rec.log(f"{frame.data}/labels/leaders", rr.LineStrips2D(leaders, colors=[(120, 120, 120)],
                                                                radii=[rr.Radius.ui_points(0.5)]), static=True)
    return frame


def log_peak_table(rec: rr.RecordingStream, peaks_by_direction: dict[str, Sequence[analysis.Peak]]) -> None:
    """Markdown table of the peaks of every sweep direction."""
    lines = ["| direction | peak | drive (Hz) | amplitude of d_I (mm) | response (Hz) | harmonic | mode |",
             "|---|---|---|---|---|---|---|"]
    for direction, peaks in peaks_by_direction.items():
        for k, p in enumerate(peaks, start=1):
            lines.append(f"| {direction} | P{k} | {p.drive_hz:.2f} | {p.amplitude_m * MM:.4f} | "
                         f"{p.response_hz:.2f} | {harmonic_name(p.harmonic)} | {p.mode} |")
    rec.log(PEAKS_TABLE, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)


def log_sweep_direction(rec: rr.RecordingStream, direction: str, result) -> tuple[np.ndarray, np.ndarray]:
    """The time series of one sweep direction (:class:`mcdea_sim.studies.experiments.SweepResult`)
    under ``/<direction>``; returns its frequency response (drive Hz, amplitude
    of d_I in mm: half peak-to-peak per window of :func:`sweep_window_s`)."""
    if direction not in DIRECTION_COLOURS:
        raise ConfigError(f"direction = {direction!r}: allowed are {', '.join(DIRECTION_COLOURS)}")
    root = f"/{direction}"
    RunLogger(rec, root=root, plots=False, series=SWEEP_SERIES).feed(result.samples.data)
    t = result.samples.t
    stride = max(1, round(1.0 / (DRIVE_RATE_HZ * float(np.median(np.diff(t)))))) if len(t) > 1 else 1
    colour = DIRECTION_COLOURS[direction]
    path = f"{root}/{DRIVE_SERIES}"
    rec.log(path, rr.SeriesLines(colors=[colour], names=[f"drive frequency, {direction} (Hz)"], widths=[1.5]),
            static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t[::stride])],
                     columns=rr.Scalars.columns(scalars=result.drive_hz[::stride]))
    _, freq, amp = analysis.sweep_envelope(t, result.samples.column("d_I"), result.drive_hz,
                                           sweep_window_s(result.rate))
    return freq, amp * MM


def record_sweep(path: str | Path, scene, results: dict) -> None:
    """Write sweeps of ``scene`` to the .rrd file ``path``.

    ``results`` maps ``"forward"``/``"backward"`` to
    :class:`mcdea_sim.studies.experiments.SweepResult`: the time series of each
    (under ``/forward``, ``/backward``), the frequency response of all on
    one plot with every peak labelled, and the peak table."""
    rec = open_recording(path, sweep=list(results),
                         span=time_span(np.concatenate([r.samples.t for r in results.values()])))
    curves = {direction: log_sweep_direction(rec, direction, result) for direction, result in results.items()}
    peaks = {d: r.peaks for d, r in results.items()}
    log_frequency_response(rec, curves, peaks, {d: (r.f_from, r.f_to) for d, r in results.items()})
    log_peak_table(rec, peaks)
    sweeps = "\n".join(f"- {d} sweep {r.f_from:g} -> {r.f_to:g} Hz at {r.rate:g} Hz/s, "
                       f"{len(r.peaks)} peaks" for d, r in results.items())
    first = next(iter(results.values()))
    log_notes(rec, run_notes(scene, len(first.samples),
                             f"{sweeps}\n\nEach sweep starts from the scene's initial state at t = 0. The "
                             f"frequency response is the half peak-to-peak amplitude of d_I per window of "
                             f"{sweep_window_s(first.rate):g} s against the drive frequency there.\n"))
    for direction, result in results.items():
        log_events(rec, result.simulator.events, root=f"/{direction}",
                   start_s=float(result.samples.t[0]) if len(result.samples) else 0.0)
    close_recording(rec)
