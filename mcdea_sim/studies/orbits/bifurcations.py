"""Bifurcations of periodic orbits: the test functions whose sign change
between two points of a branch marks a fold, a period doubling or a
Neimark-Sacker point, and the location of the point between them."""

from __future__ import annotations

import dataclasses

import numpy as np

from . import shooting
from .continuation import tangent_of
from .shooting import OrbitPoint, ShootingProblem, orbit_point
from .space import OrbitFailure

KINDS = ("fold", "period_doubling", "neimark_sacker")
#: secant iterations and tolerance (in arclength) when locating a bifurcation
LOCATE_MAX_ITER = 20
LOCATE_TOL = 1e-7


def test_functions(point: OrbitPoint) -> dict[str, float]:
    """Functions whose sign change marks a bifurcation between two points:
    fold (the tangent's parameter component), period doubling
    (``prod(mu + 1)``, real for a real matrix), Neimark-Sacker
    (``prod_{i<j} (mu_i mu_j - 1)``: zero where a pair's product is 1)."""
    mu = point.multipliers
    pd = float(np.prod(mu + 1.0).real)
    ns = 1.0
    for i in range(len(mu)):
        for j in range(i + 1, len(mu)):
            ns *= (mu[i] * mu[j] - 1.0)
    return {"fold": float(point.tangent[-1]) if point.tangent is not None else 0.0,
            "period_doubling": pd, "neimark_sacker": float(np.real(ns))}


def _complex_outside(mu: np.ndarray) -> int:
    return int(np.sum((np.abs(mu.imag) > 1e-9 * np.abs(mu)) & (np.abs(mu) > 1.0)))


def crossed(a: OrbitPoint, b: OrbitPoint) -> list[str]:
    """Bifurcation kinds between consecutive points ``a`` and ``b``."""
    fa, fb = test_functions(a), test_functions(b)
    kinds = []
    if fa["fold"] * fb["fold"] < 0:
        kinds.append("fold")
    if fa["period_doubling"] * fb["period_doubling"] < 0:
        kinds.append("period_doubling")
    if _complex_outside(a.multipliers) != _complex_outside(b.multipliers) \
            and fa["neimark_sacker"] * fb["neimark_sacker"] < 0:
        kinds.append("neimark_sacker")
    return kinds



@dataclasses.dataclass
class Bifurcation:
    kind: str
    param: float
    branch: int
    amplitude_m: tuple[float, float]
    multipliers: np.ndarray
    state: np.ndarray
    point: OrbitPoint

    def as_dict(self) -> dict:
        return {"kind": self.kind, "param": self.param, "branch": self.branch,
                "amplitude_m": list(self.amplitude_m),
                "multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
                "state": [float(x) for x in self.state]}



def locate(problem: ShootingProblem, a: OrbitPoint, b: OrbitPoint, z_a: np.ndarray, tangent_a: np.ndarray,
           ds_b: float, kind: str) -> OrbitPoint | None:
    """The point between ``a`` and ``b`` (reached from ``a`` with step ``ds_b``)
    where the test function of ``kind`` is zero (Illinois secant on the step)."""
    f_a = test_functions(a)[kind]
    f_b = test_functions(b)[kind]
    lo, hi = 0.0, ds_b
    best = None
    side = 0
    for _ in range(LOCATE_MAX_ITER):
        s = hi - f_b * (hi - lo) / (f_b - f_a) if f_b != f_a else 0.5 * (lo + hi)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        try:
            z, A, mats, setup, _ = shooting.corrector(problem, z_a + s * tangent_a, tangent_a)
            t = tangent_of(A, tangent_a)
            best = orbit_point(problem, z[:-1], z[-1] * problem.p_scale, mats, setup, t)
        except OrbitFailure:
            return best
        f = test_functions(best)[kind]
        if f * f_b < 0:
            lo, f_a = s, f
            if side == -1:
                f_b *= 0.5
            side = -1
        else:
            hi, f_b = s, f
            if side == 1:
                f_a *= 0.5
            side = 1
        if hi - lo < LOCATE_TOL:
            break
    return best

