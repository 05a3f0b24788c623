"""Shooting: a periodic orbit of ``m`` drive periods as a zero of the
residual of the period map (single, or multiple shooting with ``K``
segments where the orbit's multipliers make single shooting
ill-conditioned), Newton at a fixed parameter, the pseudo-arclength
corrector of the continuation, and the start orbit found from a settled
brute-force run."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...model import Model
from .continuation import solve
from .period_map import (
    MIN_STEPS_PER_PERIOD,
    X_SCALE,
    is_stable,
    monodromy_of,
    multipliers_of,
    period_map,
)
from .space import DrivenModel, OrbitFailure, ParameterSpace

#: central-difference perturbation of a parameter, relative to its range
FD_PARAM = 1e-6
#: Newton: converged when the scaled correction and residual are below these
NEWTON_STEP_TOL = 1e-9
NEWTON_RESIDUAL_TOL = 1e-9
NEWTON_MAX_ITER = 10
#: corrector iterations (chord iterations converge linearly: more of them)
CORRECTOR_MAX_ITER = 25
#: samples per drive period of an orbit, for its amplitudes
ORBIT_SAMPLES = 512
#: single shooting while the largest multiplier is below this; above it
#: the orbit is split into segments (one per factor of it)
MAX_SEGMENT_GROWTH = 1e3


@dataclasses.dataclass
class ShootingProblem:
    """Periodic orbits of ``multiple`` drive periods, shot with ``segments``
    segments of ``steps_per_period`` fixed steps per drive period, as
    functions of the parameter ``key`` (scaled by ``p_scale``, its range);
    the parameters in ``fixed`` are held at their values."""
    space: ParameterSpace
    key: str
    p_scale: float                    # parameter range, its unit (scaled parameter = p / p_scale)
    multiple: int = 1
    segments: int = 1
    steps_per_period: int = MIN_STEPS_PER_PERIOD
    fixed: dict = dataclasses.field(default_factory=dict)

    def x_scale(self, model: Model) -> np.ndarray:
        return X_SCALE * model.state_scale

    def setup(self, p: float, extra: dict | None = None) -> DrivenModel:
        return self.space.setup({**self.fixed, **(extra or {}), self.key: p})

    def residual(self, X: np.ndarray, p: float, jacobian: bool, extra: dict | None = None):
        """Scaled shooting residual of the ``segments`` states ``X`` (scaled,
        stacked), its Jacobian in ``X`` and the segment monodromies."""
        setup = self.setup(p, extra)
        model = setup.model
        n = model.n_states
        scale = self.x_scale(model)
        k_seg = self.segments
        seg_time = self.multiple * setup.period / k_seg
        steps = max(1, round(self.multiple * self.steps_per_period / k_seg))
        R = np.zeros(n * k_seg)
        J = np.zeros((n * k_seg, n * k_seg)) if jacobian else None
        mats = []
        for k in range(k_seg):
            x = X[k * n:(k + 1) * n] * scale
            flow = period_map(setup, x, k * seg_time, seg_time, steps, monodromy=jacobian)
            nxt = (k + 1) % k_seg
            R[k * n:(k + 1) * n] = (flow.y_end - X[nxt * n:(nxt + 1) * n] * scale) / scale
            if jacobian:
                m_scaled = flow.monodromy * scale[None, :] / scale[:, None]
                mats.append(flow.monodromy)
                J[k * n:(k + 1) * n, k * n:(k + 1) * n] += m_scaled
                J[k * n:(k + 1) * n, nxt * n:(nxt + 1) * n] -= np.eye(n)
        return R, J, mats, setup

    def param_derivative(self, X: np.ndarray, p: float) -> np.ndarray:
        """d(residual)/d(scaled parameter), central differences."""
        dp = FD_PARAM * self.p_scale
        r_up = self.residual(X, p + dp, False)[0]
        r_down = self.residual(X, p - dp, False)[0]
        return (r_up - r_down) / (2.0 * FD_PARAM)


@dataclasses.dataclass
class OrbitPoint:
    """One periodic orbit on a branch (on a two-parameter curve ``param2``
    is the second parameter's value)."""
    param: float
    X: np.ndarray                 # scaled segment states, stacked
    state: np.ndarray             # x0 at t = 0, SI
    multipliers: np.ndarray
    amplitude_m: tuple[float, float]
    period_s: float
    tangent: np.ndarray | None = None    # scaled (X, p) tangent
    special: str = ""             # bifurcation kind at a located point
    param2: float | None = None   # second parameter, on a two-parameter curve

    @property
    def stable(self) -> bool:
        return is_stable(self.multipliers)

    def as_dict(self) -> dict:
        out = {"param": self.param, "amplitude_m": list(self.amplitude_m), "stable": self.stable,
               "multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
               "period_s": self.period_s, "state": [float(x) for x in self.state]}
        if self.special:
            out["special"] = self.special
        return out


def orbit_point(problem: ShootingProblem, X: np.ndarray, p: float, mats, setup: DrivenModel,
                tangent=None) -> OrbitPoint:
    """The orbit through the scaled states ``X`` at parameter ``p``: its
    amplitudes (from :data:`ORBIT_SAMPLES` samples a period) and its
    multipliers (from the segment monodromies ``mats``)."""
    model = setup.model
    n = model.n_states
    scale = problem.x_scale(model)
    x0 = X[:n] * scale
    flow = period_map(setup, x0, 0.0, problem.multiple * setup.period,
                      problem.multiple * problem.steps_per_period, monodromy=False,
                      samples_per_period=ORBIT_SAMPLES)
    rows = flow.samples
    amp = (0.5 * float(np.ptp(rows[:, 1])), 0.5 * float(np.ptp(rows[:, 2])))
    mu = multipliers_of(monodromy_of(mats))
    return OrbitPoint(p, X.copy(), x0, mu, amp, problem.multiple * setup.period, tangent)


def newton(problem: ShootingProblem, X: np.ndarray, p: float):
    """Shooting at a fixed parameter: Newton on the residual in ``X``."""
    for _ in range(NEWTON_MAX_ITER):
        R, J, mats, setup = problem.residual(X, p, True)
        dX = solve(J, -R)
        X = X + dX
        if np.max(np.abs(dX)) < NEWTON_STEP_TOL and np.max(np.abs(R)) < 1e3 * NEWTON_RESIDUAL_TOL:
            R, J, mats, setup = problem.residual(X, p, True)
            return X, J, mats, setup
    raise OrbitFailure(f"shooting did not converge in {NEWTON_MAX_ITER} Newton iterations "
                       f"(residual {np.max(np.abs(R)):.3g} of 1 mm)", p)



def extended_jacobian(problem: ShootingProblem, X: np.ndarray, p: float, tangent: np.ndarray):
    """``(R, [[dR/dX, dR/dp], [tangent]], mats, setup)`` at ``(X, p)``."""
    R, J, mats, setup = problem.residual(X, p, True)
    A = np.zeros((len(X) + 1, len(X) + 1))
    A[:-1, :-1] = J
    A[:-1, -1] = problem.param_derivative(X, p)
    A[-1] = tangent
    return R, A, mats, setup


def corrector(problem: ShootingProblem, z_pred: np.ndarray, tangent: np.ndarray,
              chord: np.ndarray | None = None):
    """Pseudo-arclength corrector: Newton on ``[R(X, p); t . (z - z_pred)] = 0``.

    ``z = (X, p / p_scale)``. With ``chord`` (the extended Jacobian of the
    previous point) the iterations reuse it and only integrate the orbit
    itself (a chord method: 1 trajectory per iteration instead of
    ``2 n + 3``); where that stops contracting the Jacobian is recomputed
    (Newton). The Jacobian at the converged point is always computed
    afresh (for the multipliers and the tangent). Returns ``(z, extended
    Jacobian, mats, setup, iterations)``.
    """
    z = z_pred.copy()
    A = None
    if chord is not None:
        A = chord.copy()
        A[-1] = tangent
    last = math.inf
    refreshed = 0
    for it in range(CORRECTOR_MAX_ITER):
        X, p = z[:-1], z[-1] * problem.p_scale
        if A is None:
            R, A, mats, setup = extended_jacobian(problem, X, p, tangent)
            refreshed += 1
        else:
            R = problem.residual(X, p, False)[0]
        dz = solve(A, -np.append(R, tangent @ (z - z_pred)))
        z = z + dz
        size = float(np.max(np.abs(dz)))
        if size < NEWTON_STEP_TOL and float(np.max(np.abs(R))) < 1e3 * NEWTON_RESIDUAL_TOL:
            X, p = z[:-1], z[-1] * problem.p_scale
            R, A, mats, setup = extended_jacobian(problem, X, p, tangent)
            return z, A, mats, setup, it + 1
        if it >= 1 and size > 0.5 * last:
            if refreshed >= 3 or (refreshed and it >= NEWTON_MAX_ITER):
                break      # not contracting even with fresh Jacobians: a smaller step will do better
            A = None       # the chord is too far off: recompute
        last = size
    raise OrbitFailure(f"pseudo-arclength corrector did not converge "
                       f"(last correction {size:.3g}, scaled)", z[-1] * problem.p_scale)




def segments_for(mu: np.ndarray, multiple: int) -> int:
    growth = max(1.0, float(np.max(np.abs(mu))))
    return max(1, min(8 * multiple, 1 + int(math.log(growth) / math.log(MAX_SEGMENT_GROWTH))))


def resegment(problem: ShootingProblem, X: np.ndarray, k_new: int, p: float) -> np.ndarray:
    """States at the starts of ``k_new`` equal segments of the orbit through ``X[:n]``."""
    setup = problem.setup(p)
    n = setup.model.n_states
    scale = problem.x_scale(setup.model)
    seg_time = problem.multiple * setup.period / k_new
    steps = max(1, round(problem.multiple * problem.steps_per_period / k_new))
    x = X[:n] * scale
    out = [x / scale]
    for k in range(1, k_new):
        x = period_map(setup, x, (k - 1) * seg_time, seg_time, steps, monodromy=False).y_end
        out.append(x / scale)
    return np.concatenate(out)



def settle(space: ParameterSpace, values: dict[str, float], settle_s: float
           ) -> tuple[np.ndarray, int, float]:
    """Run the scene at ``values`` for ``settle_s`` s (its own integrator) and
    return the state at a whole drive period, the period multiple of the
    response (1, or 2 when every second Poincare point repeats) and the
    spread of its last Poincare points (scaled)."""
    scene = space.scene_at(values)
    period = 1.0 / space.base_frequency(scene)
    sim = scene.simulator(sample_period=0.0)
    periods = max(8, math.ceil(settle_s / period))
    sim.advance(periods * period, exact=True)
    scale = X_SCALE * sim.model.state_scale
    points = []
    for k in range(1, 9):
        sim.advance((periods + k) * period, exact=True)
        points.append(sim.y / scale)
    if sim.failed_steps:
        raise OrbitFailure("the brute-force run failed a step (see `mcdea-sim run --json`)")
    pts = np.array(points)
    one = float(np.max(np.abs(pts[1:] - pts[:-1])))
    two = float(np.max(np.abs(pts[2:] - pts[:-2])))
    multiple = 2 if one > 1e-3 and two < 0.1 * one else 1
    return sim.y.copy(), multiple, (two if multiple == 2 else one)


def start_orbit(problem: ShootingProblem, p: float, settle_s: float, segments: int = 0) -> OrbitPoint:
    """Shoot from a settled brute-force state at parameter ``p`` (with
    ``segments`` shooting segments; 0: as many as its multipliers need)."""
    y, multiple, spread = settle(problem.space, {**problem.fixed, problem.key: p}, settle_s)
    problem.multiple = multiple
    setup = problem.setup(p)
    n = setup.model.n_states
    scale = problem.x_scale(setup.model)
    X = y / scale
    problem.segments = 1
    try:
        X, _J, mats, setup = newton(problem, X, p)
    except OrbitFailure as exc:
        raise OrbitFailure(f"{exc.reason}; the brute-force run after {settle_s:g} s had "
                           f"Poincare points {spread:.3g} mm apart", p) from exc
    mu = multipliers_of(monodromy_of(mats))
    want = segments or segments_for(mu, problem.multiple)
    if want > 1:
        problem.segments = want
        X, _J, mats, setup = newton(problem, resegment(problem, X[:n], want, p), p)
    return orbit_point(problem, X, p, mats, setup)

