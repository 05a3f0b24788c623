"""Plots with axes inside Rerun 2D views.

A Rerun ``Spatial2DView`` draws points, lines and text labels but no axes,
keeps one scale for x and y and points y down; a ``BarChartView`` or
``TimeSeriesView`` has axes but cannot label a point or name a bar. A
:class:`Frame` gives a 2D view a plot box: data entities are logged in
data units under ``<root>/data`` and a ``Transform3D`` on that entity maps
them into a fixed box of :data:`BOX_W` x :data:`BOX_H` view units (y up,
each axis scaled to its own range); the frame, grid, tick labels and axis
titles are logged under ``<root>/axes`` in view units. The view's visual
bounds are the box with margins for the labels, fixed in the blueprint, so
nothing is clipped whatever the data; when data leaves the current range
(a live stream), the transform and the axes are logged again, wider.
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

#: plot box in view units (the aspect of a typical panel)
BOX_W = 160.0
BOX_H = 100.0
#: room around the box for tick labels and axis titles, view units
MARGIN_LEFT, MARGIN_RIGHT, MARGIN_BOTTOM, MARGIN_TOP = 24.0, 6.0, 22.0, 12.0
AXIS_COLOUR = (170, 170, 170)
GRID_COLOUR = (60, 60, 60)
LABEL_COLOUR = (220, 220, 220)
#: radius of the invisible anchor points that carry text labels
ANCHOR_RADIUS = rr.Radius.ui_points(0.0)


def nice_step(span: float, target_ticks: int = 5) -> float:
    """A 1, 2 or 5 times a power of ten step giving about ``target_ticks`` ticks over ``span``."""
    if not span > 0 or not math.isfinite(span):
        return 1.0
    raw = span / target_ticks
    power = 10.0 ** math.floor(math.log10(raw))
    for factor in (1.0, 2.0, 2.5, 5.0, 10.0):
        if factor * power >= raw * 0.999:
            return factor * power
    return 10.0 * power


def nice_range(lo: float, hi: float, pad: float = 0.05, min_span: float = 1e-9) -> tuple[float, float]:
    """``[lo, hi]`` padded by ``pad`` of its span and widened to whole ticks."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return 0.0, 1.0
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    span = hi - lo
    lo, hi = lo - pad * span, hi + pad * span
    step = nice_step(hi - lo)
    return math.floor(lo / step + 1e-9) * step, math.ceil(hi / step - 1e-9) * step


def ticks(lo: float, hi: float) -> np.ndarray:
    step = nice_step(hi - lo)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return np.arange(first, last + 1) * step


def tick_text(value: float, step: float) -> str:
    """``value`` with as many decimals as the tick step needs (2.5 -> one)."""
    decimals = 0
    while decimals < 12 and abs(round(step, decimals) - step) > 1e-9 * step:
        decimals += 1
    text = f"{value:.{decimals}f}"
    return "0" if text.lstrip("-") == f"{0:.{decimals}f}" else text


def visual_bounds() -> rrb.VisualBounds2D:
    """The bounds of a view holding one frame: the box and its label margins."""
    return rrb.VisualBounds2D(x_range=[-MARGIN_LEFT, BOX_W + MARGIN_RIGHT],
                              y_range=[-MARGIN_TOP, BOX_H + MARGIN_BOTTOM])


