"""Rerun recordings of MCDEA runs: the functions that log a run or a
converted recording and the run logger that the sweeps (:mod:`.sweep_log`)
use too (their layouts, the blueprints, are in :mod:`.layout`).

What a run recording holds (entity paths are the constants below and the
roots in :mod:`.layout`):

- time series on the ``sim_time`` timeline (simulation time, s): ``d_I``,
  ``d_II`` (mm), both commanded voltages (kV), the modal coordinates
  in phase ``(d_I + d_II)/2`` and antiphase ``(d_I - d_II)/2`` (mm), and
  the beat envelope of ``d_I`` and ``d_II`` (mm, :func:`derived.envelope`:
  the analytic-signal amplitude averaged over one period of each drive,
  which removes the ripple at the drive frequency). Every series is drawn with
  Rerun's min/max aggregation, so a zoomed-out plot shows the swing as a
  band instead of the mean;
- the spectrum of ``d_I`` over the last :attr:`RunLogger.spectrum_window_s`
  seconds (the first ones over what there is, from
  :attr:`RunLogger.spectrum_every_s` on), up to three times the highest
  drive frequency, with ``f/2``, ``f`` and ``2f`` of each membrane's drive
  marked and named in its colour;
- the phase portrait (``d`` in mm against ``v`` in m/s) of both magnets
  over the last half second and the Poincare points, ``(d, v)`` once per
  drive period (one point: periodic; two: period doubling).

The spectrum, phase portrait and Poincare section are plots with axes in
2D views (:mod:`.plot2d`): the data are in data units under
``<view>/data``, mapped into the plot box by a transform.

A sweep recording (:mod:`.sweep_log`) holds the time series of each
direction, logged by the same :class:`RunLogger`, the frequency response
and the peak table.

Values are logged in display units (mm, kV, m/s, Hz); times in seconds on a
duration timeline. Open a file with ``rerun OUT.rrd``.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from .. import analysis
from ..model import SAMPLE_COLUMNS
from ..params import ConfigError
from . import derived, plot2d
from .layout import (
    EVENTS,
    NOTES,
    PHASE_ROOT,
    POINCARE_ROOT,
    SPECTRUM_ROOT,
    TIMELINE,
    blueprint,
)
from .viewer import viewer_target

APP_ID = "mcdea_sim"

COL = {name: i for i, name in enumerate(SAMPLE_COLUMNS)}
MM = 1e3     # m -> mm
KV = 1e-3    # V -> kV

SIDE_COLOURS = {"I": (31, 119, 180), "II": (214, 39, 40)}
SERIES = {
    # entity path below the root: (sample column or derived name, scale, legend name, colour)
    "timeseries/displacement/d_I": ("d_I", MM, "d_I (mm)", SIDE_COLOURS["I"]),
    "timeseries/displacement/d_II": ("d_II", MM, "d_II (mm)", SIDE_COLOURS["II"]),
    "timeseries/voltage/phi_I": ("phi_I", KV, "phi_I (kV)", SIDE_COLOURS["I"]),
    "timeseries/voltage/phi_II": ("phi_II", KV, "phi_II (kV)", SIDE_COLOURS["II"]),
    "timeseries/modes/in_phase": ("in_phase", MM, "in phase (d_I+d_II)/2 (mm)", (44, 160, 44)),
    "timeseries/modes/antiphase": ("antiphase", MM, "antiphase (d_I-d_II)/2 (mm)", (148, 103, 189)),
    "timeseries/envelope/d_I": ("env_I", MM, "envelope of d_I (mm)", SIDE_COLOURS["I"]),
    "timeseries/envelope/d_II": ("env_II", MM, "envelope of d_II (mm)", SIDE_COLOURS["II"]),
}
#: drawn as a band between the min and max of each pixel column when zoomed out
AGGREGATION = "MinMax"
SPECTRUM = f"{SPECTRUM_ROOT}/data/d_I"
SPECTRUM_PEAK = f"{SPECTRUM}/peak"
SPECTRUM_MARKS = f"{SPECTRUM_ROOT}/data/marks"   # children I, II (lines) and I/labels, II/labels
SPECTRUM_COLOUR = (200, 200, 200)
MARK_RATIOS = {"f/2": 0.5, "f": 1.0, "2f": 2.0}
#: the spectrum's x axis: up to this many times the highest drive frequency
SPECTRUM_SPAN = 3.0
#: spectrum x range without a drive, Hz
SPECTRUM_UNDRIVEN_HZ = 250.0
PHASE = {side: f"{PHASE_ROOT}/data/{side}" for side in ("I", "II")}
POINCARE = {side: f"{POINCARE_ROOT}/data/{side}" for side in ("I", "II")}


def parse_viewer_url(url: str, field: str = "rerun_url") -> rr.GrpcSink | rr.GrpcServerSink:
    """The gRPC sink for ``url`` (see :func:`viewer_target`)."""
    kind, where = viewer_target(url, field)
    if kind == "serve":
        return rr.GrpcServerSink(bind_ip="127.0.0.1", port=int(where))
    return rr.GrpcSink(str(where))


def open_recording(path: str | Path | None = None, url: str | None = None, *,
                   sweep: bool | Sequence[str] = False, time_window_s: float | None = None,
                   recording_id: str | None = None, batcher_config: rr.ChunkBatcherConfig | None = None,
                   sinks_out: list | None = None, span: tuple[float, float] | None = None,
                   write_footer: bool = True) -> rr.RecordingStream:
    """A new recording stream (no global state) writing to ``path`` (.rrd)
    and/or streaming per :func:`parse_viewer_url`, with the run's (or, with
    ``sweep``, the sweep's) blueprint as its default layout (time series
    over ``span``, s, when given). ``write_footer``: end the file with
    Rerun's manifest of every chunk (random access in the viewer), which
    the file sink keeps in memory until then, about 1 kB a chunk: a stream
    of unbounded length (the live view) leaves it out. The sinks are
    appended to ``sinks_out`` if given (a server sink has the viewer address
    in ``.uri``)."""
    if path is None and not url:
        raise ConfigError("rerun: give a .rrd path or a viewer url")
    if path is not None and Path(path).suffix != ".rrd":
        raise ConfigError(f"--rerun {path}: the file must end in .rrd")
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or f"mcdea-{uuid.uuid4().hex[:12]}",
                             batcher_config=batcher_config)
    sinks = []
    if path is not None:
        sinks.append(rr.FileSink(str(path), write_footer=write_footer))
    if url:
        sinks.append(parse_viewer_url(url))
    rec.set_sinks(*sinks, default_blueprint=blueprint(sweep=sweep, time_window_s=time_window_s, span=span))
    if sinks_out is not None:
        sinks_out.extend(sinks)
    return rec


def log_series_styles(rec: rr.RecordingStream, root: str = "", keys: Iterable[str] = SERIES) -> None:
    """Static series names, colours and the min/max aggregation (apply on every timeline)."""
    for key in keys:
        _, _, name, colour = SERIES[key]
        rec.log(f"{root}/{key}", rr.SeriesLines(colors=[colour], names=[name], widths=[1.2],
                                                aggregation_policy=AGGREGATION), static=True)


def log_notes(rec: rr.RecordingStream, markdown: str) -> None:
    rec.log(NOTES, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def log_events(rec: rr.RecordingStream, events: Iterable, root: str = "", start_s: float = 0.0) -> None:
    """Guard events (:class:`mcdea_sim.simulator.GuardEvent`) as text logs at
    their time, after a line at ``start_s`` that counts them (so the panel is
    never empty)."""
    events = list(events)
    prefix = f"{root.strip('/')} sweep: " if root else ""
    rec.set_time(TIMELINE, duration=float(start_s))
    rec.log(EVENTS, rr.TextLog(f"{prefix}{len(events)} guard event{'s' * (len(events) != 1)}",
                               level=rr.TextLogLevel.INFO))
    for event in events:
        rec.set_time(TIMELINE, duration=float(event.time))
        side = f" side {event.side}" if event.side else ""
        rec.log(EVENTS, rr.TextLog(f"{prefix}{event.kind}{side}: {event.detail}".rstrip(": "),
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
        Simulation time between spectra, s (the first one after this long).
    spectrum_window_s:
        Length of the window a spectrum is taken over, s (shorter for the
        first spectra, while less has been seen).
    envelope_window_s:
        History used for the envelope of each new block, s.
    root:
        Entity path prefix of the time series (a sweep direction: ``/forward``).
    plots:
        Log the spectrum, phase portrait and Poincare section (runs; not sweeps).
    series:
        The keys of :data:`SERIES` to log.
    lookahead_s:
        Log each row only once this much (s) of what follows it has been
        fed, so its envelope sees the signal on both sides (the analytic
        signal of a block has an edge effect at its end that shows as a
        spike at every block boundary); :meth:`finish` logs what is held.
        0 (a live view): every row at once.
    """

    def __init__(self, rec: rr.RecordingStream, display_rate: float | None = None,
                 spectrum_every_s: float = 0.25, spectrum_window_s: float = 1.0,
                 envelope_window_s: float = 2.0, root: str = "", plots: bool = True,
                 series: Iterable[str] = tuple(SERIES), lookahead_s: float = 0.0) -> None:
        if display_rate is not None and not display_rate > 0:
            raise ConfigError(f"display_rate = {display_rate!r}: must be positive (Hz) or None")
        if not (spectrum_every_s > 0 and spectrum_window_s > 0 and envelope_window_s > 0):
            raise ConfigError("spectrum_every_s, spectrum_window_s, envelope_window_s: must be positive (s)")
        if not lookahead_s >= 0:
            raise ConfigError(f"lookahead_s = {lookahead_s!r}: must be 0 or positive (s)")
        self.rec = rec
        self.lookahead_s = float(lookahead_s)
        self._ahead = np.zeros((0, len(SAMPLE_COLUMNS)))    # rows fed, not logged yet
        self.display_rate = display_rate
        self.spectrum_every_s = spectrum_every_s
        self.spectrum_window_s = spectrum_window_s
        self.envelope_window_s = envelope_window_s
        self.root = root.rstrip("/")
        self.plots = plots
        self.series = tuple(series)
        self._history = np.zeros((0, len(SAMPLE_COLUMNS)))
        self._period: float | None = None
        self._stride = 1
        self._t0: float | None = None
        self._next_spectrum: float | None = None
        self.phase_frame = plot2d.Frame(PHASE_ROOT, "d (mm)", "v (m/s)")
        self.poincare_frame = plot2d.Frame(POINCARE_ROOT, "d (mm)", "v (m/s)")
        self.spectrum_frame = plot2d.Frame(SPECTRUM_ROOT, "frequency (Hz)", "amplitude (mm)")
        self.rows_seen = 0
        self.rows_logged = 0
        self.spectra_logged = 0
        self.poincare_logged = 0
        log_series_styles(rec, self.root, self.series)
        if plots:
            for side, colour in SIDE_COLOURS.items():
                # static colour and size: the per-row columns then carry positions only
                rec.log(PHASE[side], rr.Points2D.from_fields(colors=[colour], radii=[rr.Radius.ui_points(1.5)]),
                        static=True)
                rec.log(POINCARE[side], rr.Points2D.from_fields(colors=[colour],
                                                                radii=[rr.Radius.ui_points(3.0)]), static=True)
            # the spectra of a block go in one column each (one Rerun call, not one per spectrum)
            rec.log(SPECTRUM, rr.LineStrips2D.from_fields(colors=[SPECTRUM_COLOUR],
                                                          radii=[rr.Radius.ui_points(1.0)]), static=True)
            rec.log(SPECTRUM_PEAK, rr.Points2D.from_fields(colors=[SPECTRUM_COLOUR], show_labels=True,
                                                           radii=[rr.Radius.ui_points(2.5)]), static=True)
        #: what the drive marks and the caption show now (logged again only when it changes)
        self._marks_shown: dict[str, tuple | None] = {"I": None, "II": None}
        self._caption_shown: tuple | None = None

    # ---- the pipeline -------------------------------------------------------
    def feed(self, data: np.ndarray) -> None:
        """Log the next block of sample rows (shape [n, 7], SI)."""
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(SAMPLE_COLUMNS):
            raise ValueError(f"sample rows must have shape [n, {len(SAMPLE_COLUMNS)}], got {data.shape}")
        if len(data) == 0:
            return
        self.rows_seen += len(data)
        if self._t0 is None:
            self._t0 = float(data[0, 0])
        self._learn_period(data)
        if self.lookahead_s > 0:
            data = np.concatenate([self._ahead, data]) if len(self._ahead) else data
            cut = int(np.searchsorted(data[:, 0], data[-1, 0] - self.lookahead_s, side="right"))
            data, self._ahead = data[:cut], data[cut:]
        if len(data):
            self._log_block(data, self._ahead)

    def finish(self) -> None:
        """Log the rows held back for :attr:`lookahead_s` (at the end of the data)."""
        if len(self._ahead):
            data, self._ahead = self._ahead, self._ahead[:0]
            self._log_block(data, self._ahead)

    def _follows(self, before: np.ndarray, after: np.ndarray) -> bool:
        return (self._period is not None and len(before) > 0 and len(after) > 0
                and after[0, 0] - before[-1, 0] <= 1.5 * self._period)

    def _log_block(self, data: np.ndarray, ahead: np.ndarray) -> None:
        """Log the rows ``data``; ``ahead``: rows after them, for the envelope only."""
        if len(self._history) and self._period is not None and not self._follows(self._history, data):
            self._history = self._history[:0]       # gap (dropped rows): no envelope across it
        if len(ahead) and self._period is not None:
            # up to the first gap
            gaps = np.flatnonzero(np.diff(ahead[:, 0]) > 1.5 * self._period)
            ahead = ahead[:gaps[0] + 1] if len(gaps) else ahead
            if not self._follows(data, ahead):
                ahead = ahead[:0]
        context = np.concatenate([self._history, data]) if len(self._history) else data
        new = slice(len(context) - len(data), len(context))
        shown = self._display_rows(data[:, 0])
        # the rows of the context on the display grid: the newly shown rows are its tail; the
        # envelope and the drive statistics use it (1/stride of the work at high rates)
        grid = context[self._display_rows(context[:, 0])] if self._stride > 1 else context
        later = ahead[self._display_rows(ahead[:, 0])] if self._stride > 1 else ahead
        if self.plots:
            self._fit_phase_frames(data)
        self._log_series(context[new][shown], grid, later)
        if self.plots:
            self._log_poincare(context, len(context) - len(data), grid)
            self._log_spectra(context, data[-1, 0])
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

    def _fit_phase_frames(self, data: np.ndarray) -> None:
        """Axes of the phase portrait and the Poincare section that hold every
        state of the block (both magnets), logged again wider when needed."""
        d = data[:, [COL["d_I"], COL["d_II"]]] * MM
        v = data[:, [COL["v_I"], COL["v_II"]]]
        if not (np.isfinite(d).any() and np.isfinite(v).any()):
            return
        x_range = (float(np.nanmin(d)), float(np.nanmax(d)))
        y_range = (float(np.nanmin(v)), float(np.nanmax(v)))
        self.rec.set_time(TIMELINE, duration=float(data[0, 0]))
        for frame in (self.phase_frame, self.poincare_frame):
            frame.fit(self.rec, x_range, y_range, min_span=(0.1, 0.01))
        self.rec.reset_time()

    def _drive_periods(self, grid: np.ndarray) -> list[float]:
        """Periods of the drives in ``grid`` (s; one when both drives share a
        frequency), or of the response of ``d_I`` without a drive; empty when
        neither oscillates."""
        t = grid[:, 0]
        drives = sorted(f for f in (derived.drive_frequency(t, grid[:, COL[f"phi_{side}"]])
                                    for side in ("I", "II")) if f > 0)
        if len(drives) == 2 and drives[1] - drives[0] < 0.01 * drives[1]:
            drives = drives[:1]
        if drives:
            return [1.0 / f for f in drives]
        d = grid[:, COL["d_I"]]
        if len(d) >= 16 and np.isfinite(d).all() and np.ptp(d) > 0:
            f, _ = analysis.dominant_frequency(t, d, fmin=0.2)
            return [1.0 / f] if f > 0 else []
        return []

    def _log_series(self, rows: np.ndarray, grid: np.ndarray, later: np.ndarray | None = None) -> None:
        """Log ``rows`` (the tail of ``grid``); ``later``: the rows after them on
        the display grid, which their envelope sees too."""
        if len(rows) == 0:
            return
        t = rows[:, 0]
        values = {name: rows[:, COL[name]] for name in ("d_I", "d_II", "phi_I", "phi_II")}
        keys = {SERIES[key][0] for key in self.series}
        if keys & {"in_phase", "antiphase"}:
            values["in_phase"], values["antiphase"] = derived.modal_coordinates(rows[:, COL["d_I"]],
                                                                                rows[:, COL["d_II"]])
        if keys & {"env_I", "env_II"}:
            dt = float(np.median(np.diff(grid[:, 0]))) if len(grid) > 1 else 0.0
            samples = [round(period / dt) for period in self._drive_periods(grid)] if dt > 0 else []
            extended = np.concatenate([grid, later]) if later is not None and len(later) else grid
            for key, side in (("env_I", "d_I"), ("env_II", "d_II")):
                values[key] = derived.envelope(extended[:, COL[side]], samples)[
                    len(grid) - len(rows):len(grid)]
        times = [rr.TimeColumn(TIMELINE, duration=t)]
        for key in self.series:
            name, scale, _, _ = SERIES[key]
            self.rec.send_columns(f"{self.root}/{key}", indexes=times,
                                  columns=rr.Scalars.columns(scalars=values[name] * scale))
        if self.plots:
            for side in ("I", "II"):
                positions = np.column_stack([rows[:, COL[f"d_{side}"]] * MM, rows[:, COL[f"v_{side}"]]])
                self.rec.send_columns(PHASE[side], indexes=times,
                                      columns=rr.Points2D.columns(positions=positions))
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
            times, points = analysis.poincare(
                t[start:], context[start:, COL[f"d_{name}"]], context[start:, COL[f"v_{name}"]],
                phi=phi[side][start:], level=level)
            if len(times) == 0:
                continue
            positions = np.column_stack([points[:, 0] * MM, points[:, 1]])
            self.rec.send_columns(POINCARE[name], indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                                  columns=rr.Points2D.columns(positions=positions))
            if name == "I":
                self.poincare_logged += len(times)

    def _log_spectra(self, context: np.ndarray, t_last: float) -> None:
        if self._next_spectrum is None:
            self._next_spectrum = self._t0 + self.spectrum_every_s
        t = context[:, 0]
        spectra = []
        while self._next_spectrum <= t_last + 1e-12:
            at = self._next_spectrum
            self._next_spectrum += self.spectrum_every_s
            lo, hi = np.searchsorted(t, [at - self.spectrum_window_s - 1e-12, at + 1e-12])
            if hi - lo < 32:
                continue
            spectrum = self._spectrum(at, context[lo:hi])
            if spectrum is not None:
                spectra.append(spectrum)
        self._send_spectra(spectra)

    def log_spectrum(self, at: float, window: np.ndarray) -> None:
        """Spectrum of ``d_I`` over the rows ``window`` logged at time ``at``
        (s), with the drive frequencies of both membranes marked."""
        spectrum = self._spectrum(at, window)
        self._send_spectra([spectrum] if spectrum is not None else [])

    def _spectrum(self, at: float, window: np.ndarray) -> tuple | None:
        """The spectrum of ``d_I`` over ``window`` at ``at`` (s): ``(at, strip
        [k, 2], peak [2], peak label)``, None if the window has a gap. The
        axes, the drive marks and the caption are logged here when they
        change (they hold until they change again)."""
        t = window[:, 0]
        d_i = window[:, COL["d_I"]]
        if not np.isfinite(d_i).all():
            return None
        drives = {name: derived.drive_frequency(t, window[:, COL[f"phi_{name}"]]) for name in ("I", "II")}
        nyquist = 0.5 / float(np.median(np.diff(t)))
        highest = max(drives.values())
        f_max = min(nyquist, SPECTRUM_SPAN * highest if highest > 0 else SPECTRUM_UNDRIVEN_HZ)
        freqs, amp = derived.window_spectrum(t, d_i, f_max)
        amp = amp * MM
        width = float(freqs[1] - freqs[0])
        frame = self.spectrum_frame
        frame.fit(self.rec, (0.0, f_max), (0.0, float(amp.max()) if amp.max() > 0 else 1e-3),
                  pad=0.0, min_span=(1.0, 1e-3))
        if drives["II"] > 0 and drives["I"] > 0 and abs(drives["II"] - drives["I"]) < width:
            drives["II"] = 0.0           # same frequency: one set of marks
        top = frame.y_range[1]
        for row, (name, f_drive) in enumerate(drives.items()):
            marks = [(key, ratio * f_drive) for key, ratio in MARK_RATIOS.items()
                     if f_drive > 0 and ratio * f_drive <= frame.x_range[1]]
            # a mark moves only when the drive's frequency does (by more than a tenth of a bin)
            shown = (tuple((key, round(f / (0.1 * width))) for key, f in marks), top) if marks else ()
            if shown == self._marks_shown[name]:
                continue
            self._marks_shown[name] = shown
            self.rec.set_time(TIMELINE, duration=float(at))
            path = f"{SPECTRUM_MARKS}/{name}"
            if not marks:
                self.rec.log(path, rr.Clear(recursive=True))
                continue
            colour = SIDE_COLOURS[name]
            # the lines stop below the names
            self.rec.log(path, rr.LineStrips2D([[[f, 0.0], [f, 0.82 * top]] for _, f in marks], colors=[colour],
                                               radii=[rr.Radius.ui_points(0.8)]))
            # the names at the top, membrane II's a line lower (31 and 32 Hz overlap)
            label_y = top * (0.97 - 0.08 * row)
            self.rec.log(f"{path}/labels", rr.Points2D(
                [[f, label_y] for _, f in marks], radii=[plot2d.ANCHOR_RADIUS], colors=[colour],
                labels=[key.replace("f", f"f_{name}") for key, _ in marks], show_labels=True))
        caption = "\n".join(f"f_{name} = {f:.1f} Hz (drive {name})" for name, f in drives.items() if f > 0)
        where = (0.86 * frame.x_range[1], top * 0.35)
        if (caption, where) != self._caption_shown:
            self._caption_shown = (caption, where)
            self.rec.set_time(TIMELINE, duration=float(at))
            self.rec.log(f"{SPECTRUM_MARKS}/caption", rr.Points2D(
                [where], radii=[plot2d.ANCHOR_RADIUS], colors=[plot2d.LABEL_COLOUR],
                labels=[caption or "no AC drive"], show_labels=True))
        self.rec.reset_time()
        peak = int(np.argmax(amp))
        return (at, np.column_stack([freqs, amp]), (freqs[peak], amp[peak]),
                f"d_I {amp[peak]:.3f} mm at {freqs[peak]:.1f} Hz")

    def _send_spectra(self, spectra: list[tuple]) -> None:
        """Spectra (from :meth:`_spectrum`) and their peaks, one column each."""
        if not spectra:
            return
        times = [rr.TimeColumn(TIMELINE, duration=[s[0] for s in spectra])]
        self.rec.send_columns(SPECTRUM, indexes=times,
                              columns=rr.LineStrips2D.columns(strips=[s[1] for s in spectra]))
        self.rec.send_columns(SPECTRUM_PEAK, indexes=times, columns=rr.Points2D.columns(
            positions=np.array([s[2] for s in spectra], dtype=float), labels=[s[3] for s in spectra]))
        self.spectra_logged += len(spectra)


