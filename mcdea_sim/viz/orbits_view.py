"""Pictures of periodic-orbit branches: a matplotlib figure (PNG) and a
Rerun recording of the same response diagram.

Stable parts of a branch are solid, unstable parts dashed; folds,
period doublings and Neimark-Sacker points are marked; the forward and
backward brute-force sweeps (when the continued parameter is the drive
frequency) are drawn beneath. The lower panel shows the largest Floquet
multiplier modulus (1: the stability boundary).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..params import ConfigError
from ..studies.orbits import BifurcationDiagram

MM = 1e3
BRANCH_COLOURS = {1: "#1f77b4", 2: "#d62728", 4: "#9467bd"}
SWEEP_STYLE = {"forward": {"color": "0.55", "lw": 0.9, "label": "forward sweep"},
               "backward": {"color": "#ff9f4a", "lw": 0.9, "label": "backward sweep"}}
MARKERS = {"fold": ("o", "fold"), "period_doubling": ("s", "period doubling"),
           "neimark_sacker": ("D", "Neimark-Sacker")}


def _runs(stable: np.ndarray):
    """Index ranges of consecutive points with the same stability (sharing
    their end points, so the line is unbroken)."""
    start = 0
    for i in range(1, len(stable) + 1):
        if i == len(stable) or stable[i] != stable[start]:
            yield start, min(i + 1, len(stable)), bool(stable[start])
            start = i


def response_figure(result: BifurcationDiagram, title: str, sweeps: Mapping[str, tuple] | None = None,
                    side: int = 0, label: str | None = None) -> Figure:
    """Amplitude of magnet ``side`` (0: I, 1: II) along every branch of
    ``result``; ``sweeps`` maps ``forward``/``backward`` to (parameter
    values, amplitudes in m) of brute-force sweeps."""
    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    ax, ax_mu = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    for direction, (x, amp) in (sweeps or {}).items():
        ax.plot(x, np.asarray(amp) * MM, zorder=1, **SWEEP_STYLE[direction])
    seen = set()
    for branch in result.branches:
        if not branch.points:
            continue
        colour = BRANCH_COLOURS.get(branch.period_multiple, "k")
        p = np.array([pt.param for pt in branch.points])
        a = np.array([pt.amplitude_m[side] for pt in branch.points]) * MM
        mu = np.array([np.max(np.abs(pt.multipliers)) for pt in branch.points])
        stable = np.array([pt.stable for pt in branch.points])
        for i, j, is_stable in _runs(stable):
            key = (branch.period_multiple, is_stable)
            name = (f"period {branch.period_multiple}, {'stable' if is_stable else 'unstable'}"
                    if key not in seen else None)
            seen.add(key)
            style = "-" if is_stable else "--"
            ax.plot(p[i:j], a[i:j], style, color=colour, lw=1.8, label=name, zorder=3)
            ax_mu.plot(p[i:j], mu[i:j], style, color=colour, lw=1.2)
    marked = set()
    for bif in result.bifurcations:
        marker, name = MARKERS[bif.kind]
        ax.plot(bif.param, bif.amplitude_m[side] * MM, marker, ms=7, mfc="white", mec="k", mew=1.2,
                zorder=5, label=name if bif.kind not in marked else None)
        marked.add(bif.kind)
        ax.annotate(f"{bif.param:.2f}", (bif.param, bif.amplitude_m[side] * MM), xytext=(5, 5),
                    textcoords="offset points", fontsize=8)
    ax_mu.axhline(1.0, color="k", lw=0.6)
    ax_mu.set_ylabel("max |multiplier|")
    ax_mu.set_xlabel(label or result.key)
    ax.set_ylabel(f"amplitude of $d_{{{'I' if side == 0 else 'II'}}}$ (half peak-to-peak, mm)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax_mu.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def save_figure(fig: Figure, path: str | Path) -> None:
    fig.savefig(path, dpi=110)


#: timeline steps over the parameter range of an orbits recording
STEPS = 1_000_000


def record(path: str | Path, result: BifurcationDiagram, title: str,
           sweeps: Mapping[str, tuple] | None = None) -> None:
    """Write the response diagram to the .rrd file ``path``: each branch's
    amplitude of d_I and d_II (mm) and largest multiplier modulus as series
    on a ``param_step`` timeline (the point's index along the parameter, its
    value in the entity name), the stable and unstable points as separate
    series, the bifurcations as labelled points, the sweeps beneath, and a
    table of the bifurcations."""
    import uuid

    import rerun as rr

    from . import layout, rerun_log

    if Path(path).suffix != ".rrd":
        raise ConfigError(f"--rerun {path}: the file must end in .rrd")
    rec = rr.RecordingStream(rerun_log.APP_ID, recording_id=f"mcdea-orbits-{uuid.uuid4().hex[:12]}")
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=layout.orbits_blueprint(result.key, STEPS))
    timeline = layout.ORBITS_TIMELINE
    values = sorted({pt.param for b in result.branches for pt in b.points} | {
        x for _, (xs, _) in (sweeps or {}).items() for x in xs})
    lo = values[0] if values else 0.0
    span = (values[-1] - lo) if len(values) > 1 else 1.0
    resolution = STEPS / span if span > 0 else 1.0

    def index(x):
        return np.rint((np.asarray(x) - lo) * resolution).astype(np.int64)

    def distinct(x):
        """:func:`index` of the points of one series, each its own (a fold's
        two stable sides share parameters, and points a multiplier's step
        control put closer than a step would share an index: a table of the
        recording keeps one value per index); a shared one moves a step on."""
        idx = index(x)
        order = np.argsort(idx, kind="stable")
        steps = idx[order]
        for i in range(1, len(steps)):
            steps[i] = max(steps[i], steps[i - 1] + 1)
        idx[order] = steps
        return idx

    for direction, (xs, amp) in (sweeps or {}).items():
        entity = f"{layout.ORBITS}/sweep/{direction}"
        rec.log(entity, rr.SeriesLines(names=[f"{direction} sweep, d_I (mm)"]), static=True)
        rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, sequence=index(xs))],
                         columns=rr.Scalars.columns(scalars=np.asarray(amp) * MM))
    for branch in result.branches:
        for side, name in ((0, "d_I"), (1, "d_II")):
            for is_stable in (True, False):
                pts = [pt for pt in branch.points if pt.stable == is_stable]
                if not pts:
                    continue
                kind = "stable" if is_stable else "unstable"
                entity = f"{layout.ORBITS}/branch{branch.id}/{kind}/{name}"
                rec.log(entity, rr.SeriesPoints(names=[(f"branch {branch.id} (period "
                                                       f"{branch.period_multiple}), {kind}, {name} (mm)")],
                                                marker_sizes=[2.0 if is_stable else 1.0]), static=True)
                rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, sequence=distinct(
                    [pt.param for pt in pts]))], columns=rr.Scalars.columns(
                        scalars=[pt.amplitude_m[side] * MM for pt in pts]))
        entity = f"{layout.MULTIPLIERS}/branch{branch.id}"
        rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, sequence=distinct(
            [pt.param for pt in branch.points]))], columns=rr.Scalars.columns(
                scalars=[float(np.max(np.abs(pt.multipliers))) for pt in branch.points]))
    lines = [f"# {title}", "", (f"Timeline `{timeline}`: {result.key} = {lo:.6g} + step / "
             f"{resolution:.6g}"), "", "| kind | parameter | branch | amplitude d_I (mm) |",
             "|---|---|---|---|"]
    for k, bif in enumerate(result.bifurcations):
        entity = f"{layout.ORBITS}/bifurcations/b{k}"
        rec.log(entity, rr.SeriesPoints(markers=["diamond"], marker_sizes=[6.0],
                                        names=[f"{bif.kind} at {bif.param:.4f}"]), static=True)
        rec.set_time(timeline, sequence=int(index(bif.param)))
        rec.log(entity, rr.Scalars(bif.amplitude_m[0] * MM))
        lines.append(f"| {bif.kind} | {bif.param:.6g} | {bif.branch} | {bif.amplitude_m[0] * MM:.4f} |")
    rec.reset_time()
    for f in result.failures:
        lines.append(f"\nFailure on branch {f.branch} at {f.where}: {f.reason}")
    rec.log(layout.NOTES, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    rerun_log.close_recording(rec)
