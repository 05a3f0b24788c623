"""Bifurcation curves in two parameters: a fold or a period doubling
followed by the continuation engine on the minimally augmented system
(the periodic orbit plus a bordered test function that is zero where the
monodromy has the multiplier ``+1`` or ``-1``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from ...params import ConfigError
from .bifurcations import Bifurcation
from .continuation import (
    Branch,
    ContinuationOptions,
    Step,
    StepControl,
    follow,
    solve,
    tangent_of,
)
from .period_map import monodromy_of
from .shooting import (
    NEWTON_MAX_ITER,
    NEWTON_STEP_TOL,
    OrbitPoint,
    ShootingProblem,
    orbit_point,
)
from .space import OrbitFailure

#: central-difference step (scaled) of the Jacobian of a bifurcation curve's
#: system: larger than FD_STATE, because that system holds the monodromy,
#: itself a difference quotient
FD_CURVE = 1e-4
#: bifurcation kind -> the multiplier that sits on the unit circle
CURVE_MULTIPLIER = {"fold": 1.0, "period_doubling": -1.0}
#: a curve's step grows after a corrector that needed at most this many
#: iterations and shrinks after one that needed more than the second (its
#: corrector is Newton: fewer iterations than a branch's chord corrector)
CURVE_FAST_CONVERGENCE = 3
CURVE_SLOW_CONVERGENCE = 5


@dataclasses.dataclass
class Curve(Branch):
    """A bifurcation of ``kind`` followed in the two parameters ``params``:
    a branch whose points carry the second parameter (``param2``);
    ``start`` names the bifurcation it was started from."""
    kind: str = ""
    params: tuple[str, str] = ("", "")
    start: dict | None = None

    @property
    def param2_min(self) -> float:
        return min((p.param2 for p in self.points), default=math.nan)

    @property
    def param2_max(self) -> float:
        return max((p.param2 for p in self.points), default=math.nan)

    def as_dict(self) -> dict:
        out = {"kind": self.kind, "params": list(self.params),
               "points": [{"param": p.param, "param2": p.param2,
                           "amplitude_m": list(p.amplitude_m),
                           "multipliers": [[float(m.real), float(m.imag)] for m in p.multipliers]}
                          for p in self.points],
               "stopped": self.stopped}
        if self.points:
            out["param2_min"] = self.param2_min
            out["param2_max"] = self.param2_max
        if self.start is not None:
            out["start"] = self.start
        return out


@dataclasses.dataclass
class BifurcationCurveSystem:
    """Periodic orbit plus the condition that ``M - sigma I`` is singular
    (``sigma = 1``: fold, ``-1``: period doubling), in two parameters, by a
    bordered test function (minimally augmented system)."""
    problem: ShootingProblem
    key2: str
    p2_scale: float
    sigma: float
    b: np.ndarray = None
    c: np.ndarray = None

    def split(self, z):
        """``(scaled states, p1, p2)`` of the scaled unknowns ``z``."""
        n = len(z) - 2
        return z[:n], z[n] * self.problem.p_scale, z[n + 1] * self.p2_scale

    def evaluate(self, z: np.ndarray):
        """``(G, scaled monodromy, mats, setup)`` at ``z = (x, p1, p2)`` scaled."""
        X, p1, p2 = self.split(z)
        R, _J, mats, setup = self.problem.residual(X, p1, True, {self.key2: p2})
        scale = self.problem.x_scale(setup.model)
        M = monodromy_of(mats) * scale[None, :] / scale[:, None]
        A = M - self.sigma * np.eye(len(X))
        if self.b is None:
            self.border(A)
        n = len(X)
        B = np.zeros((n + 1, n + 1))
        B[:n, :n] = A
        B[:n, n] = self.b
        B[n, :n] = self.c
        rhs = np.zeros(n + 1)
        rhs[n] = 1.0
        g = solve(B, rhs)[n]
        return np.append(R, g), M, mats, setup

    def border(self, A: np.ndarray) -> None:
        """Border vectors: the left and right singular vectors of the smallest
        singular value of ``A`` (updated along the curve)."""
        U, _, Vt = np.linalg.svd(A)
        self.b, self.c = U[:, -1], Vt[-1]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        cols = []
        for j in range(len(z)):
            up, down = z.copy(), z.copy()
            up[j] += FD_CURVE
            down[j] -= FD_CURVE
            cols.append((self.evaluate(up)[0] - self.evaluate(down)[0]) / (2 * FD_CURVE))
        return np.column_stack(cols)

    def correct(self, z_pred: np.ndarray, tangent: np.ndarray):
        """Newton on ``[G(z); tangent . (z - z_pred)] = 0``: ``(z, extended
        Jacobian, iterations, (scaled monodromy, setup))``."""
        z = z_pred.copy()
        for it in range(NEWTON_MAX_ITER):
            G, _M, _mats, _setup = self.evaluate(z)
            D = self.jacobian(z)
            A = np.vstack([D, tangent])
            dz = solve(A, -np.append(G, tangent @ (z - z_pred)))
            z = z + dz
            if np.max(np.abs(dz)) < 1e3 * NEWTON_STEP_TOL:
                G, M, _mats, setup = self.evaluate(z)
                return z, np.vstack([self.jacobian(z), tangent]), it + 1, (M, setup)
        raise OrbitFailure("bifurcation-curve corrector did not converge",
                           z[-1] * self.p2_scale)


class CurveContinuation:
    """The continuation of a :class:`BifurcationCurveSystem`, recorded in
    ``curve``: the border vectors follow the curve; it stops where the
    second parameter leaves ``[lo, hi]``."""
    step_control = StepControl(CURVE_FAST_CONVERGENCE, CURVE_SLOW_CONVERGENCE)
    max_correction = None

    def __init__(self, system: BifurcationCurveSystem, curve: Curve, scale0: np.ndarray,
                 lo: float, hi: float, progress: Callable[[str], None] | None) -> None:
        self.system, self.curve, self.scale0 = system, curve, scale0
        self.lo, self.hi, self.progress = lo, hi, progress

    def param(self, z: np.ndarray) -> float:
        return z[-2] * self.system.problem.p_scale

    def correct(self, z_pred, tangent):
        return self.system.correct(z_pred, tangent)

    def point(self, z, tangent, extra) -> OrbitPoint:
        """The orbit at ``z`` with its multipliers (the tangent is kept by
        the curve, not the point: it has two parameter components)."""
        M, setup = extra
        X, p1, p2 = self.system.split(z)
        scale0 = self.scale0
        point = orbit_point(self.system.problem, X, p1,
                            [M * scale0[:, None] / scale0[None, :]], setup)
        point.param2 = p2
        return point

    def failed(self, exc: OrbitFailure, z) -> str:
        return (f"failed: {exc.reason} near {self.system.key2} = "
                f"{z[-1] * self.system.p2_scale:.6g}")

    def accept(self, step: Step, z, tangent, ds: float):
        system, curve = self.system, self.curve
        M = step.extra[0]
        system.border(M - system.sigma * np.eye(len(M)))
        curve.points.append(step.point)
        if self.progress and len(curve.points) % 10 == 0:
            last = curve.points[-1]
            self.progress(f"{curve.kind} curve: {curve.params[0]} = {last.param:.6g}, "
                          f"{curve.params[1]} = {last.param2:.6g}")
        p2 = step.point.param2
        margin = 1e-9 * system.p2_scale
        if not self.lo - margin <= p2 <= self.hi + margin:
            return step.z, step.tangent, f"{system.key2} left the range at {p2:.6g}"
        return step.z, step.tangent, ""


def follow_curve(problem: ShootingProblem, bif: Bifurcation, key2: str, to2: float,
                 options: ContinuationOptions,
                 progress: Callable[[str], None] | None = None) -> Curve:
    """Follow the fold or period doubling ``bif`` in ``(problem.key, key2)``
    towards ``key2 = to2`` by pseudo-arclength continuation of the
    minimally augmented system; stops when ``key2`` leaves the interval
    between its start and ``to2``, after ``options.max_points`` points, or
    at a failure (kept)."""
    if bif.kind not in CURVE_MULTIPLIER:
        raise ConfigError(f"--follow {bif.kind}: allowed are {', '.join(CURVE_MULTIPLIER)}")
    space = problem.space
    p2_0 = float(problem.fixed.get(key2, space.value(key2)))
    if to2 == p2_0:
        raise ConfigError(f"--to2 = {to2!r}: equals the start value of {key2}")
    single = dataclasses.replace(problem, segments=1, fixed={**problem.fixed})
    single.fixed.pop(key2, None)
    system = BifurcationCurveSystem(single, key2, abs(to2 - p2_0), CURVE_MULTIPLIER[bif.kind])
    n = len(bif.state)
    scale0 = single.x_scale(single.setup(bif.param, {key2: p2_0}).model)
    z = np.concatenate([bif.state / scale0, [bif.param / single.p_scale, p2_0 / system.p2_scale]])
    curve = Curve(0, single.multiple, [], origin=f"{bif.kind} at {bif.param:.6g}", problem=single,
                  kind=bif.kind, params=(problem.key, key2))
    engine = CurveContinuation(system, curve, scale0, min(p2_0, to2), max(p2_0, to2), progress)
    try:
        # first refine the start on the curve at the fixed second parameter
        guess = np.zeros(len(z))
        guess[-1] = 1.0
        z, A, _iterations, extra = system.correct(z, guess)
        system.border(extra[0] - system.sigma * np.eye(n))
        guess = np.zeros(len(z))
        guess[-1] = 1.0 if to2 > p2_0 else -1.0
        tangent = tangent_of(A, guess)
    except OrbitFailure as exc:
        curve.stopped = f"failed at the start: {exc.reason}"
        return curve
    curve.points.append(engine.point(z, tangent, extra))
    follow(engine, curve, z, tangent, options)
    return curve