def log_samples(rec: rr.RecordingStream, data: np.ndarray, **options) -> RunLogger:
    """Log a whole offline run (sample rows [n, 7], SI) at full rate;
    ``options`` go to :class:`RunLogger`."""
    logger = RunLogger(rec, **options)
    logger.feed(data)
    return logger




def run_notes(scene, samples_count: int, extra: str = "") -> str:
    """Markdown description of a run of ``scene`` for the notes panel."""
    drive = "\n".join(f"- drive {name}: `{signal!r}`" for name, signal in zip(("I", "II"), scene.drive))
    return (f"# {scene.name}\n\n{scene.description.strip()}\n\n{drive}\n"
            f"- integrator: {scene.integrator.label()}\n- samples: {samples_count}\n\n"
            f"Units: displacement mm, voltage kV, velocity m/s, frequency Hz, time s. The beat "
            f"envelope is the amplitude of the analytic signal averaged over one period of each drive.\n{extra}")


def time_span(t: np.ndarray) -> tuple[float, float] | None:
    """(first, last) of the sample times ``t`` (s), None when empty."""
    return (float(np.min(t)), float(np.max(t))) if len(t) else None


def close_recording(rec: rr.RecordingStream, timeout_s: float = 60.0) -> None:
    """Flush everything logged and close the sinks (writes the .rrd footer)."""
    rec.flush(timeout_sec=timeout_s)
    rec.disconnect()


def record_run(path: str | Path, scene, samples, events: Iterable = ()) -> None:
    """Write an offline run of ``scene`` (:class:`mcdea_sim.simulator.Samples`)
    to the .rrd file ``path``: every sample, spectra, phase portrait,
    Poincare points, guard events and notes."""
    rec = open_recording(path, span=time_span(samples.t))
    logger = log_samples(rec, samples.data)
    beats = ""
    if len(samples) > 64:
        f_beat, _ = analysis.beat(samples.t, np.nan_to_num(samples.column("d_I")))
        beats = f"- dominant frequency of the envelope of d_I (beat): {f_beat:.3f} Hz\n"
    log_notes(rec, run_notes(scene, len(samples), beats + f"- spectra: {logger.spectra_logged}, "
                                                          f"Poincare points: {logger.poincare_logged}\n"))
    log_events(rec, events, start_s=float(samples.t[0]) if len(samples) else 0.0)
    close_recording(rec)
