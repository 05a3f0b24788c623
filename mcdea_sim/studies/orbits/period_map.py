"""The period map: the one function that steps the compiled model for
periodic orbits, its monodromy by central differences, Floquet multipliers
and the fixed step count held over a continuation."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ... import codes
from ...integrators import FixedStep, lanes, stability
from ...model import Model
from ...signals import U_SIDE
from .space import DrivenModel, OrbitFailure, ParameterSpace

#: largest fixed step of the period map, s: dop853 at 1 ms has 1.5e-11 m
#: error over 1 s of case (a) (README, Accuracy and cost); 0.25 ms keeps
#: large orbits with many harmonics as accurate
MAX_STEP = 2.5e-4
#: largest step times the fastest eigenvalue's modulus at rest (well inside
#: dop853's stability region, about 6 on the negative real axis)
FAST_STATE_STEP = 0.5
#: fewest steps per drive period of the period map
MIN_STEPS_PER_PERIOD = 32
#: typical size of a position state, m: states are scaled by it (velocities
#: by it times ``Model.state_scale``) in every norm of the orbits package
X_SCALE = 1e-3
#: central-difference perturbation of a scaled state (1e-8 m for a position)
FD_STATE = 1e-5
#: a multiplier further than this above 1 in modulus is unstable
STABILITY_MARGIN = 1e-9


@dataclasses.dataclass
class PeriodMapResult:
    """What :func:`period_map` returns."""
    y_end: np.ndarray                  # state at t0 + duration
    monodromy: np.ndarray | None       # d y_end / d y0
    samples: np.ndarray | None         # rows t, d_I, d_II, v_I, v_II, phi_I, phi_II


_BLOCKS: dict[tuple[int, int], lanes.LaneBlock] = {}   # (id(model.rhs), lanes) -> block
#: trajectories integrated by :func:`period_map` in this process (benchmarks)
TRAJECTORIES = [0]


def _block(model: Model, count: int) -> lanes.LaneBlock:
    """``count`` fixed-step dop853 integrators of the compiled model (set of
    effects) as one block of lanes, kept between calls: the parameter values
    come with each call's input arrays."""
    key = (id(model.rhs), count)
    block = _BLOCKS.get(key)
    if block is None or block.integrators[0].model.rhs is not model.rhs:
        block = lanes.LaneBlock(model, "dop853", FixedStep(step=MAX_STEP), count)
        _BLOCKS[key] = block
    return block


