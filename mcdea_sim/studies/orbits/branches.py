"""Branches of periodic orbits in one parameter: the shooting system the
continuation engine follows (a chord corrector, test functions at every
step, re-segmenting as the multipliers grow, a period-two branch stopping
where it rejoins period one), switching onto the period-two branch at a
period doubling (the diagram of all of them: :mod:`.diagram`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from . import shooting
from .bifurcations import Bifurcation, crossed, locate
from .continuation import (
    Branch,
    ContinuationOptions,
    Step,
    StepControl,
    follow,
    tangent_of,
)
from .period_map import monodromy_of, period_map
from .shooting import (
    OrbitPoint,
    ShootingProblem,
    extended_jacobian,
    orbit_point,
    resegment,
    segments_for,
)
from .space import OrbitFailure

#: a branch's step grows after a corrector that needed at most this many
#: iterations and shrinks after one that needed more than the second (its
#: chord corrector converges linearly: more iterations than Newton's)
FAST_CONVERGENCE = 5
SLOW_CONVERGENCE = 10
#: a corrected point further than this many steps from its prediction is refused
MAX_CORRECTION = 1.0
#: the step is bounded so that a multiplier's distance to +1 or -1 changes by
#: at most this share of itself per step (extrapolated from the last step):
#: it nears the unit circle in shrinking steps and no crossing (nor a pair of
#: crossings, a narrow period-two window) is stepped over
APPROACH_SHARE = 0.5
#: a multiplier that comes this close to +1 or -1 and leaves without crossing
#: is reported as a near miss
NEAR_MISS = 0.01
#: a multiplier this close to +-1 is on the circle (a branch point, where a
#: period-two branch rejoins): not a near miss
AT_CIRCLE = 1e-6
#: the step bound never goes below this (scaled)
MIN_BOUNDED_STEP = 1e-4
#: a fold of a period-two branch where its two halves differ by less than
#: this (scaled: 1 um) is where it rejoins the period-one branch
REJOIN_TOL = 1e-3


@dataclasses.dataclass
class Failure:
    """Where and why a continuation failed (``branch``: its id)."""
    reason: str
    where: float | None
    branch: int

    def as_dict(self) -> dict:
        return {"reason": self.reason, "param": self.where, "branch": self.branch}


class OrbitBranch:
    """The continuation of periodic orbits of ``problem`` in its parameter,
    recorded in ``branch``: the bifurcations crossed between two points are
    located (``options.locate``) and inserted, the segment count follows the
    multipliers (``options.segments == 0``), a period-two branch stops where
    it rejoins its period-one branch (at one of the period doublings
    ``rejoin_at``) and every branch where the parameter leaves ``p_range``."""
    step_control = StepControl(FAST_CONVERGENCE, SLOW_CONVERGENCE)
    max_correction = MAX_CORRECTION

    def __init__(self, problem: ShootingProblem, branch: Branch, start: OrbitPoint,
                 chord: np.ndarray, p_range: tuple[float, float], options: ContinuationOptions,
                 progress: Callable[[str], None] | None, rejoin_at: Sequence[float]) -> None:
        self.problem, self.branch, self.options = problem, branch, options
        self.current, self.chord = start, chord
        self.lo, self.hi = min(p_range), max(p_range)
        self.progress, self.rejoin_at = progress, rejoin_at
        self.bifurcations: list[Bifurcation] = []
        self.failures: list[Failure] = []
        #: the distances to +-1 of the last points, and the step between them
        self._distances: list[float] = [circle_distance(start)]
        self._last_ds = 0.0
        self._crossed_last = False

    def param(self, z: np.ndarray) -> float:
        return z[-1] * self.problem.p_scale

    def correct(self, z_pred, tangent):
        z, A, mats, setup, iterations = shooting.corrector(self.problem, z_pred, tangent,
                                                           chord=self.chord)
        return z, A, iterations, (mats, setup)

    def point(self, z, tangent, extra) -> OrbitPoint:
        mats, setup = extra
        return orbit_point(self.problem, z[:-1], self.param(z), mats, setup, tangent)

    def failed(self, exc: OrbitFailure, z) -> str:
        where = exc.where if exc.where is not None else self.current.param
        self.failures.append(Failure(f"step size below {self.options.ds_min:g}: {exc.reason}",
                                     where, self.branch.id))
        return f"failed: {exc.reason}"

    def accept(self, step: Step, z, tangent, ds: float):
        problem, point, current = self.problem, step.point, self.current
        kinds = crossed(current, point) if self.options.locate else []
        rejoined = None
        if problem.multiple > 1 and "fold" in kinds and \
                min(_halves_apart(problem, current), _halves_apart(problem, point)) < 4 * ds + REJOIN_TOL:
            # the period-two orbit shrinks onto a period-one orbit and comes
            # out as its copy shifted by one period: the branch point is a
            # period doubling of the period-one branch, not a fold
            near = [q for q in self.rejoin_at if abs(q - point.param) < 10 * ds * problem.p_scale]
            rejoined = min(near, key=lambda q: abs(q - point.param)) if near else point.param
            kinds = []
        for kind in kinds:
            located = locate(problem, current, point, z, tangent, ds, kind)
            if located is not None:
                located.special = kind
                self.bifurcations.append(Bifurcation(kind, located.param, self.branch.id,
                                                     located.amplitude_m, located.multipliers,
                                                     located.state, located))
                self.branch.points.append(located)
                if self.progress:
                    self.progress(f"branch {self.branch.id}: {kind} at {located.param:.6g}")
        if rejoined is not None:
            self.branch.end_param = rejoined
            return z, tangent, (f"rejoined the period-{problem.multiple // 2} branch at its "
                                f"period doubling at {rejoined:.6g}")
        self.branch.points.append(point)
        self._track(point, ds, crossed_now=bool(kinds))
        z, tangent, self.current, self.chord = step.z, step.tangent, point, step.jacobian
        if self.options.segments == 0:
            z, tangent = self._resegment(z, tangent, point)
        if not self.lo <= point.param <= self.hi:
            return z, tangent, f"left the range at {point.param:.6g}"
        return z, tangent, ""

    def _track(self, point: OrbitPoint, ds: float, crossed_now: bool) -> None:
        """The distances of the multipliers to +-1 along the branch; a near
        miss where the smallest had a minimum below NEAR_MISS without a crossing."""
        d = self._distances
        d.append(circle_distance(point))
        if len(d) >= 3 and AT_CIRCLE < d[-2] < NEAR_MISS and d[-2] < d[-3] and d[-2] < d[-1] \
                and not crossed_now and not self._crossed_last:
            previous = self.branch.points[-2]
            self.branch.near_misses.append((previous.param, nearest_multiplier(previous)))
        self._crossed_last = crossed_now
        self._last_ds = ds
        del d[:-3]

    def step_limit(self, ds: float) -> float:
        """The longest next step: the multipliers' distance to +-1 changes by
        at most APPROACH_SHARE of itself (extrapolated linearly from the
        last step), never below MIN_BOUNDED_STEP."""
        d = self._distances
        if len(d) < 2 or self._last_ds <= 0:
            return ds
        rate = abs(d[-1] - d[-2]) / self._last_ds
        if d[-1] >= d[-2] or rate == 0:     # moving away from the circle: no bound
            return ds
        return max(MIN_BOUNDED_STEP, APPROACH_SHARE * d[-1] / rate)

    def _resegment(self, z, tangent, point: OrbitPoint):
        """Keep the segment count matched to the multipliers' growth."""
        problem = self.problem
        want = segments_for(point.multipliers, problem.multiple)
        if want <= problem.segments:
            return z, tangent
        X = resegment(problem, point.X, want, point.param)
        problem.segments = want
        z = np.append(X, point.param / problem.p_scale)
        n = len(point.state)
        guess = np.zeros(len(z))
        guess[:n] = tangent[:n]
        guess[-1] = tangent[-1]
        _R, self.chord, _mats, _setup = extended_jacobian(problem, X, point.param, guess)
        return z, tangent_of(self.chord, guess)


