"""The Rerun layouts (blueprints) of the recordings: which views a run, a
sweep, a continuation or a campaign opens with, where they look (the entity roots
below, which the loggers write to) and how they share the window.

The logging is in :mod:`.rerun_log` (runs, converted recordings),
:mod:`.sweep_log` (sweeps), :mod:`mcdea_sim.viz.orbits_view` (continuations)
and :mod:`.campaign_view` (campaign maps); each opens its stream with the layout from here as the default blueprint. To add a view: add its
root here, the view to the layout, and the logging of its data under the
root.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

from . import plot2d

#: simulation time, s (duration timeline)
TIMELINE = "sim_time"
#: the roots the views of a run look at (the 2D plots log their data below
#: ``<root>/data``, see :mod:`.plot2d`)
SPECTRUM_ROOT = "/spectrum"
PHASE_ROOT = "/phase"
POINCARE_ROOT = "/poincare"
FREQ_RESPONSE = "/frequency_response"   # data/<direction> (curve), data/peaks/<direction>, data/labels
PEAKS_TABLE = "/peak_table"
NOTES = "/notes"
EVENTS = "/events"
DRIVE_SERIES = "timeseries/drive/f"      # below /<direction>: drive frequency of a sweep, Hz

#: phase portrait: how much history the view shows behind the time cursor, s
PHASE_HISTORY_S = 0.5

#: the continuation's timeline: one step per drawn parameter value
ORBITS_TIMELINE = "param_step"
ORBITS = "/orbits"
MULTIPLIERS = "/multipliers"
#: a campaign's map (:mod:`.campaign_view`) and its notes
CAMPAIGN_MAP = "campaign/map"
CAMPAIGN_NOTES = "campaign/notes"


def _panels(timeline: str = TIMELINE, follow: bool = True) -> list:
    # the side panels closed, the time panel as a slim bar; the cursor follows the
    # newest data, so a finished recording opens at its end with everything visible
    time_panel = (rrb.TimePanel(state="collapsed", timeline=timeline, play_state="following")
                  if follow else rrb.TimePanel(state="collapsed", timeline=timeline))
    return [rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"), time_panel]


def _time_axis(span: tuple[float, float] | None) -> rrb.TimeAxis:
    """All time series on one linked axis; over ``span`` (s) when given (the whole run)."""
    if span is None:
        return rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
    return rrb.TimeAxis(link=rrb.components.LinkAxis.Independent, view_range=rr.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seconds=span[0]), end=rrb.TimeRangeBoundary.absolute(seconds=span[1])))


def _series_view(name: str, origin: str = "/", contents=None, ranges=None,
                 span: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=origin, contents=contents or "$origin/**", name=name,
                              axis_x=_time_axis(span), time_ranges=ranges,
                              plot_legend=rrb.PlotLegend(visible=True))


def _plot_view(origin: str, name: str, ranges=None) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(origin=origin, name=name, visual_bounds=plot2d.visual_bounds(),
                             time_ranges=ranges)


def run_blueprint(time_window_s: float | None = None, span: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The layout of a run (offline, converted or live).

    ``time_window_s``: show only the last ``time_window_s`` seconds of the
    time series behind the time cursor (live streams); None shows everything.
    ``span``: the time range (s) the time series open on (the whole run).
    """
    ranges = None
    if time_window_s is not None:
        ranges = rrb.VisibleTimeRange(TIMELINE,
                                      start=rrb.TimeRangeBoundary.cursor_relative(seconds=-time_window_s),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    time_series = rrb.Vertical(
        _series_view("Displacement d_I, d_II (mm) vs time (s)", "/timeseries/displacement", ranges=ranges, span=span),
        _series_view("Modal coordinates (mm) vs time (s)", "/timeseries/modes", ranges=ranges, span=span),
        _series_view("Beat envelope (mm) vs time (s)", "/timeseries/envelope", ranges=ranges, span=span),
        _series_view("Commanded voltage phi (kV) vs time (s)", "/timeseries/voltage", ranges=ranges, span=span),
        name="Time series")
    spectrum = _plot_view(SPECTRUM_ROOT, "Spectrum of d_I (mm vs Hz), last second")
    phase = rrb.Horizontal(
        _plot_view(PHASE_ROOT, f"Phase portrait, last {PHASE_HISTORY_S:g} s",
                   ranges=rrb.VisibleTimeRange(
                       TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-PHASE_HISTORY_S),
                       end=rrb.TimeRangeBoundary.cursor_relative())),
        _plot_view(POINCARE_ROOT, "Poincare section",
                   ranges=rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                               end=rrb.TimeRangeBoundary.cursor_relative())))
    # a live stream carries no guard events (the node counts them in /diagnostics)
    notes = rrb.TextDocumentView(origin=NOTES, name="Run") if time_window_s is not None else rrb.Tabs(
        rrb.TextDocumentView(origin=NOTES, name="Run"), rrb.TextLogView(origin=EVENTS, name="Guard events"),
        name="Notes")
    return rrb.Blueprint(
        rrb.Horizontal(time_series, rrb.Vertical(spectrum, phase, notes, row_shares=[4, 4, 2]),
                       column_shares=[3, 2]),
        *_panels(), collapse_panels=False)