def period_map(setup: DrivenModel, y0: np.ndarray, t0: float, duration: float, steps: int,
               monodromy: bool = True, samples_per_period: int = 0) -> PeriodMapResult:
    """Integrate the device from ``y(t0) = y0`` for ``duration`` seconds.

    The one function that steps the compiled model: dop853 with ``steps``
    fixed steps, so the map ``y0 -> y(t0 + duration)`` is a smooth function
    of ``y0`` and of the parameters, and its Jacobian (the monodromy matrix
    over a period) is taken by central differences of ``2 n`` perturbed
    trajectories: all ``2 n + 1`` are the lanes of one
    :class:`~mcdea_sim.integrators.lanes.LaneBlock`, advanced together in
    compiled calls (each lane exactly as it would be alone).

    Parameters
    ----------
    setup:
        Model, inputs and drive period.
    y0:
        Initial state (SI).
    t0, duration:
        Start time and length of the integration, s.
    steps:
        Number of fixed steps.
    monodromy:
        Also return ``d y(t0 + duration) / d y0``.
    samples_per_period:
        Also return samples of the unperturbed trajectory, this many per
        drive period (0: none).

    Raises
    ------
    OrbitFailure
        A step could not be completed (a guard: magnet contact, Gent
        locking, ...) or a latched fault fired.
    """
    model = setup.model
    n = model.n_states
    h = duration / steps
    y0 = np.asarray(y0, dtype=float)
    starts = [y0]
    if monodromy:
        delta = FD_STATE * X_SCALE * model.state_scale
        for j in range(n):
            for sign in (1.0, -1.0):
                y = y0.copy()
                y[j] += sign * delta[j]
                starts.append(y)
    block = _block(model, len(starts))
    integs = block.integrators
    inputs = np.repeat(setup.inputs[None, :], len(starts), axis=0)
    TRAJECTORIES[0] += len(starts)
    for i, (integ, start) in enumerate(zip(integs, starts)):
        # the step is set per call (the fixed grid j * h from t = 0)
        integ.set_fixed_step(h)
        integ.set_sample_period(0.0)
        integ.reset(t0, start)
        if i == 0 and samples_per_period > 0:
            integ.set_sample_period(setup.period / samples_per_period)
    t_end = t0 + duration
    parts = []
    active = np.ones(len(starts), dtype=np.int64)
    while active.any():
        rows = integs[0].sample_rows(t_end) if active[0] and integs[0].sample_period > 0 else 2
        results, out = block.run(inputs, t_end, True, rows, active)
        for i in np.flatnonzero(active):
            result = results[i]
            if result.rows and i == 0 and samples_per_period > 0:
                parts.append(out[0, :result.rows].copy())
            if result.status in (codes.EVENT, codes.OUT_FULL):
                integs[i].invalidate()
            elif result.status == codes.FAILED:
                raise OrbitFailure("integration failed "
                                   f"({codes.NAMES.get(result.fail_reason, 'error')}) "
                                   f"at t = {result.fail_time:.6g} s")
            else:
                active[i] = 0
    if not (inputs[:, :2 * U_SIDE] == setup.inputs[None, :2 * U_SIDE]).all():
        raise OrbitFailure("a latched fault (breakdown) fired on the orbit")
    ends = np.array([integ.y for integ in integs])
    sampled = None
    if samples_per_period > 0:
        sampled = np.concatenate(parts) if parts else np.zeros((0, 7))
    jac = None
    if monodromy:
        jac = np.zeros((n, n))
        for j in range(n):
            jac[:, j] = (ends[1 + 2 * j] - ends[2 + 2 * j]) / (2.0 * delta[j])
    return PeriodMapResult(ends[0], jac, sampled)


def multipliers_of(monodromy: np.ndarray) -> np.ndarray:
    """Floquet multipliers (eigenvalues of the monodromy), largest modulus first."""
    mu = np.linalg.eigvals(monodromy)
    return mu[np.argsort(-np.abs(mu), kind="stable")]


def is_stable(mu: np.ndarray) -> bool:
    return bool(np.max(np.abs(mu)) < 1.0 - STABILITY_MARGIN)



def monodromy_of(mats: Sequence[np.ndarray]) -> np.ndarray:
    """The monodromy of an orbit shot in segments: the product of the
    segments' monodromies, the first rightmost."""
    total = np.eye(mats[0].shape[0])
    for m in mats:
        total = m @ total
    return total


def steps_per_period(space: ParameterSpace, key: str, p_range, fixed: dict) -> int:
    """Fixed steps per drive period, held over the whole continuation (so the
    map stays smooth in the parameter): the longest period's need, with a
    step of at most :data:`MAX_STEP` and at most ``FAST_STATE_STEP /
    |lambda|`` for the fastest eigenvalue of the device at rest (a fast
    state, such as the amplifier's lag, needs short steps)."""
    if key == "drive.freq":
        longest = 1.0 / max(min(p_range), 1e-3)
    else:
        longest = 1.0 / space.base_frequency(space.scene)
    setup = space.setup(fixed)
    rest = setup.model.equilibrium((0.0, 0.0))
    jac = stability.jacobian(setup.model, 0.0, rest, setup.inputs)
    fastest = float(np.max(np.abs(np.linalg.eigvals(jac)))) if jac is not None else 0.0
    step = MAX_STEP if fastest == 0.0 else min(MAX_STEP, FAST_STATE_STEP / fastest)
    return max(MIN_STEPS_PER_PERIOD, math.ceil(longest / step))