def continue_branch(problem: ShootingProblem, start: OrbitPoint, direction: float,
                    p_range: tuple[float, float], options: ContinuationOptions, branch_id: int,
                    first_tangent: np.ndarray | None = None,
                    progress: Callable[[str], None] | None = None, origin: str = "",
                    rejoin_at: Sequence[float] = ()
                    ) -> tuple[Branch, list[Bifurcation], list[Failure]]:
    """Pseudo-arclength continuation from ``start`` (tangent towards
    increasing parameter when ``direction > 0``) until the parameter leaves
    ``p_range``, ``options.max_points`` points, or a failure (kept, with the
    reason and where). A period-two branch stops where it rejoins its
    period-one branch (at one of the period doublings ``rejoin_at``)."""
    branch = Branch(branch_id, problem.multiple, [start], origin or "brute-force start",
                    problem=problem)
    z = np.append(start.X, start.param / problem.p_scale)
    guess = np.zeros(len(z))
    guess[-1] = direction
    _R, A, _mats, _setup = extended_jacobian(problem, start.X, start.param, guess)
    if first_tangent is None:
        first_tangent = tangent_of(A, guess)
    start.tangent = first_tangent
    system = OrbitBranch(problem, branch, start, A, p_range, options, progress, rejoin_at)
    follow(system, branch, z, first_tangent, options)
    return branch, system.bifurcations, system.failures


