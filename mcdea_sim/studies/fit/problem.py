"""The least-squares problem of a fit: residuals and their forward-difference
Jacobian from one call per trial point (the point and one lane per
parameter), solved by scipy's bounded ``least_squares``, with the standard
errors and what the fit found wrong with itself."""

from __future__ import annotations

import math

import numpy as np

from .result import FitError, FitResult

#: evaluations (ensemble calls) allowed before the fit counts as not converged
MAX_EVALUATIONS = 40
#: a fitted parameter this close to a bound (relative to the bounds' span) is at it
AT_BOUND = 1e-6


class LeastSquaresProblem:
    """Residuals and their Jacobian in scaled parameters ``x = theta / theta_start``,
    computed together by one ensemble call per new ``x``."""

    def __init__(self, keys, start, residuals_of_lanes, step):
        self.keys = list(keys)
        self.start = np.asarray(start, dtype=float)
        self.residuals_of_lanes = residuals_of_lanes
        self.step = step
        self.runs = 0
        self.evaluations = 0
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def theta(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float) * self.start

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        # each lane moves one parameter up; at an upper bound it moves down
        points = [x]
        steps = []
        for i in range(len(x)):
            h = self.step * max(1.0, abs(x[i]))
            if x[i] + h > self.upper[i]:
                h = -h
            moved = x.copy()
            moved[i] += h
            points.append(moved)
            steps.append(h)
        values = self.residuals_of_lanes([self.theta(p) for p in points])
        self.runs += len(points)
        self.evaluations += 1
        base = values[0]
        jac = np.column_stack([(v - base) / h for v, h in zip(values[1:], steps)])
        self._cache = (x.copy(), base, jac)
        return base, jac

    def fun(self, x):
        return self.evaluate(x)[0]

    def jac(self, x):
        return self.evaluate(x)[1]

    def solve(self, lower, upper, max_evaluations=MAX_EVALUATIONS) -> FitResult:
        from scipy.optimize import least_squares
        lo, hi = np.asarray(lower) / self.start, np.asarray(upper) / self.start
        self.upper = np.maximum(lo, hi)
        x0 = np.ones(len(self.keys))
        r0 = self.fun(x0)
        try:
            res = least_squares(self.fun, x0, jac=self.jac, bounds=(np.minimum(lo, hi),
                                                                     np.maximum(lo, hi)),
                                method="trf", x_scale=1.0, max_nfev=max_evaluations)
        except ValueError as exc:
            raise FitError(f"the fit could not run: {exc}") from exc
        if res.status < 0:
            raise FitError(f"the fit could not run: {res.message}")
        r, jac = self.evaluate(res.x)
        self.final_residual = r
        fitted = self.theta(res.x)
        m, p = len(r), len(self.keys)
        dof = max(m - p, 1)
        s2 = float(r @ r) / dof
        jac_phys = jac / self.start       # per physical unit
        try:
            cov = s2 * np.linalg.inv(jac_phys.T @ jac_phys)
        except np.linalg.LinAlgError:
            cov = np.full((p, p), np.inf)
        stderr = np.sqrt(np.abs(np.diag(cov)))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(stderr, stderr)
        lower, upper = np.minimum(lo, hi) * self.start, np.maximum(lo, hi) * self.start
        at_bound = [k for k, f, a, b, active in zip(self.keys, fitted, lower, upper, res.active_mask)
                    if active != 0 or min(f - a, b - f) <= AT_BOUND * abs(b - a)]
        result = FitResult(self.keys, self.start.copy(), fitted, stderr, corr,
                           float(np.sqrt(np.mean(r0 ** 2))), float(np.sqrt(np.mean(r ** 2))),
                           m, self.runs, self.evaluations, str(res.message),
                           converged=res.status > 0, at_bound=at_bound, lower=lower, upper=upper)
        if not result.converged:
            result.problems.append(("not_converged", (
                f"the fit did not converge: {res.message} after {self.evaluations} evaluations "
                f"({self.runs} runs); narrow --bounds, shorten --window or start closer with --set")))
        for k in at_bound:
            i = self.keys.index(k)
            side = "lower" if fitted[i] - lower[i] <= upper[i] - fitted[i] else "upper"
            result.problems.append(("at_bound", (
                f"{k} ended at its {side} bound {fitted[i]:.6g} (bounds {lower[i]:.6g}:"
                f"{upper[i]:.6g}): the best value may lie outside; widen --bounds {k}=LO:HI")))
        for k, e in zip(self.keys, stderr):
            if not math.isfinite(e):
                result.problems.append(("stderr_not_finite", (
                    f"{k}: the standard error is not finite: the data do not determine it "
                    "(fit fewer parameters or data that excite it)")))
        return result
