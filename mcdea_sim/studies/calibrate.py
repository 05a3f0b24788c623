"""Calibration (``mcdea-sim calibrate``, :mod:`mcdea_sim.commands.calibrate`):
measure a device against published targets, or fit its open parameters to them.

A target file (:mod:`mcdea_sim.studies.targets`; the paper's is ``paper``) lists
published numbers of several kinds and the parameters a calibration may
move, with their physical bounds. Without ``--fit`` the command measures
every target at the scenes' values (``--set`` moves them) and prints each
residual. With ``--fit`` it fits the parameters:

1. every starting point of the file is evaluated (all targets at that
   point), in parallel worker processes;
2. from the best ``--refine`` of them, scipy's bounded ``least_squares``
   (trust region reflective) in the logarithms of the parameters, on the
   residuals ``(ours - published) / tolerance`` and the existence
   residuals of :func:`mcdea_sim.studies.targets.residuals`; each evaluation
   computes the trial point and one point per parameter moved by
   :data:`LOG_STEP` (the forward-difference Jacobian) as parallel tasks;
3. at the best optimum: standard errors and correlations from the
   Jacobian with each tolerance taken as one standard deviation of its
   target (``cov = (J^T J)^-1`` in log parameters), the share of each
   parameter's information that each target gives, and the trade-off
   between targets: for each target, how much the others would gain if it
   were left out (a linearised refit without it).

Every evaluated point is appended to ``--cache`` (JSON lines, keyed by the
parameter values and a fingerprint of the target file, the scenes and the
code), so a run that stops loses only the points in flight and the same
command again computes only what is missing.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import math
import multiprocessing
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenes, status
from ..params import ConfigError
from . import defaults, targets

#: step of the forward-difference Jacobian in the logarithm of a parameter
#: (1 %): large against the measurements' noise (a sweep peak moves smoothly
#: only on scales of 1e-3 of its frequency), small against their curvature
LOG_STEP = 0.01
#: evaluations (calls with a new point) allowed per refined start
MAX_EVALUATIONS = defaults.CALIBRATE_MAX_EVALUATIONS
#: starts refined by least squares after the screening
REFINE = defaults.CALIBRATE_REFINE
#: worker processes (0: this process)
DEFAULT_WORKERS = defaults.CALIBRATE_WORKERS
#: a fitted value within this (in the logarithm) of a bound is at the bound
AT_BOUND = 1e-3
#: modules and subpackages no measurement runs (not in the cache's
#: fingerprint: the residuals and the report are computed afresh)
UNRELATED_CODE = ("studies/calibrate.py", "cli.py", "commands", "studies/campaign",
                  "studies/fit", "viz", "recording", "pacing.py", "interface.py")


# ---- one point -------------------------------------------------------------------------
_LOADED: dict[str, targets.TargetFile] = {}


def _json_safe(value: Any) -> Any:
    """Plain JSON types (numpy scalars and arrays to floats and lists)."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    return value


def evaluate_point(path: str, names: Sequence[str], values: Mapping[str, Any]) -> dict:
    """Measure the targets ``names`` of the file at ``path`` with ``values``
    set on every target's scene: target name -> measurement as a dict
    (what a worker process returns)."""
    tfile = _LOADED.get(path)
    if tfile is None:
        tfile = _LOADED[path] = targets.load(path)
    ev = targets.Evaluation(values)
    return {name: _json_safe(ev.measure(tfile.target(name)).as_dict()) for name in names}


