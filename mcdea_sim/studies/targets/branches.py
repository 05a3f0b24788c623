"""The kinds measured on a continuation of periodic orbits: ``fold``,
``period_doubling``, ``period_doubled_branch`` and ``threshold`` (a
bifurcation followed in a second parameter)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ...params import Params
from .. import orbits
from .measurement import Measurement, Point, cache_key, set_args
from .options import BranchOptions, ThresholdOptions
from .target import Target

#: a real multiplier: imaginary part below this fraction of its modulus
REAL_TOL = 1e-9


def _branch(ev: Point, target: Target, switch: bool) -> orbits.BifurcationDiagram:
    o = target.measure

    def compute():
        space = orbits.ParameterSpace(target.scene, ev.overrides(target))
        options = orbits.ContinuationOptions(ds=min(orbits.DS_START, o.max_step),
                                             ds_max=o.max_step, switch=switch, settle_s=o.settle)
        result = orbits.compute(space, o.param, o.start, o.end, options)
        if not any(b.points for b in result.branches):
            reason = result.failures[0].reason if result.failures else "no orbit"
            raise orbits.OrbitFailure(reason)
        return result
    return ev.cached(cache_key(target, ev, "branch", o.param, o.start, o.end, o.settle,
                          o.max_step, switch), compute)


def _pick(params: Sequence[float], pick: str, near: float) -> float:
    if pick == "highest":
        return max(params)
    if pick == "lowest":
        return min(params)
    return min(params, key=lambda p: abs(p - near))


def nearest_to_minus_one(result: orbits.BifurcationDiagram, branch: int = 0,
                         window: tuple[float, float] = (-math.inf, math.inf)
                         ) -> tuple[float, float]:
    """``(parameter, |mu|)`` where a real negative multiplier of the branch
    comes closest to -1 in modulus from inside (parabola through the three
    points around the closest), within ``window``, or ``(nan, 0)`` when it
    has none."""
    points = sorted((p for p in result.branches[branch].points
                     if window[0] <= p.param <= window[1]), key=lambda p: p.param)
    xs, ys = [], []
    for p in points:
        real = [m.real for m in p.multipliers if abs(m.imag) <= REAL_TOL * abs(m) and m.real < 0]
        if real:
            xs.append(p.param)
            ys.append(-min(real))
    if not xs:
        return math.nan, 0.0
    i = int(np.argmax(ys))
    if 0 < i < len(xs) - 1 and xs[i - 1] < xs[i] < xs[i + 1]:
        coef = np.polyfit(xs[i - 1:i + 2], ys[i - 1:i + 2], 2)
        if coef[0] < 0:
            x = -coef[1] / (2 * coef[0])
            if xs[i - 1] <= x <= xs[i + 1]:
                return float(x), float(np.polyval(coef, x))
    return float(xs[i]), float(ys[i])


def _window(o: Params) -> tuple[float, float]:
    low = getattr(o, "window_low", None)
    high = getattr(o, "window_high", None)
    return (-math.inf if low is None else float(low), math.inf if high is None else float(high))


def _bifurcations(result: orbits.BifurcationDiagram, kind: str, branch: int | None = 0,
                  window: tuple[float, float] = (-math.inf, math.inf)) -> list[float]:
    return [float(b.param) for b in result.bifurcations if b.kind == kind
            and (branch is None or b.branch == branch) and window[0] <= b.param <= window[1]]


def measure_fold(ev: Point, target: Target) -> Measurement:
    """The fold of the continuation picked (highest, lowest or nearest)."""
    o: BranchOptions = target.measure
    result = _branch(ev, target, switch=False)
    folds = _bifurcations(result, "fold", window=_window(o))
    detail = {"folds": folds, "failures": [f.reason for f in result.failures]}
    if not folds:
        return Measurement(None, False, detail=detail, failure="no fold in the range")
    return Measurement(_pick(folds, o.pick, target.value), True, detail=detail)


def measure_period_doubling(ev: Point, target: Target) -> Measurement:
    """The period doubling of the continuation picked; where there is none,
    the parameter where a multiplier comes nearest -1 (where the period
    doublings are born), with ``gap = 1 - |mu|``."""
    o: BranchOptions = target.measure
    result = _branch(ev, target, switch=False)
    pds = _bifurcations(result, "period_doubling", window=_window(o))
    where, modulus = nearest_to_minus_one(result, window=_window(o))
    detail = {"period_doublings": pds, "nearest_minus_one": [where, modulus],
              "failures": [f.reason for f in result.failures]}
    if pds:
        return Measurement(_pick(pds, o.pick, target.value), True, detail=detail)
    if math.isnan(where):
        return Measurement(None, False, detail=detail, failure="no real negative multiplier")
    return Measurement(where, False, max(0.0, 1.0 - modulus), "multiplier", detail,
                       failure="no period doubling in the range")


def stable_period_two(result: orbits.BifurcationDiagram) -> list[tuple[float, float]]:
    """Parameter intervals over which a period-two branch of ``result`` is stable."""
    intervals = []
    for branch in result.branches:
        if branch.period_multiple < 2:
            continue
        pts = branch.points
        for a, b in itertools.pairwise(pts):
            if a.stable and b.stable:
                intervals.append((min(a.param, b.param), max(a.param, b.param)))
    intervals.sort()
    merged: list[list[float]] = []
    for lo, hi in intervals:
        if merged and lo <= merged[-1][1] + 1e-12:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return [(lo, hi) for lo, hi in merged]


def measure_period_doubled_branch(ev: Point, target: Target) -> Measurement:
    """Whether a stable period-two orbit exists at the published parameter:
    the value is the parameter of the stable period-two set nearest to it
    (itself when inside); with no period-two branch, where a multiplier
    comes nearest -1, with its gap."""
    result = _branch(ev, target, switch=True)
    intervals = stable_period_two(result)
    pds = _bifurcations(result, "period_doubling")
    where, modulus = nearest_to_minus_one(result)
    detail = {"stable_period_two": [list(iv) for iv in intervals], "period_doublings": pds,
              "nearest_minus_one": [where, modulus],
              "failures": [f.reason for f in result.failures]}
    at = target.value
    if intervals:
        nearest = min((min(max(at, lo), hi) for lo, hi in intervals), key=lambda x: abs(x - at))
        return Measurement(float(nearest), True, detail=detail)
    if pds:
        # period-two branches but none stable: stand in with the doubling nearest
        near = _pick(pds, "nearest", at)
        return Measurement(near, False, 1.0, "flag", detail, failure="no stable period-two orbit")
    if math.isnan(where):
        return Measurement(None, False, detail=detail, failure="no real negative multiplier")
    return Measurement(where, False, max(0.0, 1.0 - modulus), "multiplier", detail,
                       failure="no period doubling in the range")


def measure_threshold(ev: Point, target: Target) -> Measurement:
    """The extreme of the second parameter along the curve of the picked
    bifurcation: where it appears. Without the bifurcation at the start,
    the start value of the second parameter stands in (a period doubling
    with its multiplier gap)."""
    o: ThresholdOptions = target.measure
    result = _branch(ev, target, switch=False)
    found = _bifurcations(result, o.bifurcation)
    p2_start = orbits.ParameterSpace(target.scene, ev.overrides(target)).value(o.param2)
    detail: dict[str, Any] = {"start": found}
    if not found:
        if o.bifurcation == "period_doubling":
            where, modulus = nearest_to_minus_one(result)
            detail["nearest_minus_one"] = [where, modulus]
            if not math.isnan(where):
                return Measurement(p2_start, False, max(0.0, 1.0 - modulus),
                                   "multiplier", detail,
                                   failure="no period doubling at the start")
        return Measurement(None, False, detail=detail, failure=f"no {o.bifurcation} at the start")
    p1 = _pick(found, o.pick, target.value)
    bif = next(b for b in result.bifurcations if b.kind == o.bifurcation and b.param == p1)

    def compute():
        problem = result.branches[bif.branch].problem
        options = orbits.ContinuationOptions(max_points=o.max_points)
        return orbits.follow_curve(problem, bif, o.param2, o.to2, options)
    curve = ev.cached(cache_key(target, ev, "curve", o.param, o.start, o.end, o.settle, o.max_step,
                           o.bifurcation, p1, o.param2, o.to2, o.max_points), compute)
    values = [pt.param2 for pt in curve.points]
    if not values:
        return Measurement(None, False, detail={**detail, "stopped": curve.stopped},
                           failure=f"the curve did not start: {curve.stopped}")
    i = int(np.argmin(values) if o.extreme == "min" else np.argmax(values))
    turned = 0 < i < len(values) - 1
    detail.update({"curve_points": len(values), "stopped": curve.stopped,
                   "at": curve.points[i].param, "turned": turned})
    value = float(values[i])
    if not turned and curve.stopped.startswith(f"{o.param2} left the range"):
        # no turn between the start and to2: the bifurcation exists all the way
        return Measurement(value, True, detail=detail)
    if not turned:
        return Measurement(value, False, 1.0, "flag", detail,
                           failure=f"the curve stopped before it turned: {curve.stopped}")
    return Measurement(value, True, detail=detail)


def command_branch(target: Target, values: Mapping[str, float]) -> str:
    o = target.measure
    step = min(orbits.DS_START, o.max_step)
    text = (f"mcdea-sim orbits {target.scene} --param {o.param} --from {o.start:g} "
            f"--to {o.end:g} --step {step:g} --max-step {o.max_step:g}")
    if o.settle != 4.0:
        text += f" --settle {o.settle:g}"
    if target.kind in ("fold", "period_doubling", "threshold"):
        text += " --no-switch"
    if target.kind == "threshold":
        text += f" --follow {o.bifurcation} --param2 {o.param2} --to2 {o.to2:g}"
    return text + set_args({**target.overrides, **values})