def circle_distance(point: OrbitPoint) -> float:
    """How close a point's multipliers come to +1 or -1 (where folds and
    period doublings happen): the smallest ``|mu - 1|``, ``|mu + 1|``."""
    mu = np.asarray(point.multipliers)
    return float(min(np.min(np.abs(mu - 1.0)), np.min(np.abs(mu + 1.0))))


def nearest_multiplier(point: OrbitPoint) -> complex:
    """The multiplier of ``point`` nearest +1 or -1."""
    mu = np.asarray(point.multipliers)
    return complex(mu[int(np.argmin(np.minimum(np.abs(mu - 1.0), np.abs(mu + 1.0))))])


def _halves_apart(problem: ShootingProblem, point: OrbitPoint) -> float:
    """Scaled distance between the state of a period-two orbit at t = 0 and
    one drive period later (0 on a period-one orbit)."""
    setup = problem.setup(point.param)
    scale = problem.x_scale(setup.model)
    flow = period_map(setup, point.state, 0.0, setup.period, problem.steps_per_period, False)
    return float(np.max(np.abs(flow.y_end - point.state) / scale))


def switch_to_period_two(problem: ShootingProblem, bif: Bifurcation, p_range, options: ContinuationOptions,
                         branch_id: int, progress=None, rejoin_at: Sequence[float] = ()):
    """Continue the period-two branch born at a period doubling: start along
    the eigenvector of the multiplier -1 in the doubled (two-segment) system."""
    point = bif.point
    setup = problem.setup(point.param)
    n = setup.model.n_states
    scale = problem.x_scale(setup.model)
    segment_mats = problem.residual(point.X, point.param, True)[2]
    M = monodromy_of(segment_mats)
    mu, vecs = np.linalg.eig(M)
    i = int(np.argmin(np.abs(mu + 1.0)))
    v = vecs[:, i].real / scale
    v /= np.linalg.norm(v)
    doubled = dataclasses.replace(problem, multiple=2 * problem.multiple,
                                  segments=2 * problem.segments)
    x0 = point.X[:n]
    X = resegment(doubled, x0, doubled.segments, point.param)
    # the eigenvector carried along the segments flips sign after each period
    direction = np.zeros(len(X) + 1)
    w = v.copy()
    for k in range(doubled.segments):
        direction[k * n:(k + 1) * n] = w
        m_scaled = segment_mats[k % problem.segments] * scale[None, :] / scale[:, None]
        w = m_scaled @ w
    direction /= np.linalg.norm(direction)
    z0 = np.append(X, point.param / problem.p_scale)
    ds = max(options.ds, 10 * options.ds_min)
    try:
        z, A, mats, setup2, _ = shooting.corrector(doubled, z0 + ds * direction, direction)
        t = tangent_of(A, direction)
        first = orbit_point(doubled, z[:-1], z[-1] * problem.p_scale, mats, setup2, t)
    except OrbitFailure as exc:
        return None, [], [Failure(f"branch switch at the period doubling failed: {exc.reason}",
                                  point.param, branch_id)]
    return continue_branch(doubled, first, 0.0, p_range, options, branch_id, t, progress,
                           origin=f"period doubling at {point.param:.6g} on branch {bif.branch}",
                           rejoin_at=rejoin_at)
