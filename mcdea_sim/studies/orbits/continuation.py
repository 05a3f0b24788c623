"""Pseudo-arclength continuation: the one predictor-corrector with step
control that follows both a branch of periodic orbits in one parameter
and a bifurcation curve in two.

A curve is followed in scaled unknowns ``z`` (states, then parameters):
each step predicts ``z + ds t`` along the unit tangent ``t``, corrects
onto the curve in the hyperplane ``t . (z - z_pred) = 0``, refuses a
tangent that turned by more than 60 degrees, and halves ``ds`` after a
failure (the curve stops below ``ds_min``). After a step the step grows or
shrinks with the corrector's iterations (:class:`StepControl`: a chord
corrector converges linearly and needs more iterations than Newton, so
each system brings its own thresholds), and a system may bound the next
step further (``step_limit(ds)``: a branch of orbits keeps its steps short
where a multiplier nears the unit circle, so no crossing is stepped over).
What a system does with an accepted point (test functions, the range,
re-segmenting) is its :meth:`Continuation.accept`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from .space import OrbitFailure

#: pseudo-arclength step (scaled units: a parameter range counts 1, 1 mm counts 1)
DS_START = 0.01
DS_MIN = 1e-6
DS_MAX = 0.05
#: a new tangent refused when its cosine with the last one is below this (60 degrees)
MIN_TANGENT_COSINE = 0.5


@dataclasses.dataclass
class ContinuationOptions:
    """Continuation settings."""
    ds: float = DS_START
    ds_min: float = DS_MIN
    ds_max: float = DS_MAX
    max_points: int = 1000
    locate: bool = True
    switch: bool = True            # onto the period-two branch at a period doubling
    settle_s: float = 4.0          # brute-force run before shooting, s
    segments: int = 0              # 0: choose from the multipliers


@dataclasses.dataclass(frozen=True)
class StepControl:
    """The step grows by ``grow`` (up to ``ds_max``) after a corrector that
    needed at most ``fast`` iterations and shrinks by ``shrink`` after one
    that needed more than ``slow``."""
    fast: int
    slow: int
    grow: float = 1.5
    shrink: float = 0.7

    def next(self, ds: float, iterations: int, ds_max: float) -> float:
        if iterations <= self.fast:
            return min(ds_max, ds * self.grow)
        if iterations > self.slow:
            return ds * self.shrink
        return ds


@dataclasses.dataclass
class Branch:
    """Points followed by one continuation and why it stopped: a branch of
    periodic orbits in one parameter, or (:class:`~mcdea_sim.studies.orbits.curves.Curve`)
    a bifurcation curve in two."""
    id: int
    period_multiple: int
    points: list
    origin: str = "brute-force start"
    stopped: str = ""
    end_param: float | None = None     # where a period-two branch rejoined period one
    problem: Any = dataclasses.field(default=None, repr=False)
    #: ``(param, multiplier)`` where a multiplier came near +1 or -1 and left
    #: without crossing (a bifurcation the parameters almost have)
    near_misses: list = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict:
        return {"id": self.id, "period_multiple": self.period_multiple, "origin": self.origin,
                "stopped": self.stopped,
                "near_misses": [{"param": p, "multiplier": [m.real, m.imag]}
                                for p, m in self.near_misses],
                "points": [p.as_dict() for p in self.points]}


@dataclasses.dataclass
class Step:
    """A corrected step: the new unknowns, the extended Jacobian there (its
    last row the tangent condition), the new tangent, the corrector's
    iterations and the point made of them."""
    z: np.ndarray
    jacobian: np.ndarray
    tangent: np.ndarray
    iterations: int
    point: Any
    extra: Any = None          # what the system's corrector returned besides


class Continuation(Protocol):
    """A system :func:`follow` continues."""
    step_control: StepControl
    #: a corrected point further than this many steps from the last is refused (None: no limit)
    max_correction: float | None

    def correct(self, z_pred: np.ndarray, tangent: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, int, Any]:
        """``(z, extended Jacobian, iterations, extra)`` from the prediction."""

    def param(self, z: np.ndarray) -> float:
        """The (first) parameter's value at ``z``, for failure reports."""

    def point(self, z: np.ndarray, tangent: np.ndarray, extra: Any) -> Any:
        """The point of the curve at the corrected ``z``."""

    def accept(self, step: Step, z: np.ndarray, tangent: np.ndarray, ds: float
               ) -> tuple[np.ndarray, np.ndarray, str]:
        """Take ``step`` from ``(z, tangent)``: record its point; return the
        unknowns and tangent to go on from and a reason to stop ("" to go on)."""

    def failed(self, exc: OrbitFailure, z: np.ndarray) -> str:
        """Why the curve stopped when the step fell below ``ds_min`` at ``z``."""


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A x = b``; a singular or non-finite solve is an :class:`OrbitFailure`."""
    try:
        x = np.linalg.solve(A, b)
    except np.linalg.LinAlgError as exc:
        raise OrbitFailure("singular Jacobian") from exc
    if not np.all(np.isfinite(x)):
        raise OrbitFailure("singular Jacobian")
    return x


def tangent_of(A: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Unit tangent: null vector of the residual rows, oriented along ``previous``."""
    B = A.copy()
    B[-1] = previous
    rhs = np.zeros(len(previous))
    rhs[-1] = 1.0
    t = solve(B, rhs)
    return t / np.linalg.norm(t)


def predict_and_correct(system: Continuation, z: np.ndarray, tangent: np.ndarray,
                        ds: float) -> Step:
    """One step of length ``ds`` from ``z`` along ``tangent``; an
    :class:`OrbitFailure` when the corrector fails, jumps away or the
    tangent turns too far."""
    z_new, A, iterations, extra = system.correct(z + ds * tangent, tangent)
    if system.max_correction is not None and \
            np.linalg.norm(z_new - z) > system.max_correction * 2 * ds + 1e-12:
        raise OrbitFailure("corrected point jumped away from the prediction", system.param(z_new))
    new_tangent = tangent_of(A, tangent)
    if new_tangent @ tangent < MIN_TANGENT_COSINE:
        raise OrbitFailure("tangent turned by more than 60 degrees in one step",
                           system.param(z_new))
    return Step(z_new, A, new_tangent, iterations, system.point(z_new, new_tangent, extra), extra)


def follow(system: Continuation, branch: Branch, z: np.ndarray, tangent: np.ndarray,
           options: ContinuationOptions) -> None:
    """Continue ``system`` from ``z`` along ``tangent`` until it stops
    (``system.accept`` says why), the step falls below ``options.ds_min``
    or ``branch`` holds ``options.max_points`` points; sets ``branch.stopped``."""
    ds = options.ds
    while len(branch.points) < options.max_points:
        try:
            step = predict_and_correct(system, z, tangent, ds)
        except OrbitFailure as exc:
            ds *= 0.5
            if ds < options.ds_min:
                branch.stopped = system.failed(exc, z)
                return
            continue
        z, tangent, stop = system.accept(step, z, tangent, ds)
        if stop:
            branch.stopped = stop
            return
        ds = system.step_control.next(ds, step.iterations, options.ds_max)
        # a system may bound the next step (a branch: no bifurcation stepped over)
        limit = getattr(system, "step_limit", None)
        if limit is not None:
            ds = max(min(ds, limit(ds)), options.ds_min)
    branch.stopped = f"reached {options.max_points} points"