def sweep_blueprint(directions: Sequence[str] = ("forward", "backward"),
                    span: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The layout of a sweep recording with the given directions; ``span``:
    the time range (s) the time series open on (the longest sweep)."""
    views = []
    for direction in directions:
        views.append(_series_view(f"{direction.capitalize()} sweep: displacement d_I, d_II (mm) vs time (s)",
                                  f"/{direction}/timeseries/displacement", span=span))
    views.append(_series_view("Drive frequency (Hz) vs time (s), " + ", ".join(directions),
                              contents=[f"/{d}/{DRIVE_SERIES}" for d in directions], span=span))
    notes = rrb.Tabs(rrb.TextDocumentView(origin=NOTES, name="Sweep"),
                     rrb.TextLogView(origin=EVENTS, name="Guard events"), name="Notes")
    response = rrb.Vertical(
        _plot_view(FREQ_RESPONSE, "Frequency response: amplitude of d_I (mm) vs drive frequency (Hz)"),
        rrb.TextDocumentView(origin=PEAKS_TABLE, name="Peak table (Hz, mm)"), notes,
        row_shares=[5, 3, 2])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*views, name="Time series", row_shares=[2] * len(directions) + [1]),
                       response, column_shares=[1, 1]),
        *_panels(), collapse_panels=False)


def blueprint(sweep: bool | Sequence[str] = False, time_window_s: float | None = None,
              span: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The blueprint of a run, or of a sweep (``sweep``: True or its directions)."""
    if sweep:
        return sweep_blueprint(("forward", "backward") if sweep is True else tuple(sweep), span)
    return run_blueprint(time_window_s, span)


def orbits_blueprint(param_key: str, steps: int) -> rrb.Blueprint:
    """The layout of a continuation (:func:`mcdea_sim.viz.orbits_view.record`):
    the amplitude of every branch and the largest multiplier against the
    parameter (``steps`` steps of :data:`ORBITS_TIMELINE`), the series open
    on the whole range, and the bifurcations."""
    whole = rrb.TimeAxis(link=rrb.components.LinkAxis.Independent, view_range=rr.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seq=0), end=rrb.TimeRangeBoundary.absolute(seq=steps)))
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(origin=ORBITS, name=f"Periodic orbits: amplitude (mm) vs {param_key}",
                               plot_legend=rrb.PlotLegend(visible=True), axis_x=whole),
            rrb.TimeSeriesView(origin=MULTIPLIERS, name="Largest Floquet multiplier modulus",
                               axis_x=whole),
            row_shares=[3, 1]),
        rrb.TextDocumentView(origin=NOTES, name="Bifurcations"), column_shares=[3, 1]),
        *_panels(ORBITS_TIMELINE, follow=False), collapse_panels=False)


def campaign_blueprint() -> rrb.Blueprint:
    """The layout of a campaign map (:func:`.campaign_view.record_campaign`)."""
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial2DView(origin=CAMPAIGN_MAP, name="map"),
                                        rrb.TextDocumentView(origin=CAMPAIGN_NOTES, name="campaign"),
                                        column_shares=[3, 1]))