def fingerprint(tfile: targets.TargetFile) -> str:
    """Hash of what a measurement depends on: the target file, the scenes it
    names and the package's code."""
    digest = hashlib.sha256()
    digest.update(tfile.path.read_bytes())
    digest.update(",".join(t.name for t in tfile.targets).encode())
    for name in sorted({t.scene for t in tfile.targets}):
        digest.update(scenes.resolve(name).read_bytes())
    package = Path(__file__).resolve().parents[1]
    for source in sorted(package.rglob("*.py")):
        name = source.relative_to(package).as_posix()
        if name in UNRELATED_CODE or any(name.startswith(part + "/") for part in UNRELATED_CODE):
            continue
        digest.update(name.encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


def _point_key(values: Mapping[str, Any]) -> str:
    return json.dumps({k: repr(v) for k, v in sorted(values.items())})


class Evaluator:
    """Evaluates parameter points, in worker processes (``workers > 0``) or
    in this one, and keeps every result in memory and in ``cache`` (JSON
    lines).

    Parameters
    ----------
    tfile:
        The target file.
    fixed:
        Scene values set at every point (``--set``).
    workers:
        Worker processes (0: evaluate here).
    cache:
        JSON-lines file of evaluated points (read first, appended to).
    """

    def __init__(self, tfile: targets.TargetFile, fixed: Mapping[str, Any] | None = None,
                 workers: int = DEFAULT_WORKERS, cache: str | Path | None = None) -> None:
        self.tfile = tfile
        self.fixed = dict(fixed or {})
        self.names = [t.name for t in tfile.targets]
        self.workers = workers
        self.cache_path = Path(cache) if cache else None
        self.fingerprint = fingerprint(tfile)
        self.known: dict[str, dict[str, targets.Measurement]] = {}
        self.computed = 0
        self.reused = 0
        self._lock = threading.Lock()
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self.closed = False
        if self.cache_path is not None and self.cache_path.exists():
            self._read_cache()

    def _read_cache(self) -> None:
        assert self.cache_path is not None
        with open(self.cache_path, encoding="utf-8") as f:
            for line in f:
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue        # a line cut short when a run stopped
                if entry.get("fingerprint") != self.fingerprint:
                    continue
                found = {n: targets.Measurement.from_dict(m)
                         for n, m in entry.get("measurements", {}).items()}
                if set(self.names) <= set(found):
                    self.known[entry["key"]] = found

    def _store(self, key: str, values: Mapping[str, Any], found: dict) -> None:
        with self._lock:
            self.known[key] = {n: targets.Measurement.from_dict(m) for n, m in found.items()}
            self.computed += 1
            if self.cache_path is not None:
                line = json.dumps({"fingerprint": self.fingerprint, "key": key,
                                   "values": _json_safe(values), "measurements": found})
                with open(self.cache_path, "a", encoding="utf-8") as f:
                    f.write(line + "\n")

    def _executor(self) -> concurrent.futures.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"))
        return self._pool

    def evaluate(self, points: Sequence[Mapping[str, float]]
                 ) -> list[dict[str, targets.Measurement]]:
        """Every target at every point (parameter key -> value)."""
        if self.closed:
            raise RuntimeError("the evaluator was closed (interrupted)")
        full = [{**self.fixed, **{k: float(v) for k, v in p.items()}} for p in points]
        keys = [_point_key(p) for p in full]
        missing = {}
        for key, values in zip(keys, full):
            if key in self.known:
                self.reused += 1
            else:
                missing.setdefault(key, values)
        if missing and self.workers > 0:
            pool = self._executor()
            futures = {pool.submit(evaluate_point, str(self.tfile.path), self.names, values): key
                       for key, values in missing.items()}
            for future in concurrent.futures.as_completed(futures):
                key = futures[future]
                self._store(key, missing[key], future.result())
        else:
            for key, values in missing.items():
                self._store(key, values, evaluate_point(str(self.tfile.path), self.names, values))
        return [self.known[k] for k in keys]

    def close(self, wait: bool = True) -> None:
        """Stop the workers (``wait=False``: do not wait for the points in flight)."""
        self.closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None


# ---- residuals ----------------------------------------------------------------------
def residual_vector(tfile: targets.TargetFile, found: Mapping[str, targets.Measurement]
                    ) -> np.ndarray:
    """Two residuals per target (value, existence), in tolerances, weighted."""
    out = []
    for t in tfile.targets:
        out.extend(targets.residuals(t, found[t.name]))
    return np.array(out)


def target_rows(tfile: targets.TargetFile, found: Mapping[str, targets.Measurement],
                values: Mapping[str, Any]) -> list[dict]:
    """One row per target: published, ours, residuals, met, the command."""
    rows = []
    for t in tfile.targets:
        m = found[t.name]
        r_value, r_exist = targets.residuals(t, m)
        rows.append({"name": t.name, "kind": t.kind, "source": t.source, "published": t.value,
                     "tolerance": t.tolerance, "weight": t.weight, "measured": t.measured,
                     "ours": m.value,
                     "exists": m.exists, "gap": m.gap, "residual": r_value,
                     "existence_residual": r_exist, "met": targets.met(t, m),
                     "failure": m.failure,
                     "command": targets.KINDS[t.kind].command(t, values),
                     "detail": _json_safe({k: v for k, v in m.detail.items() if k != "peaks"})})
    return rows


# ---- the fit ----------------------------------------------------------------------
@dataclasses.dataclass
class StartResult:
    start: dict[str, float]
    cost_start: float
    values: dict[str, float] | None = None
    cost: float | None = None
    evaluations: int = 0
    status: int = 0
    message: str = "not refined"


@dataclasses.dataclass
class CalibrationResult:
    keys: list[str]
    lower: np.ndarray
    upper: np.ndarray
    starts: list[StartResult]
    best: dict[str, float]
    found: dict[str, targets.Measurement]
    jacobian: np.ndarray               # d residuals / d log(parameter) at the best point
    residuals: np.ndarray
    converged: bool
    message: str
    evaluations: int
    wall_s: float
    analysis: dict = dataclasses.field(default_factory=dict)


class _LogProblem:
    """Residuals and their forward-difference Jacobian in ``x = ln(theta)``,
    both from one parallel evaluation of ``p + 1`` points per new ``x``."""

    def __init__(self, tfile, keys, evaluator: Evaluator, lower, upper):
        self.tfile = tfile
        self.keys = list(keys)
        self.evaluator = evaluator
        self.lo = np.log(lower)
        self.hi = np.log(upper)
        self.evaluations = 0
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def values(self, x) -> dict[str, float]:
        return {k: float(math.exp(v)) for k, v in zip(self.keys, x)}

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        points, steps = [x], []
        for i in range(len(x)):
            h = LOG_STEP if x[i] + LOG_STEP <= self.hi[i] else -LOG_STEP
            moved = x.copy()
            moved[i] += h
            points.append(moved)
            steps.append(h)
        found = self.evaluator.evaluate([self.values(p) for p in points])
        self.evaluations += 1
        r = [residual_vector(self.tfile, f) for f in found]
        jac = np.column_stack([(ri - r[0]) / h for ri, h in zip(r[1:], steps)])
        self._cache = (x.copy(), r[0], jac)
        return r[0], jac

    def fun(self, x):
        return self.evaluate(x)[0]

    def jac(self, x):
        return self.evaluate(x)[1]


def start_points(tfile: targets.TargetFile, keys: Sequence[str], lower, upper,
                 count: int | None, fixed: Mapping[str, Any],
                 given: Sequence[Mapping[str, float]] | None = None) -> list[dict[str, float]]:
    """The starting points ``given``, or the file's (the first ``count``),
    each completed with the first target scene's values; the scene's values
    alone when there are none."""
    from .fit import parameter_value
    scene = scenes.load(tfile.targets[0].scene, {**tfile.targets[0].overrides, **fixed})
    defaults = {k: parameter_value(scene, k) for k in keys}
    starts = [dict(s) for s in (given or tfile.starts)] or [{}]
    out = []
    for i, start in enumerate(starts[:count] if count else starts):
        point = {k: float(start.get(k, defaults[k])) for k in keys}
        for k, lo, hi in zip(keys, lower, upper):
            if not lo <= point[k] <= hi:
                raise ConfigError(f"starts[{i}]: {k} = {point[k]:g} is outside the bounds "
                                  f"{lo:g}:{hi:g} of parameters.{k}")
        out.append(point)
    return out


def fit(tfile: targets.TargetFile, keys: Sequence[str], evaluator: Evaluator,
        starts: int | None = None, refine: int = REFINE,
        max_evaluations: int = MAX_EVALUATIONS,
        progress: Callable[[str], None] | None = None,
        given: Sequence[Mapping[str, float]] | None = None) -> CalibrationResult:
    """Fit ``keys`` (parameters of the file) to its targets (module
    docstring), from the starting points ``given`` or the file's."""
    from scipy.optimize import least_squares
    t_start = time.monotonic()
    by_key = {p.key: p for p in tfile.parameters}
    lower = np.array([by_key[k].low for k in keys])
    upper = np.array([by_key[k].high for k in keys])
    points = start_points(tfile, keys, lower, upper, starts, evaluator.fixed, given)
    say = progress or (lambda text: None)
    say(f"screening {len(points)} starting points")
    screened = evaluator.evaluate(points)
    results = []
    for point, found in zip(points, screened):
        r = residual_vector(tfile, found)
        results.append(StartResult(point, float(r @ r)))
        say("  start " + _values_text(point) + f": sum of squares {float(r @ r):.4g}")
    order = sorted(range(len(results)), key=lambda i: results[i].cost_start)[:max(refine, 1)]

    def refine_one(i: int):
        problem = _LogProblem(tfile, keys, evaluator, lower, upper)
        x0 = np.log([points[i][k] for k in keys])
        try:
            res = least_squares(problem.fun, x0, jac=problem.jac, bounds=(problem.lo, problem.hi),
                                method="trf", x_scale=1.0, max_nfev=max_evaluations)
        except ValueError as exc:
            results[i].message = f"the fit could not run: {exc}"
            return None
        results[i].values = problem.values(res.x)
        results[i].cost = float(res.fun @ res.fun)
        results[i].evaluations = problem.evaluations
        results[i].status = int(res.status)
        results[i].message = str(res.message)
        say(f"  from start {i}: " + _values_text(results[i].values)
            + f", sum of squares {results[i].cost:.4g} ({problem.evaluations} evaluations; "
            f"{res.message})")
        return res.x

    threads = concurrent.futures.ThreadPoolExecutor(max_workers=len(order))
    try:
        optima = dict(zip(order, threads.map(refine_one, order)))
    finally:
        # interrupted: the refining threads stop at their next evaluation
        threads.shutdown(wait=False, cancel_futures=True)
    candidates = [i for i in order if optima[i] is not None]
    if not candidates:
        raise ConfigError("the fit could not run from any start: "
                          + "; ".join(results[i].message for i in order))
    best_i = min(candidates, key=lambda i: results[i].cost)
    problem = _LogProblem(tfile, keys, evaluator, lower, upper)
    r, jac = problem.evaluate(optima[best_i])
    best = problem.values(optima[best_i])
    found = evaluator.evaluate([best])[0]
    result = CalibrationResult(list(keys), lower, upper, results, best, found, jac, r,
                               results[best_i].status > 0, results[best_i].message,
                               sum(s.evaluations for s in results) + 1,
                               time.monotonic() - t_start)
    result.analysis = analyse(tfile, keys, best, r, jac, np.log(lower), np.log(upper))
    return result


def _values_text(values: Mapping[str, float]) -> str:
    return ", ".join(f"{k} = {v:.5g}" for k, v in values.items())


def analyse(tfile: targets.TargetFile, keys: Sequence[str], best: Mapping[str, float],
            r: np.ndarray, jac: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict:
    """Uncertainties, correlations, information shares and trade-offs at the optimum.

    ``r`` and ``jac``: residuals (two per target, in tolerances) and their
    derivatives in the logarithms of the parameters."""
    from scipy.optimize import lsq_linear
    p = len(keys)
    names = [t.name for t in tfile.targets]
    x = np.log([best[k] for k in keys])
    fisher = jac.T @ jac
    try:
        cov = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        cov = np.full((p, p), np.inf)
    rel = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(rel, rel)
    chi2 = float(r @ r)
    used = int(np.sum(np.any(jac != 0.0, axis=1) | (r != 0.0)))
    dof = max(used - p, 1)
    # information share: rows of each target, per parameter column
    share = {}
    column_total = np.sum(jac ** 2, axis=0)
    for j, key in enumerate(keys):
        share[key] = {name: float(np.sum(jac[2 * i:2 * i + 2, j] ** 2) / column_total[j])
                      if column_total[j] > 0 else 0.0 for i, name in enumerate(names)}
    # trade-off: each target left out, the others refitted (linearised, within bounds)
    tradeoff = []
    for i, name in enumerate(names):
        keep = np.ones(len(r), dtype=bool)
        keep[2 * i:2 * i + 2] = False
        dx = lsq_linear(jac[keep], -r[keep], bounds=(lo - x - 1e-12, hi - x + 1e-12)).x
        r_new = r + jac @ dx
        others_now = float(r[keep] @ r[keep])
        others_then = float(r_new[keep] @ r_new[keep])
        gains = []
        for k, other in enumerate(names):
            if k == i:
                continue
            before = float(np.hypot(*r[2 * k:2 * k + 2]))
            after = float(np.hypot(*r_new[2 * k:2 * k + 2]))
            if before - after > 0.05:
                gains.append({"target": other, "residual_now": before,
                              "residual_without": after})
        gains.sort(key=lambda g: g["residual_without"] - g["residual_now"])
        tradeoff.append({"target": name, "others_sum_of_squares_now": others_now,
                         "others_sum_of_squares_without": others_then,
                         "own_residual_without": float(np.hypot(*r_new[2 * i:2 * i + 2])),
                         "parameters_without": {k: float(math.exp(v))
                                                for k, v in zip(keys, x + dx)},
                         "others_gain": gains})
    scale = math.sqrt(max(chi2 / dof, 1.0))
    return {"chi2": chi2, "dof": dof,
            "stderr": {k: float(best[k] * s) for k, s in zip(keys, rel)},
            "relative_stderr": {k: float(s) for k, s in zip(keys, rel)},
            "stderr_scaled": {k: float(best[k] * s * scale) for k, s in zip(keys, rel)},
            "correlation": [[float(c) for c in row] for row in corr],
            "information_share": share, "tradeoff": tradeoff}


# ---- report --------------------------------------------------------------------------
def _fmt(value: float | None, unit_hint: float) -> str:
    if value is None:
        return "-"
    if abs(unit_hint) < 10:
        return f"{value:.3f}"
    return f"{value:.2f}"


def table_text(rows: Sequence[dict]) -> str:
    lines = [f"{'target':20s} {'published':>9s} {'tol':>6s} {'ours':>9s} {'residual':>9s}  met"]
    for row in rows:
        ours = _fmt(row["ours"], row["published"])
        flag = "yes" if row["met"] else "no"
        if row.get("weight", 1.0) == 0.0:
            flag += " (not fitted)"
        note = "" if row["exists"] else f"  ({row['failure']}"
        if not row["exists"] and row["gap"]:
            note += f", gap {row['gap']:.3g}"
        note += ")" if note else ""
        lines.append(f"{row['name']:20s} {_fmt(row['published'], row['published']):>9s} "
                     f"{row['tolerance']:6.3g} {ours:>9s} {row['residual']:+9.2f}  {flag:3s}{note}")
    met = sum(r["met"] for r in rows)
    chi2 = sum(r["residual"] ** 2 + r["existence_residual"] ** 2 for r in rows)
    lines.append(f"{met} of {len(rows)} targets met; sum of squared residuals {chi2:.4g}")
    return "\n".join(lines)


def fit_text(result: CalibrationResult, rows: Sequence[dict]) -> str:
    a = result.analysis
    lines = ["starting points:"]
    for i, s in enumerate(result.starts):
        line = f"  {i}: {_values_text(s.start)}: sum of squares {s.cost_start:.4g}"
        if s.values is not None:
            line += f" -> {_values_text(s.values)}: {s.cost:.4g} ({s.evaluations} evaluations)"
        lines.append(line)
    lines.append(f"best ({'converged' if result.converged else 'NOT converged'}: "
                 f"{result.message}; {result.evaluations} evaluations, {result.wall_s:.0f} s):")
    lines.append(f"{'parameter':24s} {'fitted':>12s} {'std error':>10s} {'scaled':>10s} "
                 f"{'bounds':>22s}")
    for k, lo, hi in zip(result.keys, result.lower, result.upper):
        at_bound = " (at a bound)" if min(abs(math.log(result.best[k] / lo)),
                                          abs(math.log(result.best[k] / hi))) < AT_BOUND else ""
        lines.append(f"{k:24s} {result.best[k]:12.5g} {a['stderr'][k]:10.3g} "
                     f"{a['stderr_scaled'][k]:10.3g} {lo:10.4g}:{hi:<10.4g}{at_bound}")
    if len(result.keys) > 1:
        lines.append("correlation: " + "; ".join(
            f"{result.keys[i]} / {result.keys[j]} {a['correlation'][i][j]:+.2f}"
            for i in range(len(result.keys)) for j in range(i + 1, len(result.keys))))
    lines.append(f"chi2 {a['chi2']:.4g} on {a['dof']} degrees of freedom (std errors: each "
                 "tolerance one standard deviation; scaled: times sqrt(chi2/dof) when above 1)")
    lines.append("information share (which targets determine each parameter):")
    for k, share in a["information_share"].items():
        top = sorted(share.items(), key=lambda kv: -kv[1])[:4]
        lines.append(f"  {k}: " + ", ".join(f"{n} {100 * v:.0f} %" for n, v in top if v > 0.005))
    lines.append("trade-off (linearised): leaving a target out, the others' sum of squares")
    for t in sorted(a["tradeoff"], key=lambda t: t["others_sum_of_squares_without"]
                    - t["others_sum_of_squares_now"]):
        gain = t["others_sum_of_squares_now"] - t["others_sum_of_squares_without"]
        if gain < 0.1:
            continue
        who = ", ".join(f"{g['target']} {g['residual_now']:.2f} -> {g['residual_without']:.2f}"
                        for g in t["others_gain"][:3])
        lines.append(f"  without {t['target']}: {t['others_sum_of_squares_now']:.3g} -> "
                     f"{t['others_sum_of_squares_without']:.3g} ({who})")
    lines.append(table_text(rows))
    return "\n".join(lines)


def rows_status(rows: list[dict], found: status.Status | None = None) -> status.Status:
    """``found`` (default: none) and a problem for each target whose
    measurement could not run: a table with such a row is not a result."""
    found = found or status.Status("calibrate")
    for row in rows:
        if row.get("failure"):
            found.add("not_measured", f"target {row['name']} could not be measured: "
                      f"{row['failure']}")
    return found


def fit_status(result: CalibrationResult) -> status.Status:
    """The problems of a calibration fit: not converged, a parameter at a bound."""
    found = status.Status("calibrate")
    if not result.converged:
        found.add("not_converged", f"the fit did not converge: {result.message} (raise "
                  "--max-evaluations, or start from the best point with --start)")
    for key, lo, hi in zip(result.keys, result.lower, result.upper):
        value = result.best[key]
        if min(abs(math.log(value / lo)), abs(math.log(value / hi))) < AT_BOUND:
            side = "lower" if abs(math.log(value / lo)) < AT_BOUND else "upper"
            found.add("at_bound", f"{key} ended at its {side} bound {lo if side == 'lower' else hi:g}: "
                      "the best value may lie beyond the physical bounds (--bounds to see)")
    return found


__all__ = ["CalibrationResult", "Evaluator", "analyse", "evaluate_point", "fit", "fit_status",
           "residual_vector", "rows_status", "target_rows"]
