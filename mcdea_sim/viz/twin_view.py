"""A Rerun recording of the twin over a recording (``mcdea-sim twin --rerun``).

On the ``sim_time`` timeline (s of the recording):

- one plot per estimated parameter: the estimate (thick line), its band of
  two standard deviations either side (thin lines in the same colour) and,
  when the recording knows it, the true value (black);
- the innovation statistics: the normalised innovation squared summed over
  the health window divided by its chi-square bound (above 1: the device
  no longer matches), and the health level (0 OK, 1 WARN, 2 ERROR);
- each laser's last reading of every update minus the twin's prediction
  of it (um), against two standard deviations of the laser noise;
- the health transitions as a text log and the run's summary as notes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..studies.twin import LEVEL_NAMES
from .layout import TIMELINE
from .rerun_log import APP_ID, close_recording

ROOT = "/twin"
PARAMS = f"{ROOT}/parameters"
HEALTH = f"{ROOT}/innovations"
READINGS = f"{ROOT}/readings"
LOG = f"{ROOT}/health"
NOTES = f"{ROOT}/notes"
COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14),
           (140, 86, 75)]
TRUE_COLOUR = (255, 191, 0)   # amber: visible on the viewer's dark background
BOUND_COLOUR = (120, 120, 120)
SIDE_COLOURS = ((31, 119, 180), (214, 39, 40))


def display(key: str) -> tuple[float, str]:
    """Scale and unit a parameter is shown in (lengths in mm)."""
    from ..studies.twin import UNITS
    unit = UNITS.get(key.rsplit(".", 1)[-1], "")
    return (1e3, "mm") if unit == "m" else (1.0, unit)


def _lighter(colour, amount=0.55):
    return tuple(int(c + (255 - c) * amount) for c in colour)


def blueprint(keys, span: tuple[float, float]) -> rrb.Blueprint:
    axis = rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal, view_range=rr.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seconds=span[0]),
        end=rrb.TimeRangeBoundary.absolute(seconds=span[1])))
    legend = rrb.PlotLegend(visible=True)
    views = []
    for i, key in enumerate(keys):
        _, unit = display(key)
        views.append(rrb.TimeSeriesView(origin=f"{PARAMS}/{i}", name=f"{key} ({unit}): estimate, "
                                        "2 std band, true", axis_x=axis, plot_legend=legend))
    side = rrb.Vertical(
        rrb.TimeSeriesView(origin=HEALTH, name="Innovations over the window / chi-square bound; "
                                               "health (0 OK, 1 WARN, 2 ERROR)",
                           axis_x=axis, plot_legend=legend),
        rrb.TimeSeriesView(origin=READINGS, name="Laser readings minus the twin's prediction "
                                                 "(um), and the laser noise (2 std)",
                           axis_x=axis, plot_legend=legend),
        rrb.Tabs(rrb.TextDocumentView(origin=NOTES, name="Twin"),
                 rrb.TextLogView(origin=LOG, name="Health")),
        row_shares=[2, 2, 2])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*views, name="Estimates"), side, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE), collapse_panels=False)


def _series(rec, path: str, t: np.ndarray, values: np.ndarray, name: str, colour, width: float
            ) -> None:
    keep = np.isfinite(values) & np.isfinite(t)
    if not keep.any():
        return
    rec.log(path, rr.SeriesLines(colors=[colour], names=[name], widths=[width]), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t[keep])],
                     columns=rr.Scalars.columns(scalars=values[keep]))


def record(path: str | Path, run, stem: str | None = None) -> None:
    """Write a :class:`mcdea_sim.studies.twin_offline.TwinRun` to the .rrd file ``path``
    (its recording id ``mcdea-twin-STEM``; default STEM: the file's stem)."""
    t = run.t
    span = (float(t[0]) - run.settings.update_period, float(t[-1]))
    rec = rr.RecordingStream(APP_ID, recording_id=f"mcdea-twin-{stem or Path(path).stem}")
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=blueprint(run.keys, span))
    for i, key in enumerate(run.keys):
        scale, unit = display(key)
        colour = COLOURS[i % len(COLOURS)]
        root = f"{PARAMS}/{i}"
        _series(rec, f"{root}/estimate", t, run.mean[:, i] * scale, f"estimate ({unit})", colour, 2.5)
        _series(rec, f"{root}/upper", t, (run.mean[:, i] + 2 * run.std[:, i]) * scale,
                "+2 std", _lighter(colour), 1.0)
        _series(rec, f"{root}/lower", t, (run.mean[:, i] - 2 * run.std[:, i]) * scale,
                "-2 std", _lighter(colour), 1.0)
        if run.truth is not None:
            _series(rec, f"{root}/true", t, run.truth[:, i] * scale, f"true ({unit})", TRUE_COLOUR, 1.5)
    _series(rec, f"{HEALTH}/ratio", t, run.ratio, "innovations / bound", (214, 39, 40), 1.5)
    _series(rec, f"{HEALTH}/bound", t, np.ones_like(t), "bound", BOUND_COLOUR, 1.0)
    _series(rec, f"{HEALTH}/level", t, run.level.astype(float), "health level", (44, 160, 44), 1.5)
    for side, name in enumerate(("I", "II")):
        measured, predicted = run.measured[side], run.predicted[side]
        _series(rec, f"{READINGS}/innovation_{name}", predicted[:, 0],
                (measured[:, 1] - predicted[:, 1]) * 1e6, f"laser {name}: measured - predicted",
                SIDE_COLOURS[side], 1.0)
    noise = run.source.get("laser_noise_m", 0.0) * 1e6
    if noise > 0:
        for sign, label in ((1, "+2 std of the laser"), (-1, "-2 std of the laser")):
            _series(rec, f"{READINGS}/noise_{'upper' if sign > 0 else 'lower'}", t,
                    np.full_like(t, 2 * sign * noise), label, BOUND_COLOUR, 1.0)
    levels = {0: rr.TextLogLevel.INFO, 1: rr.TextLogLevel.WARN, 2: rr.TextLogLevel.ERROR}
    for when, level, message in run.transitions:
        rec.set_time(TIMELINE, duration=float(when))
        rec.log(LOG, rr.TextLog(f"{LEVEL_NAMES[level]}: {message}", level=levels[level]))
    rec.reset_time()
    rec.log(NOTES, rr.TextDocument(notes(run), media_type=rr.MediaType.MARKDOWN), static=True)
    close_recording(rec)


def notes(run) -> str:
    from ..studies.twin_offline import format_report
    report = run.as_dict()
    lines = [f"## Twin of {Path(report['recording']).name}", "",
             (f"- scene `{report['scene']}`, {report['source']} recording, {report['members']} "
             f"members, updates every {run.settings.update_period:g} s"),
             (f"- readings every {report['readings_period_s'] * 1e3:.3g} ms, noise added "
             f"{report['noise_added_m'] * 1e6:.3g} um"), "", "```", format_report(run), "```"]
    return "\n".join(lines)


__all__ = ["record"]