class Frame:
    """Axes of one plot in a 2D view rooted at ``root``.

    Parameters
    ----------
    root:
        Entity path of the view's origin; data goes under ``root + "/data"``.
    x_label, y_label:
        Axis titles with their units.
    """

    def __init__(self, root: str, x_label: str, y_label: str) -> None:
        self.root = root
        self.data = f"{root}/data"
        self.axes = f"{root}/axes"
        self.x_label = x_label
        self.y_label = y_label
        self.x_range: tuple[float, float] | None = None
        self.y_range: tuple[float, float] | None = None

    def covers(self, x_range: tuple[float, float], y_range: tuple[float, float]) -> bool:
        return (self.x_range is not None and self.y_range is not None
                and self.x_range[0] <= x_range[0] and x_range[1] <= self.x_range[1]
                and self.y_range[0] <= y_range[0] and y_range[1] <= self.y_range[1])

    def fit(self, rec: rr.RecordingStream, x_range: tuple[float, float], y_range: tuple[float, float],
            *, pad: float = 0.05, min_span: tuple[float, float] = (1e-9, 1e-9)) -> bool:
        """Make the axes hold ``x_range`` x ``y_range`` (data units), growing
        the current ones; logs them (static: the axes of the whole recording,
        as far as it has come) when they change. Returns whether they changed."""
        if not all(math.isfinite(v) for v in (*x_range, *y_range)):
            return False
        if self.covers(x_range, y_range):
            return False
        if self.x_range is not None:
            x_range = (min(x_range[0], self.x_range[0]), max(x_range[1], self.x_range[1]))
            y_range = (min(y_range[0], self.y_range[0]), max(y_range[1], self.y_range[1]))
        self.x_range = nice_range(*x_range, pad=pad, min_span=min_span[0])
        self.y_range = nice_range(*y_range, pad=pad, min_span=min_span[1])
        self._log(rec)
        return True

    def to_view(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        return ((np.asarray(x) - x0) * BOX_W / (x1 - x0),
                BOX_H - (np.asarray(y) - y0) * BOX_H / (y1 - y0))

    def _log(self, rec: rr.RecordingStream) -> None:
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        sx, sy = BOX_W / (x1 - x0), BOX_H / (y1 - y0)
        # view = scale * data + translation: x right, y up in a box of BOX_W x BOX_H
        rec.log(self.data, rr.Transform3D(translation=[-x0 * sx, BOX_H + y0 * sy, 0.0],
                                          scale=[sx, -sy, 1.0]), static=True)
        xt, yt = ticks(x0, x1), ticks(y0, y1)
        xv, _ = self.to_view(xt, np.zeros_like(xt))
        _, yv = self.to_view(np.zeros_like(yt), yt)
        grid = [[[x, 0.0], [x, BOX_H]] for x in xv] + [[[0.0, y], [BOX_W, y]] for y in yv]
        rec.log(f"{self.axes}/grid", rr.LineStrips2D(grid, colors=[GRID_COLOUR],
                                                      radii=[rr.Radius.ui_points(0.5)]), static=True)
        rec.log(f"{self.axes}/box", rr.LineStrips2D(
            [[[0.0, 0.0], [BOX_W, 0.0], [BOX_W, BOX_H], [0.0, BOX_H], [0.0, 0.0]]],
            colors=[AXIS_COLOUR], radii=[rr.Radius.ui_points(0.8)]), static=True)
        xstep, ystep = nice_step(x1 - x0), nice_step(y1 - y0)
        rec.log(f"{self.axes}/x_ticks", rr.Points2D(
            np.column_stack([xv, np.full(len(xv), BOX_H + 4.0)]), radii=[ANCHOR_RADIUS],
            labels=[tick_text(v, xstep) for v in xt], colors=[LABEL_COLOUR], show_labels=True), static=True)
        rec.log(f"{self.axes}/y_ticks", rr.Points2D(
            np.column_stack([np.full(len(yv), -9.0), yv]), radii=[ANCHOR_RADIUS],
            labels=[tick_text(v, ystep) for v in yt], colors=[LABEL_COLOUR], show_labels=True), static=True)
        rec.log(f"{self.axes}/x_title", rr.Points2D([[0.5 * BOX_W, BOX_H + 11.0]], radii=[ANCHOR_RADIUS],
                                                     labels=[self.x_label], colors=[LABEL_COLOUR],
                                                     show_labels=True), static=True)
        rec.log(f"{self.axes}/y_title", rr.Points2D([[-4.0, -8.0]], radii=[ANCHOR_RADIUS],
                                                     labels=[self.y_label], colors=[LABEL_COLOUR],
                                                     show_labels=True), static=True)
