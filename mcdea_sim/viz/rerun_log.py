"""Rerun recordings of MCDEA runs: one blueprint and the functions that log
a run, a sweep or a converted recording into it.

What a recording holds (entity paths are the constants below):

- time series on the ``sim_time`` timeline (simulation time, s): ``d_I``,
  ``d_II`` (mm), both commanded voltages (kV), the modal coordinates
  in phase ``(d_I + d_II)/2`` and antiphase ``(d_I - d_II)/2`` (mm), and
  the beat envelope of ``d_I`` and ``d_II`` (mm, amplitude about the mean);
- the spectrum of ``d_I`` over the last :attr:`RunLogger.spectrum_window_s`
  seconds, logged every :attr:`RunLogger.spectrum_every_s` seconds, with the
  drive frequency ``f``, ``2 f`` and ``f/2`` marked as bars;
- the phase portrait (``d`` in mm against ``v`` in m/s) of both magnets over
  the last half second and the Poincare points, ``(d, v)`` once per drive
  period (one point: periodic; two: period doubling);
- for sweeps, the amplitude of ``d_I`` against the drive frequency (forward
  and backward on the same axes, on the ``drive_frequency_mHz`` timeline,
  and as a bar chart visible from any timeline) with the resonance peaks
  annotated with their harmonic and mode.

Values are logged in display units (mm, kV, m/s); times in seconds on a
duration timeline. Open a file with ``rerun OUT.rrd``.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .. import analysis
from ..model import SAMPLE_COLUMNS
from ..params import ConfigError
from . import derived
from .viewer import viewer_target

APP_ID = "mcdea_sim"
#: simulation time, s (duration timeline)
TIMELINE = "sim_time"
#: drive frequency of a sweep in integer millihertz (sequence timeline); a
#: Rerun plot has the timeline as its x axis, so a frequency response needs one
FREQ_TIMELINE = "drive_frequency_mHz"

COL = {name: i for i, name in enumerate(SAMPLE_COLUMNS)}
MM = 1e3     # m -> mm
KV = 1e-3    # V -> kV

SERIES = {
    # entity path: (sample column or derived name, scale, legend name, colour)
    "/timeseries/displacement/d_I": ("d_I", MM, "d_I (mm)", (31, 119, 180)),
    "/timeseries/displacement/d_II": ("d_II", MM, "d_II (mm)", (214, 39, 40)),
    "/timeseries/voltage/phi_I": ("phi_I", KV, "phi_I (kV)", (31, 119, 180)),
    "/timeseries/voltage/phi_II": ("phi_II", KV, "phi_II (kV)", (214, 39, 40)),
    "/timeseries/modes/in_phase": ("in_phase", MM, "in phase (d_I+d_II)/2 (mm)", (44, 160, 44)),
    "/timeseries/modes/antiphase": ("antiphase", MM, "antiphase (d_I-d_II)/2 (mm)", (148, 103, 189)),
    "/timeseries/envelope/d_I": ("env_I", MM, "envelope of d_I (mm)", (31, 119, 180)),
    "/timeseries/envelope/d_II": ("env_II", MM, "envelope of d_II (mm)", (214, 39, 40)),
}
SPECTRUM = "/spectrum/d_I"
SPECTRUM_MARKS = "/spectrum/marks"      # children I_half, I_1x, I_2x (and II_* when it differs)
MARK_COLOURS = {"half": (31, 119, 180, 200), "1x": (44, 160, 44, 200), "2x": (214, 39, 40, 200)}
MARK_RATIOS = {"half": 0.5, "1x": 1.0, "2x": 2.0}
PHASE = {"I": "/phase/I", "II": "/phase/II"}
POINCARE = {"I": "/poincare/I", "II": "/poincare/II"}
SIDE_COLOURS = {"I": (31, 119, 180), "II": (214, 39, 40)}
SWEEP = "/sweep"                        # /sweep/<direction>/amplitude_I, /sweep/<direction>/peaks/p<k>
FREQ_RESPONSE = "/frequency_response"   # /frequency_response/<direction> (bar chart)
DIRECTION_COLOURS = {"forward": (31, 119, 180), "backward": (255, 127, 14)}
PEAKS_TABLE = "/sweep/peaks"
NOTES = "/notes"
EVENTS = "/events"

#: phase portrait: how much history the view shows behind the time cursor, s
PHASE_HISTORY_S = 0.5


def blueprint(sweep: bool = False, time_window_s: float | None = None) -> rrb.Blueprint:
    """The layout of a recording.

    Parameters
    ----------
    sweep:
        Put the frequency response first in the side panel (sweep recordings).
    time_window_s:
        Show only the last ``time_window_s`` seconds of the time series
        behind the time cursor (live streams); None shows everything.
    """
    ranges = None
    if time_window_s is not None:
        ranges = rrb.VisibleTimeRange(TIMELINE,
                                      start=rrb.TimeRangeBoundary.cursor_relative(seconds=-time_window_s),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    linked = rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)

    def series(origin: str, name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=name, axis_x=linked, time_ranges=ranges,
                                  plot_legend=rrb.PlotLegend(visible=True))

    time_series = rrb.Vertical(
        series("/timeseries/displacement", "Displacement d (mm) vs simulation time (s)"),
        series("/timeseries/modes", "Modal coordinates (mm): in phase, antiphase"),
        series("/timeseries/envelope", "Beat envelope (mm, amplitude about the mean)"),
        series("/timeseries/voltage", "Commanded voltage phi (kV)"),
        name="Time series")
    spectrum = rrb.BarChartView(origin="/spectrum",
                                name="Spectrum of d_I, last window (mm vs Hz); bars: f/2, f, 2f of the drive",
                                plot_legend=rrb.PlotLegend(visible=True))
    phase = rrb.Horizontal(
        rrb.Spatial2DView(origin="/phase", name="Phase portrait: d (mm) right, v (m/s) down",
                          time_ranges=rrb.VisibleTimeRange(
                              TIMELINE,
                              start=rrb.TimeRangeBoundary.cursor_relative(seconds=-PHASE_HISTORY_S),
                              end=rrb.TimeRangeBoundary.cursor_relative())),
        rrb.Spatial2DView(origin="/poincare", name="Poincare: (d, v) once per drive period",
                          time_ranges=rrb.VisibleTimeRange(
                              TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                              end=rrb.TimeRangeBoundary.cursor_relative())))
    response = rrb.Tabs(
        rrb.BarChartView(origin=FREQ_RESPONSE, name="Frequency response: amplitude of d_I (mm) vs drive (Hz)",
                         plot_legend=rrb.PlotLegend(visible=True)),
        rrb.TimeSeriesView(origin=SWEEP, name="Peaks: select timeline drive_frequency_mHz",
                           plot_legend=rrb.PlotLegend(visible=True)),
        rrb.TextDocumentView(origin=PEAKS_TABLE, name="Peak table"),
        name="Frequency response")
    notes = rrb.Tabs(rrb.TextDocumentView(origin=NOTES, name="Run"),
                     rrb.TextLogView(origin=EVENTS, name="Guard events"), name="Notes")
    side = [response, spectrum, phase, notes] if sweep else [spectrum, phase, response, notes]
    return rrb.Blueprint(
        rrb.Horizontal(time_series, rrb.Vertical(*side, row_shares=[3, 3, 3, 2]), column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed" if sweep else "expanded"),
        collapse_panels=False)


def parse_viewer_url(url: str, field: str = "rerun_url") -> rr.GrpcSink | rr.GrpcServerSink:
    """The gRPC sink for ``url`` (see :func:`viewer_target`)."""
    kind, where = viewer_target(url, field)
    if kind == "serve":
        return rr.GrpcServerSink(bind_ip="127.0.0.1", port=int(where))
    return rr.GrpcSink(str(where))


def open_recording(path: str | Path | None = None, url: str | None = None, *, sweep: bool = False,
                   time_window_s: float | None = None, recording_id: str | None = None,
                   batcher_config: rr.ChunkBatcherConfig | None = None,
                   sinks_out: list | None = None) -> rr.RecordingStream:
    """A new recording stream (no global state) writing to ``path`` (.rrd)
    and/or streaming per :func:`parse_viewer_url`, with the blueprint as
    its default layout. The sinks are appended to ``sinks_out`` if given
    (a server sink has the viewer address in ``.uri``)."""
    if path is None and not url:
        raise ConfigError("rerun: give a .rrd path or a viewer url")
    if path is not None and Path(path).suffix != ".rrd":
        raise ConfigError(f"--rerun {path}: the file must end in .rrd")
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or f"mcdea-{uuid.uuid4().hex[:12]}",
                             batcher_config=batcher_config)
    sinks = []
    if path is not None:
        sinks.append(rr.FileSink(str(path)))
    if url:
        sinks.append(parse_viewer_url(url))
    rec.set_sinks(*sinks, default_blueprint=blueprint(sweep=sweep, time_window_s=time_window_s))
    if sinks_out is not None:
        sinks_out.extend(sinks)
    log_styles(rec)
    return rec


def log_styles(rec: rr.RecordingStream) -> None:
    """Static series names and colours (apply on every timeline)."""
    for path, (_, _, name, colour) in SERIES.items():
        rec.log(path, rr.SeriesLines(colors=[colour], names=[name], widths=[1.2]), static=True)
    for side, colour in SIDE_COLOURS.items():
        # static colour and size: the per-row columns then carry positions only
        rec.log(PHASE[side], rr.Points2D.from_fields(colors=[colour], radii=[0.01]), static=True)
        rec.log(POINCARE[side], rr.Points2D.from_fields(colors=[colour], radii=[0.03]), static=True)


def log_notes(rec: rr.RecordingStream, markdown: str) -> None:
    rec.log(NOTES, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def log_events(rec: rr.RecordingStream, events: Iterable) -> None:
    """Guard events (:class:`mcdea_sim.simulator.GuardEvent`) as text logs at their time."""
    for event in events:
        rec.set_time(TIMELINE, duration=float(event.time))
        side = f" side {event.side}" if event.side else ""
        rec.log(EVENTS, rr.TextLog(f"{event.kind}{side}: {event.detail}".rstrip(": "),
                                   level=rr.TextLogLevel.WARN))
    rec.reset_time()


class RunLogger:
    """Logs sample rows ``t, d_I, d_II, v_I, v_II, phi_I, phi_II`` (SI) into
    a recording in columns, incrementally: :meth:`feed` takes consecutive
    blocks of any size (one whole offline run, or the batches of a live sink).

    Parameters
    ----------
    rec:
        The recording stream.
    display_rate:
        Largest rate of the logged time series and phase points, Hz; rows
        are kept on a stride of the sample grid (exact samples, no
        averaging). None logs every row.
    spectrum_every_s:
        Simulation time between spectra, s.
    spectrum_window_s:
        Length of the window a spectrum is taken over, s.
    envelope_window_s:
        History used for the envelope of each new block, s.
    """

    def __init__(self, rec: rr.RecordingStream, display_rate: float | None = None,
                 spectrum_every_s: float = 0.25, spectrum_window_s: float = 1.0,
                 envelope_window_s: float = 2.0) -> None:
        if display_rate is not None and not display_rate > 0:
            raise ConfigError(f"display_rate = {display_rate!r}: must be positive (Hz) or None")
        if not (spectrum_every_s > 0 and spectrum_window_s > 0 and envelope_window_s > 0):
            raise ConfigError("spectrum_every_s, spectrum_window_s, envelope_window_s: must be positive (s)")
        self.rec = rec
        self.display_rate = display_rate
        self.spectrum_every_s = spectrum_every_s
        self.spectrum_window_s = spectrum_window_s
        self.envelope_window_s = envelope_window_s
        self._history = np.zeros((0, len(SAMPLE_COLUMNS)))
        self._period: float | None = None
        self._stride = 1
        self._next_spectrum: float | None = None
        self.rows_seen = 0
        self.rows_logged = 0
        self.spectra_logged = 0
        self.poincare_logged = 0

    # ---- the pipeline -------------------------------------------------------
    def feed(self, data: np.ndarray) -> None:
        """Log the next block of sample rows (shape [n, 7], SI)."""
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(SAMPLE_COLUMNS):
            raise ValueError(f"sample rows must have shape [n, {len(SAMPLE_COLUMNS)}], got {data.shape}")
        if len(data) == 0:
            return
        self.rows_seen += len(data)
        self._learn_period(data)
        if len(self._history) and self._period is not None \
                and data[0, 0] - self._history[-1, 0] > 1.5 * self._period:
            self._history = self._history[:0]       # gap (dropped rows): no envelope across it
        context = np.concatenate([self._history, data]) if len(self._history) else data
        new = slice(len(context) - len(data), len(context))
        shown = self._display_rows(data[:, 0])
        # the rows of the context on the display grid: the newly shown rows are its tail; the
        # envelope and the drive statistics use it (1/stride of the work at high rates)
        grid = context[self._display_rows(context[:, 0])] if self._stride > 1 else context
        self._log_series(context[new][shown], grid)
        self._log_poincare(context, len(context) - len(data), grid)
        self._log_spectra(context, data[0, 0], data[-1, 0])
        keep = max(self.spectrum_window_s, self.envelope_window_s)
        self._history = context[context[:, 0] > data[-1, 0] - keep - 1e-12]

    def _learn_period(self, data: np.ndarray) -> None:
        if self._period is None:
            rows = np.concatenate([self._history, data]) if len(self._history) else data
            if len(rows) >= 2:
                self._period = float(np.median(np.diff(rows[:32, 0])))
                if self.display_rate is not None and self._period > 0:
                    self._stride = max(1, math.ceil(1.0 / (self.display_rate * self._period) - 1e-9))

    def _display_rows(self, t: np.ndarray) -> np.ndarray:
        if self._stride == 1 or self._period is None:
            return np.ones(len(t), dtype=bool)
        index = np.rint(t / self._period).astype(np.int64)
        return index % self._stride == 0

    def _log_series(self, rows: np.ndarray, grid: np.ndarray) -> None:
        if len(rows) == 0:
            return
        t = rows[:, 0]
        in_phase, antiphase = derived.modal_coordinates(rows[:, COL["d_I"]], rows[:, COL["d_II"]])
        values = {name: rows[:, COL[name]] for name in ("d_I", "d_II", "phi_I", "phi_II")}
        values["in_phase"], values["antiphase"] = in_phase, antiphase
        for key, side in (("env_I", "d_I"), ("env_II", "d_II")):
            values[key] = derived.envelope(grid[:, COL[side]])[len(grid) - len(rows):]
        times = [rr.TimeColumn(TIMELINE, duration=t)]
        for path, (key, scale, _, _) in SERIES.items():
            self.rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=values[key] * scale))
        for side in ("I", "II"):
            positions = np.column_stack([rows[:, COL[f"d_{side}"]] * MM, rows[:, COL[f"v_{side}"]]])
            self.rec.send_columns(PHASE[side], indexes=times, columns=rr.Points2D.columns(positions=positions))
        self.rows_logged += len(rows)

    def _log_poincare(self, context: np.ndarray, first_new: int, grid: np.ndarray) -> None:
        t = context[:, 0]
        phi = (context[:, COL["phi_I"]], context[:, COL["phi_II"]])
        side = derived.drive_side(grid[:, COL["phi_I"]], grid[:, COL["phi_II"]])
        if side is None:
            return
        level = float(np.mean(grid[:, COL[f"phi_{('I', 'II')[side]}"]]))   # the DC part
        start = max(0, first_new - 1)       # a crossing between the last old row and the first new one
        for name in ("I", "II"):
            times, points = derived.poincare_points(
                t[start:], phi[side][start:], context[start:, COL[f"d_{name}"]],
                context[start:, COL[f"v_{name}"]], level=level)
            if len(times) == 0:
                continue
            positions = np.column_stack([points[:, 0] * MM, points[:, 1]])
            self.rec.send_columns(POINCARE[name], indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                                  columns=rr.Points2D.columns(positions=positions))
            if name == "I":
                self.poincare_logged += len(times)

    def _log_spectra(self, context: np.ndarray, t_first: float, t_last: float) -> None:
        if self._next_spectrum is None:
            self._next_spectrum = t_first + self.spectrum_window_s
        t = context[:, 0]
        while self._next_spectrum <= t_last + 1e-12:
            at = self._next_spectrum
            self._next_spectrum += self.spectrum_every_s
            lo, hi = np.searchsorted(t, [at - self.spectrum_window_s, at + 1e-12])
            if hi - lo < 32:
                continue
            window = context[lo:hi]
            self.log_spectrum(at, window)

    def log_spectrum(self, at: float, window: np.ndarray) -> None:
        """Spectrum of ``d_I`` over the rows ``window`` logged at time ``at``
        (s), with the drive frequencies of both membranes marked."""
        t = window[:, 0]
        d_i = window[:, COL["d_I"]]
        if not np.isfinite(d_i).all():
            return
        drives = {name: derived.drive_frequency(t, window[:, COL[f"phi_{name}"]]) for name in ("I", "II")}
        nyquist = 0.5 / float(np.median(np.diff(t)))
        f_max = min(nyquist, max(250.0, 2.5 * max(drives.values())))
        freqs, amp = derived.window_spectrum(t, d_i, f_max)
        amp = amp * MM
        width = float(freqs[1] - freqs[0])
        self.rec.set_time(TIMELINE, duration=float(at))
        self.rec.log(SPECTRUM, rr.BarChart(amp, abscissa=freqs, widths=np.full(len(freqs), width),
                                           color=(90, 90, 90)))
        top = float(amp.max()) * 1.1 if amp.max() > 0 else 1.0
        if drives["II"] > 0 and drives["I"] > 0 and abs(drives["II"] - drives["I"]) < width:
            drives["II"] = 0.0           # same frequency: one set of marks
        for name, f_drive in drives.items():
            for key, ratio in MARK_RATIOS.items():
                path = f"{SPECTRUM_MARKS}/{name}_{key}"
                if f_drive > 0 and ratio * f_drive <= f_max:
                    self.rec.log(path, rr.BarChart([top], abscissa=[ratio * f_drive], widths=[width],
                                                   color=MARK_COLOURS[key]))
                else:
                    self.rec.log(path, rr.Clear(recursive=False))
        self.rec.reset_time()
        self.spectra_logged += 1


def log_samples(rec: rr.RecordingStream, data: np.ndarray, **options) -> RunLogger:
    """Log a whole offline run (sample rows [n, 7], SI) at full rate;
    ``options`` go to :class:`RunLogger`."""
    logger = RunLogger(rec, **options)
    logger.feed(data)
    return logger


def log_sweep(rec: rr.RecordingStream, direction: str, t: np.ndarray, d_i: np.ndarray,
              drive_hz: np.ndarray, peaks: Sequence[analysis.Peak], window_s: float) -> None:
    """Frequency response of one sweep direction: amplitude of ``d_I``
    (half peak-to-peak per window of ``window_s`` s, mm) against the drive
    frequency, and the peaks annotated with their harmonic and mode."""
    if direction not in DIRECTION_COLOURS:
        raise ConfigError(f"direction = {direction!r}: allowed are {', '.join(DIRECTION_COLOURS)}")
    colour = DIRECTION_COLOURS[direction]
    _, freq, amp = analysis.sweep_envelope(t, d_i, drive_hz, window_s)
    amp_mm = amp * MM
    path = f"{SWEEP}/{direction}/amplitude_I"
    rec.log(path, rr.SeriesLines(colors=[colour], names=[f"{direction} sweep, amplitude of d_I (mm)"],
                                 widths=[1.5]), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(FREQ_TIMELINE, sequence=np.rint(freq * 1e3).astype(np.int64))],
                     columns=rr.Scalars.columns(scalars=amp_mm))
    width = float(np.median(np.abs(np.diff(freq)))) if len(freq) > 1 else 1.0
    rec.log(f"{FREQ_RESPONSE}/{direction}",
            rr.BarChart(amp_mm, abscissa=freq, widths=np.full(len(freq), width), color=(*colour, 150)),
            static=True)
    for k, peak in enumerate(peaks, start=1):
        ppath = f"{SWEEP}/{direction}/peaks/p{k}"
        rec.log(ppath, rr.SeriesPoints(colors=[colour], markers=["diamond"], marker_sizes=[6.0],
                                       names=[peak_label(direction, k, peak)]), static=True)
        rec.set_time(FREQ_TIMELINE, sequence=round(peak.drive_hz * 1e3))
        rec.log(ppath, rr.Scalars(peak.amplitude_m * MM))
    rec.reset_time()


def peak_label(direction: str, k: int, peak: analysis.Peak) -> str:
    """``forward P1: 32.01 Hz, super in-phase (response 63.89 Hz)``."""
    return (f"{direction} P{k}: {peak.drive_hz:.2f} Hz, {peak.harmonic} {peak.mode} "
            f"(response {peak.response_hz:.2f} Hz)")


def log_peak_table(rec: rr.RecordingStream, peaks_by_direction: dict[str, Sequence[analysis.Peak]]) -> None:
    """Markdown table of the peaks of every sweep direction."""
    lines = ["| direction | peak | drive (Hz) | amplitude of d_I (mm) | response (Hz) | harmonic | mode |",
             "|---|---|---|---|---|---|---|"]
    for direction, peaks in peaks_by_direction.items():
        for k, p in enumerate(peaks, start=1):
            lines.append(f"| {direction} | P{k} | {p.drive_hz:.2f} | {p.amplitude_m * MM:.4f} | "
                         f"{p.response_hz:.2f} | {p.harmonic} | {p.mode} |")
    rec.log(PEAKS_TABLE, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)


def run_notes(scene, samples_count: int, extra: str = "") -> str:
    """Markdown description of a run of ``scene`` for the notes panel."""
    drive = "\n".join(f"- drive {name}: `{signal!r}`" for name, signal in zip(("I", "II"), scene.drive))
    return (f"# {scene.name}\n\n{scene.description.strip()}\n\n{drive}\n"
            f"- integrator: {scene.integrator.label()}\n- samples: {samples_count}\n\n"
            f"Time series in mm (displacement), kV (voltage); phase portrait d in mm "
            f"(right) against v in m/s (down, Rerun's 2D convention).\n{extra}")


def close_recording(rec: rr.RecordingStream, timeout_s: float = 60.0) -> None:
    """Flush everything logged and close the sinks (writes the .rrd footer)."""
    rec.flush(timeout_sec=timeout_s)
    rec.disconnect()


def record_run(path: str | Path, scene, samples, events: Iterable = ()) -> None:
    """Write an offline run of ``scene`` (:class:`mcdea_sim.simulator.Samples`)
    to the .rrd file ``path``: every sample, spectra, phase portrait,
    Poincare points, guard events and notes."""
    rec = open_recording(path)
    logger = log_samples(rec, samples.data)
    beats = ""
    if len(samples) > 64:
        f_beat, _ = analysis.beat(samples.t, np.nan_to_num(samples.column("d_I")))
        beats = f"- dominant frequency of the envelope of d_I (beat): {f_beat:.3f} Hz\n"
    log_notes(rec, run_notes(scene, len(samples), beats + f"- spectra: {logger.spectra_logged}, "
                                                          f"Poincare points: {logger.poincare_logged}\n"))
    log_events(rec, events)
    close_recording(rec)


def sweep_window_s(rate: float) -> float:
    """Envelope window of a sweep at ``rate`` Hz/s, s: half a hertz of drive
    change, within 0.1..1 s (the default of :func:`mcdea_sim.experiments.sweep`)."""
    return min(1.0, max(0.1, 0.5 / rate))


def record_sweep(path: str | Path, scene, results: dict) -> None:
    """Write sweeps of ``scene`` to the .rrd file ``path``.

    ``results`` maps ``"forward"``/``"backward"`` to
    :class:`mcdea_sim.experiments.SweepResult`; the time series, spectra and
    phase portrait are those of the first result, the frequency response
    and peaks those of all."""
    rec = open_recording(path, sweep=True)
    first = next(iter(results.values()))
    log_samples(rec, first.samples.data)
    for direction, result in results.items():
        log_sweep(rec, direction, result.samples.t, result.samples.column("d_I"), result.drive_hz,
                  result.peaks, sweep_window_s(result.rate))
    log_peak_table(rec, {d: r.peaks for d, r in results.items()})
    sweeps = "\n".join(f"- {d} sweep {r.f_from:g} -> {r.f_to:g} Hz at {r.rate:g} Hz/s, "
                       f"{len(r.peaks)} peaks" for d, r in results.items())
    log_notes(rec, run_notes(scene, len(first.samples),
                             f"{sweeps}\n\nThe time series are those of the {next(iter(results))} sweep. "
                             f"The frequency response is a bar chart (any timeline) and a series on "
                             f"the `{FREQ_TIMELINE}` timeline with the peaks as labelled points.\n"))
    log_events(rec, first.simulator.events)
    close_recording(rec)
