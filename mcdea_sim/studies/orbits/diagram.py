"""The bifurcation diagram: the branches of periodic orbits in one parameter
from a brute-force start (:func:`compute`, with the period-two branches
born at its period doublings), the bifurcations located on them, and the
curves of bifurcations followed in a second parameter
(:func:`follow_bifurcations`). Above both the branches and the curves,
which know nothing of it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from ...params import ConfigError
from .bifurcations import Bifurcation
from .branches import Failure, continue_branch, switch_to_period_two
from .continuation import Branch, ContinuationOptions
from .curves import Curve, follow_curve
from .period_map import steps_per_period
from .shooting import ShootingProblem, start_orbit
from .space import OrbitFailure, ParameterSpace


@dataclasses.dataclass
class BifurcationDiagram:
    """What :func:`compute` found in the parameter ``key``: the branches,
    the bifurcations located on them, the failures, and the curves of
    bifurcations followed in a second parameter
    (:func:`follow_bifurcations`)."""
    key: str
    branches: list[Branch]
    bifurcations: list[Bifurcation]
    failures: list[Failure]
    curves: list[Curve] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict:
        return {"param_key": self.key,
                "branches": [b.as_dict() for b in self.branches],
                "bifurcations": [b.as_dict() for b in self.bifurcations],
                "failures": [f.as_dict() for f in self.failures],
                "curves": [c.as_dict() for c in self.curves]}


def compute(space: ParameterSpace, key: str, p_from: float, p_to: float,
            options: ContinuationOptions | None = None, fixed: dict | None = None,
            progress: Callable[[str], None] | None = None) -> BifurcationDiagram:
    """Branches of periodic orbits in ``key`` over ``[p_from, p_to]``: the
    orbit a brute-force run settles to at ``p_from``, continued towards
    ``p_to`` through folds, and the period-two branches born at its period
    doublings."""
    options = options or ContinuationOptions()
    space.value(key)
    if p_from == p_to:
        raise ConfigError(f"--from/--to = {p_from!r}: need two different values")
    scale = abs(p_to - p_from)
    problem = ShootingProblem(space, key, scale, fixed=dict(fixed or {}))
    problem.steps_per_period = steps_per_period(space, key, (p_from, p_to), problem.fixed)
    result = BifurcationDiagram(key, [], [], [])
    try:
        start = start_orbit(problem, p_from, options.settle_s, options.segments)
    except OrbitFailure as exc:
        result.failures.append(Failure(f"no start orbit: {exc.reason}", p_from, 0))
        return result
    if progress:
        progress(f"start orbit at {p_from:.6g}: period x{problem.multiple}, "
                 f"amplitude {start.amplitude_m[0] * 1e3:.4f} mm")
    direction = 1.0 if p_to > p_from else -1.0
    branch, bifs, fails = continue_branch(problem, start, direction, (p_from, p_to), options, 0,
                                          progress=progress)
    result.branches.append(branch)
    result.bifurcations += bifs
    result.failures += fails
    if options.switch:
        reached: list[float] = []
        for bif in list(bifs):
            if bif.kind != "period_doubling" or problem.multiple > 1:
                continue
            if any(abs(bif.param - r) < 1e-6 * scale for r in reached):
                continue       # the other end of a period-two branch already followed
            doublings = [b.param for b in bifs if b.kind == "period_doubling"]
            got, bifs2, fails2 = switch_to_period_two(problem, bif, (p_from, p_to), options,
                                                      len(result.branches), progress, doublings)
            if got is not None:
                result.branches.append(got)
                if got.end_param is not None:
                    reached.append(got.end_param)
            result.bifurcations += bifs2
            result.failures += fails2
    return result



def follow_bifurcations(result: BifurcationDiagram, kind: str, key2: str, to2: float,
                        options: ContinuationOptions,
                        progress: Callable[[str], None] | None = None) -> list[Curve]:
    """Follow every bifurcation of ``kind`` in ``result`` in ``key2``
    towards ``to2`` (see :func:`follow_curve`); the curves are added to
    ``result.curves`` and returned."""
    curves = []
    for bif in [b for b in result.bifurcations if b.kind == kind]:
        problem = result.branches[bif.branch].problem
        if progress:
            progress(f"following the {bif.kind} at {bif.param:.6g} in {key2} towards {to2:g}")
        curve = follow_curve(problem, bif, key2, to2, options, progress)
        curve.id = len(result.curves) + len(curves)
        curve.start = {"param": bif.param, "branch": bif.branch}
        curves.append(curve)
    result.curves += curves
    return curves


