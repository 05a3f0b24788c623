"""Periodic orbits of the driven device and their stability.

A drive of period ``T`` (every AC-driven membrane at one frequency) makes
the device a periodically forced system. A periodic orbit of period
``m T`` (``m = 1``, or ``2`` after a period doubling) is a fixed point of
the map ``x0 -> x(m T)`` taken at the drive's phase ``t = 0 mod T``. This
module finds such orbits by shooting (single, or multiple shooting with
``K`` segments where the orbit's multipliers make single shooting
ill-conditioned), follows them by pseudo-arclength continuation in one
parameter, computes the Floquet multipliers (eigenvalues of the monodromy
matrix ``dx(m T)/dx0``), detects and locates folds, period doublings and
Neimark-Sacker points, switches onto the period-two branch at a period
doubling, and follows a fold or period-doubling point in two parameters.

Parameters (``--param``): every drive, device and effect parameter is
runtime data (the input array ``u``), so ``drive.freq`` (every AC-driven
membrane together), ``drive.I.<field>`` / ``drive.II.<field>``
(``ratio``, ``phase``, ``dc``, ``ac``, ``rms``), ``device.<field>``
(``gap``, ``mass``, ...) and ``effects.<effect>.<field>``
(``effects.viscosity.eta``) all change without a compile and are
continued the same way.

Everything integrates through :func:`period_map`, the one function that
steps the compiled model: the monodromy comes from central differences of
its fixed-step map (an ensemble of ``2 n + 1`` trajectories in one call),
shown as accurate as the variational equations in ``tests/test_orbits.py``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from . import scenes
from .integrators import FixedStep, guards, lanes, stability
from .model import Model
from .params import ConfigError
from .signals import U_SIDE, Signal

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
#: by it times ``Model.state_scale``) in every norm of this module
X_SCALE = 1e-3
#: central-difference perturbation of a scaled state (1e-8 m for a position)
FD_STATE = 1e-5
#: central-difference perturbation of a parameter, relative to its range
FD_PARAM = 1e-6
#: Newton: converged when the scaled correction and residual are below these
NEWTON_STEP_TOL = 1e-9
NEWTON_RESIDUAL_TOL = 1e-9
NEWTON_MAX_ITER = 10
#: corrector iterations (chord iterations converge linearly: more of them)
CORRECTOR_MAX_ITER = 25
#: the step grows after a corrector that needed at most this many
#: iterations and shrinks after one that needed more than the second
FAST_CONVERGENCE = 5
SLOW_CONVERGENCE = 10
#: pseudo-arclength step (scaled units: a parameter range counts 1, 1 mm counts 1)
DS_START = 0.01
DS_MIN = 1e-6
DS_MAX = 0.05
#: a corrected point further than this many steps from its prediction is refused
MAX_CORRECTION = 1.0
#: samples per drive period of an orbit, for its amplitudes
ORBIT_SAMPLES = 512
#: a multiplier further than this above 1 in modulus is unstable
STABILITY_MARGIN = 1e-9
#: secant iterations and tolerance (in arclength) when locating a bifurcation
LOCATE_MAX_ITER = 20
LOCATE_TOL = 1e-7
#: single shooting while the largest multiplier is below this; above it
#: the orbit is split into segments (one per factor of it)
MAX_SEGMENT_GROWTH = 1e3
#: a fold of a period-two branch where its two halves differ by less than
#: this (scaled: 1 um) is where it rejoins the period-one branch
REJOIN_TOL = 1e-3


KINDS = ("fold", "period_doubling", "neimark_sacker")
#: models (parameter values) a ParameterSpace keeps
MODELS_KEPT = 16


class OrbitFailure(Exception):
    """Shooting or continuation did not converge: ``reason`` and ``where``."""

    def __init__(self, reason: str, where: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.where = where


# ---- parameters -----------------------------------------------------------------
@dataclasses.dataclass
class Setup:
    """One parameter point: the model, its input array and the drive period."""
    model: Model
    inputs: np.ndarray
    period: float          # drive period T, s


class ParameterSpace:
    """A scene whose drive, device or effect parameters can be set by key.

    Parameters
    ----------
    scene_name:
        Shipped scene name or path.
    overrides:
        ``--set`` overrides applied to every point.
    """

    def __init__(self, scene_name: str, overrides: dict | None = None) -> None:
        self.scene_name = scene_name
        self.overrides = dict(overrides or {})
        self.scene = scenes.load(scene_name, self.overrides)
        self._scenes: dict[tuple, tuple[scenes.Scene, Model]] = {}
        self.base_frequency()   # refuses a scene without one common drive frequency

    # -- keys
    @staticmethod
    def is_drive(key: str) -> bool:
        """Drive parameters change the signals; the others rebuild the scene
        (its parameter values; the compiled model is shared)."""
        return key.startswith("drive.")

    def _drive_target(self, key: str) -> tuple[list[int], str]:
        parts = key.split(".")
        if key == "drive.freq":
            return self.ac_sides(self.scene), "freq"
        if len(parts) == 3 and parts[1] in scenes.SIDES:
            side = scenes.SIDES.index(parts[1])
            signal = self.scene.drive[side]
            fields = [f.name for f in dataclasses.fields(signal)
                      if isinstance(getattr(signal, f.name), float)]
            if parts[2] not in fields:
                raise ConfigError(f"--param {key}: drive.{parts[1]} is a {signal.kind} signal; "
                                  f"its numeric fields are {', '.join(fields)}")
            return [side], parts[2]
        raise ConfigError(f"--param {key}: a drive parameter is drive.freq (every AC-driven "
                          "membrane) or drive.I.<field> / drive.II.<field>")

    def value(self, key: str) -> float:
        """The scene's value of ``key``."""
        if self.is_drive(key):
            sides, name = self._drive_target(key)
            return float(getattr(self.scene.drive[sides[0]], name))
        parts = key.split(".")
        if parts[0] == "device" and len(parts) == 2:
            if not hasattr(self.scene.device, parts[1]):
                names = ", ".join(f.name for f in dataclasses.fields(self.scene.device))
                raise ConfigError(f"--param {key}: no such device field; allowed: {names}")
            return float(getattr(self.scene.device, parts[1]))
        if parts[0] == "effects" and len(parts) == 3:
            effect = next((e for e in self.scene.effects if e.name == parts[1]), None)
            if effect is None:
                raise ConfigError(f"--param {key}: the scene has no effect {parts[1]!r}; it has "
                                  f"{', '.join(self.scene.effect_names())}")
            if not hasattr(effect.params, parts[2]):
                names = ", ".join(f.name for f in dataclasses.fields(effect.params))
                raise ConfigError(f"--param {key}: effect {parts[1]} has no field {parts[2]!r}; "
                                  f"allowed: {names}")
            return float(getattr(effect.params, parts[2]))
        raise ConfigError(f"--param {key}: allowed are drive.freq, drive.I.<field>, "
                          "drive.II.<field>, device.<field>, effects.<effect>.<field>")

    @staticmethod
    def ac_sides(scene: scenes.Scene) -> list[int]:
        return [k for k, s in enumerate(scene.drive) if getattr(s, "freq", 0.0) > 0.0]

    def base_frequency(self, scene: scenes.Scene | None = None) -> float:
        scene = scene or self.scene
        freqs = {float(scene.drive[k].freq) for k in self.ac_sides(scene)}
        if not freqs:
            raise ConfigError(f"scene {scene.name!r}: no AC drive (drive.I/II need a cosine or "
                              "fixed_power signal with freq > 0): no periodic forcing")
        if len(freqs) > 1:
            raise ConfigError(f"scene {scene.name!r}: the membranes are driven at "
                              f"{sorted(freqs)} Hz; periodic orbits need one common drive frequency")
        return freqs.pop()

    # -- points
    def _scene_with(self, values: dict[str, float]) -> tuple[scenes.Scene, Model]:
        """The scene and model with the device and effect ``values`` set (a
        few recent ones kept: a corrector comes back to the same values)."""
        key = tuple(sorted((k, float(v)) for k, v in values.items() if not self.is_drive(k)))
        if key not in self._scenes:
            try:
                scene = scenes.with_overrides(self.scene, dict(key)) if key else self.scene
            except ConfigError as exc:
                raise OrbitFailure(f"parameter outside its allowed range ({exc})") from exc
            if len(self._scenes) >= MODELS_KEPT:
                self._scenes.pop(next(iter(self._scenes)))
            self._scenes[key] = (scene, scene.model())
        return self._scenes[key]

    def setup(self, values: dict[str, float]) -> Setup:
        """Model, inputs and drive period with ``values`` (key -> value) set."""
        model = self._scene_with(values)[1]
        scene = self.scene_at(values)
        signals = list(scene.drive)
        freq = {float(signals[k].freq) for k in self.ac_sides(scene) if signals[k].freq > 0}
        if len(freq) != 1:
            raise OrbitFailure(f"the drive has no single frequency ({sorted(freq)} Hz)")
        return Setup(model, model.make_inputs(signals), 1.0 / freq.pop())

    def scene_at(self, values: dict[str, float]) -> scenes.Scene:
        """The scene with ``values`` set (for brute-force runs)."""
        scene = self._scene_with(values)[0]
        signals = list(scene.drive)
        for key, value in values.items():
            if self.is_drive(key):
                sides, name = self._drive_target(key)
                for k in sides:
                    signals[k] = _replace_signal(signals[k], name, float(value), key)
        return dataclasses.replace(scene, drive=tuple(signals))


def _replace_signal(signal: Signal, name: str, value: float, key: str) -> Signal:
    try:
        return dataclasses.replace(signal, **{name: value})
    except ConfigError as exc:
        raise OrbitFailure(f"{key} = {value:.6g} is outside its allowed range ({exc})", value) from exc


# ---- the period map ---------------------------------------------------------------
@dataclasses.dataclass
class Flow:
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


def period_map(setup: Setup, y0: np.ndarray, t0: float, duration: float, steps: int,
               monodromy: bool = True, samples_per_period: int = 0) -> Flow:
    """Integrate the device from ``y(t0) = y0`` for ``duration`` seconds.

    The one function that steps the compiled model: dop853 with ``steps``
    fixed steps, so the map ``y0 -> y(t0 + duration)`` is a smooth function
    of ``y0`` and of the parameters, and its Jacobian (the monodromy matrix
    over a period) is taken by central differences of ``2 n`` perturbed
    trajectories, all ``2 n + 1`` in one ensemble call
    (``integrators.lanes``: each lane exactly as alone).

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
            if result.status in (guards.EVENT, guards.OUT_FULL):
                integs[i].invalidate()
            elif result.status == guards.FAILED:
                raise OrbitFailure("integration failed "
                                   f"({guards.NAMES.get(result.fail_reason, 'error')}) "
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
    return Flow(ends[0], jac, sampled)


def multipliers_of(monodromy: np.ndarray) -> np.ndarray:
    """Floquet multipliers (eigenvalues of the monodromy), largest modulus first."""
    mu = np.linalg.eigvals(monodromy)
    return mu[np.argsort(-np.abs(mu), kind="stable")]


def is_stable(mu: np.ndarray) -> bool:
    return bool(np.max(np.abs(mu)) < 1.0 - STABILITY_MARGIN)


# ---- shooting ------------------------------------------------------------------------
@dataclasses.dataclass
class Problem:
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

    def setup(self, p: float, extra: dict | None = None) -> Setup:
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
class Point:
    """One periodic orbit on a branch."""
    param: float
    X: np.ndarray                 # scaled segment states, stacked
    state: np.ndarray             # x0 at t = 0, SI
    multipliers: np.ndarray
    amplitude_m: tuple[float, float]
    period_s: float
    tangent: np.ndarray | None = None    # scaled (X, p) tangent
    special: str = ""             # bifurcation kind at a located point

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


def monodromy_of(mats: Sequence[np.ndarray]) -> np.ndarray:
    total = np.eye(mats[0].shape[0])
    for m in mats:
        total = m @ total
    return total


def _finish_point(problem: Problem, X: np.ndarray, p: float, mats, setup: Setup,
                  tangent=None) -> Point:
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
    return Point(p, X.copy(), x0, mu, amp, problem.multiple * setup.period, tangent)


def newton(problem: Problem, X: np.ndarray, p: float):
    """Shooting at a fixed parameter: Newton on the residual in ``X``."""
    for _ in range(NEWTON_MAX_ITER):
        R, J, mats, setup = problem.residual(X, p, True)
        dX = _solve(J, -R)
        X = X + dX
        if np.max(np.abs(dX)) < NEWTON_STEP_TOL and np.max(np.abs(R)) < 1e3 * NEWTON_RESIDUAL_TOL:
            R, J, mats, setup = problem.residual(X, p, True)
            return X, J, mats, setup
    raise OrbitFailure(f"shooting did not converge in {NEWTON_MAX_ITER} Newton iterations "
                       f"(residual {np.max(np.abs(R)):.3g} of 1 mm)", p)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    try:
        x = np.linalg.solve(A, b)
    except np.linalg.LinAlgError as exc:
        raise OrbitFailure("singular Jacobian") from exc
    if not np.all(np.isfinite(x)):
        raise OrbitFailure("singular Jacobian")
    return x


def _extended_jacobian(problem: Problem, X: np.ndarray, p: float, tangent: np.ndarray):
    """``(R, [[dR/dX, dR/dp], [tangent]], mats, setup)`` at ``(X, p)``."""
    R, J, mats, setup = problem.residual(X, p, True)
    A = np.zeros((len(X) + 1, len(X) + 1))
    A[:-1, :-1] = J
    A[:-1, -1] = problem.param_derivative(X, p)
    A[-1] = tangent
    return R, A, mats, setup


def corrector(problem: Problem, z_pred: np.ndarray, tangent: np.ndarray,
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
            R, A, mats, setup = _extended_jacobian(problem, X, p, tangent)
            refreshed += 1
        else:
            R = problem.residual(X, p, False)[0]
        dz = _solve(A, -np.append(R, tangent @ (z - z_pred)))
        z = z + dz
        size = float(np.max(np.abs(dz)))
        if size < NEWTON_STEP_TOL and float(np.max(np.abs(R))) < 1e3 * NEWTON_RESIDUAL_TOL:
            X, p = z[:-1], z[-1] * problem.p_scale
            R, A, mats, setup = _extended_jacobian(problem, X, p, tangent)
            return z, A, mats, setup, it + 1
        if it >= 1 and size > 0.5 * last:
            if refreshed >= 3 or (refreshed and it >= NEWTON_MAX_ITER):
                break      # not contracting even with fresh Jacobians: a smaller step will do better
            A = None       # the chord is too far off: recompute
        last = size
    raise OrbitFailure(f"pseudo-arclength corrector did not converge "
                       f"(last correction {size:.3g}, scaled)", z[-1] * problem.p_scale)


def tangent_of(A: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Unit tangent: null vector of the residual rows, oriented along ``previous``."""
    B = A.copy()
    B[-1] = previous
    rhs = np.zeros(len(previous))
    rhs[-1] = 1.0
    t = _solve(B, rhs)
    return t / np.linalg.norm(t)


# ---- test functions -------------------------------------------------------------------
def test_functions(point: Point) -> dict[str, float]:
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


def crossed(a: Point, b: Point) -> list[str]:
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


# ---- continuation ----------------------------------------------------------------------
@dataclasses.dataclass
class Branch:
    id: int
    period_multiple: int
    points: list[Point]
    origin: str = "brute-force start"
    stopped: str = ""
    end_param: float | None = None     # where a period-two branch rejoined period one
    problem: Problem | None = dataclasses.field(default=None, repr=False)

    def as_dict(self) -> dict:
        return {"id": self.id, "period_multiple": self.period_multiple, "origin": self.origin,
                "stopped": self.stopped, "points": [p.as_dict() for p in self.points]}


@dataclasses.dataclass
class Bifurcation:
    kind: str
    param: float
    branch: int
    amplitude_m: tuple[float, float]
    multipliers: np.ndarray
    state: np.ndarray
    point: Point

    def as_dict(self) -> dict:
        return {"kind": self.kind, "param": self.param, "branch": self.branch,
                "amplitude_m": list(self.amplitude_m),
                "multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
                "state": [float(x) for x in self.state]}


@dataclasses.dataclass
class Failure:
    reason: str
    where: float | None
    branch: int

    def as_dict(self) -> dict:
        return {"reason": self.reason, "param": self.where, "branch": self.branch}


@dataclasses.dataclass
class Options:
    """Continuation settings."""
    ds: float = DS_START
    ds_min: float = DS_MIN
    ds_max: float = DS_MAX
    max_points: int = 1000
    locate: bool = True
    switch: bool = True            # onto the period-two branch at a period doubling
    settle_s: float = 4.0          # brute-force run before shooting, s
    segments: int = 0              # 0: choose from the multipliers


def _segments_for(mu: np.ndarray, multiple: int) -> int:
    growth = max(1.0, float(np.max(np.abs(mu))))
    return max(1, min(8 * multiple, 1 + int(math.log(growth) / math.log(MAX_SEGMENT_GROWTH))))


def _resegment(problem: Problem, X: np.ndarray, k_new: int, p: float) -> np.ndarray:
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


def continue_branch(problem: Problem, start: Point, direction: float, p_range: tuple[float, float],
                    options: Options, branch_id: int, first_tangent: np.ndarray | None = None,
                    progress: Callable[[str], None] | None = None, origin: str = "",
                    rejoin_at: Sequence[float] = ()
                    ) -> tuple[Branch, list[Bifurcation], list[Failure]]:
    """Pseudo-arclength continuation from ``start`` (tangent towards
    increasing parameter when ``direction > 0``) until the parameter leaves
    ``p_range``, ``options.max_points`` points, or a failure (kept, with the
    reason and where). A period-two branch stops where it rejoins its
    period-one branch (at one of the period doublings ``rejoin_at``)."""
    lo, hi = min(p_range), max(p_range)
    branch = Branch(branch_id, problem.multiple, [start], origin or "brute-force start",
                    problem=problem)
    bifs: list[Bifurcation] = []
    fails: list[Failure] = []
    ds = options.ds
    z = np.append(start.X, start.param / problem.p_scale)
    guess = np.zeros(len(z))
    guess[-1] = direction
    _R, A, mats, setup = _extended_jacobian(problem, start.X, start.param, guess)
    if first_tangent is None:
        first_tangent = tangent_of(A, guess)
    tangent = first_tangent
    start.tangent = tangent
    current = start
    while len(branch.points) < options.max_points:
        try:
            z_new, A_new, mats, setup, iters = corrector(problem, z + ds * tangent, tangent,
                                                         chord=A)
            if np.linalg.norm(z_new - z) > MAX_CORRECTION * 2 * ds + 1e-12:
                raise OrbitFailure("corrected point jumped away from the prediction",
                                   z_new[-1] * problem.p_scale)
            new_tangent = tangent_of(A_new, tangent)
            if new_tangent @ tangent < 0.5:
                raise OrbitFailure("tangent turned by more than 60 degrees in one step",
                                   z_new[-1] * problem.p_scale)
            point = _finish_point(problem, z_new[:-1], z_new[-1] * problem.p_scale, mats, setup,
                                  new_tangent)
        except OrbitFailure as exc:
            ds *= 0.5
            if ds < options.ds_min:
                where = exc.where if exc.where is not None else current.param
                fails.append(Failure(f"step size below {options.ds_min:g}: {exc.reason}", where,
                                     branch_id))
                branch.stopped = f"failed: {exc.reason}"
                break
            continue
        rejoined = None
        kinds = crossed(current, point) if options.locate else []
        if problem.multiple > 1 and "fold" in kinds and \
                min(_halves_apart(problem, current), _halves_apart(problem, point)) < 4 * ds + REJOIN_TOL:
            # the period-two orbit shrinks onto a period-one orbit and comes
            # out as its copy shifted by one period: the branch point is a
            # period doubling of the period-one branch, not a fold
            near = [q for q in rejoin_at if abs(q - point.param) < 10 * ds * problem.p_scale]
            rejoined = min(near, key=lambda q: abs(q - point.param)) if near else point.param
            kinds = []
        for kind in kinds:
            located = locate(problem, current, point, z, tangent, ds, kind)
            if located is not None:
                located.special = kind
                bifs.append(Bifurcation(kind, located.param, branch_id, located.amplitude_m,
                                        located.multipliers, located.state, located))
                branch.points.append(located)
                if progress:
                    progress(f"branch {branch_id}: {kind} at {located.param:.6g}")
        if rejoined is not None:
            branch.stopped = (f"rejoined the period-{problem.multiple // 2} branch at its period "
                              f"doubling at {rejoined:.6g}")
            branch.end_param = rejoined
            break
        branch.points.append(point)
        z, tangent, current, A = z_new, new_tangent, point, A_new
        # keep the segment count matched to the multipliers' growth
        if options.segments == 0:
            want = _segments_for(point.multipliers, problem.multiple)
            if want > problem.segments:
                X = _resegment(problem, point.X, want, point.param)
                problem.segments = want
                z = np.append(X, point.param / problem.p_scale)
                n = len(point.state)
                guess = np.zeros(len(z))
                guess[:n] = tangent[:n]
                guess[-1] = tangent[-1]
                _R, A, _mats, _setup = _extended_jacobian(problem, X, point.param, guess)
                tangent = tangent_of(A, guess)
        if not lo <= point.param <= hi:
            branch.stopped = f"left the range at {point.param:.6g}"
            break
        if iters <= FAST_CONVERGENCE:
            ds = min(options.ds_max, ds * 1.5)
        elif iters > SLOW_CONVERGENCE:
            ds *= 0.7
    else:
        branch.stopped = f"reached {options.max_points} points"
    return branch, bifs, fails


def _halves_apart(problem: Problem, point: Point) -> float:
    """Scaled distance between the state of a period-two orbit at t = 0 and
    one drive period later (0 on a period-one orbit)."""
    setup = problem.setup(point.param)
    scale = problem.x_scale(setup.model)
    flow = period_map(setup, point.state, 0.0, setup.period, problem.steps_per_period, False)
    return float(np.max(np.abs(flow.y_end - point.state) / scale))


def locate(problem: Problem, a: Point, b: Point, z_a: np.ndarray, tangent_a: np.ndarray,
           ds_b: float, kind: str) -> Point | None:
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
            z, A, mats, setup, _ = corrector(problem, z_a + s * tangent_a, tangent_a)
            t = tangent_of(A, tangent_a)
            best = _finish_point(problem, z[:-1], z[-1] * problem.p_scale, mats, setup, t)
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


# ---- from a brute-force run to a branch --------------------------------------------------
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


def start_orbit(problem: Problem, p: float, settle_s: float, segments: int = 0) -> Point:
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
    want = segments or _segments_for(mu, problem.multiple)
    if want > 1:
        problem.segments = want
        X, _J, mats, setup = newton(problem, _resegment(problem, X[:n], want, p), p)
    return _finish_point(problem, X, p, mats, setup)


def switch_to_period_two(problem: Problem, bif: Bifurcation, p_range, options: Options,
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
    X = _resegment(doubled, x0, doubled.segments, point.param)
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
        z, A, mats, setup2, _ = corrector(doubled, z0 + ds * direction, direction)
        t = tangent_of(A, direction)
        first = _finish_point(doubled, z[:-1], z[-1] * problem.p_scale, mats, setup2, t)
    except OrbitFailure as exc:
        return None, [], [Failure(f"branch switch at the period doubling failed: {exc.reason}",
                                  point.param, branch_id)]
    return continue_branch(doubled, first, 0.0, p_range, options, branch_id, t, progress,
                           origin=f"period doubling at {point.param:.6g} on branch {bif.branch}",
                           rejoin_at=rejoin_at)


@dataclasses.dataclass
class Result:
    key: str
    branches: list[Branch]
    bifurcations: list[Bifurcation]
    failures: list[Failure]
    curves: list[dict] = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict:
        return {"param_key": self.key,
                "branches": [b.as_dict() for b in self.branches],
                "bifurcations": [b.as_dict() for b in self.bifurcations],
                "failures": [f.as_dict() for f in self.failures],
                "curves": self.curves}


def compute(space: ParameterSpace, key: str, p_from: float, p_to: float,
            options: Options | None = None, fixed: dict | None = None,
            progress: Callable[[str], None] | None = None) -> Result:
    """Branches of periodic orbits in ``key`` over ``[p_from, p_to]``: the
    orbit a brute-force run settles to at ``p_from``, continued towards
    ``p_to`` through folds, and the period-two branches born at its period
    doublings."""
    options = options or Options()
    space.value(key)
    if p_from == p_to:
        raise ConfigError(f"--from/--to = {p_from!r}: need two different values")
    scale = abs(p_to - p_from)
    problem = Problem(space, key, scale, fixed=dict(fixed or {}))
    problem.steps_per_period = _steps_per_period(space, key, (p_from, p_to), problem.fixed)
    result = Result(key, [], [], [])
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


def _steps_per_period(space: ParameterSpace, key: str, p_range, fixed: dict) -> int:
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


# ---- two-parameter continuation ---------------------------------------------------------
def follow_bifurcations(result: Result, kind: str, key2: str, to2: float, options: Options,
                        progress: Callable[[str], None] | None = None) -> list[dict]:
    """Follow every bifurcation of ``kind`` in ``result`` in ``key2``
    towards ``to2`` (see :func:`follow_curve`); the curves are added to
    ``result.curves`` and returned."""
    curves = []
    for bif in [b for b in result.bifurcations if b.kind == kind]:
        problem = result.branches[bif.branch].problem
        if progress:
            progress(f"following the {bif.kind} at {bif.param:.6g} in {key2} towards {to2:g}")
        curve = follow_curve(problem, bif, key2, to2, options, progress)
        curve["start"] = {"param": bif.param, "branch": bif.branch}
        curves.append(curve)
    result.curves += curves
    return curves


#: central-difference step (scaled) of the Jacobian of a bifurcation curve's
#: system: larger than FD_STATE, because that system holds the monodromy,
#: itself a difference quotient
FD_CURVE = 1e-4
#: bifurcation kind -> the multiplier that sits on the unit circle
CURVE_MULTIPLIER = {"fold": 1.0, "period_doubling": -1.0}


@dataclasses.dataclass
class CurveSystem:
    """Periodic orbit plus the condition that ``M - sigma I`` is singular
    (``sigma = 1``: fold, ``-1``: period doubling), in two parameters, by a
    bordered test function (minimally augmented system)."""
    problem: Problem
    key2: str
    p2_scale: float
    sigma: float
    b: np.ndarray = None
    c: np.ndarray = None

    def _split(self, z):
        n = len(z) - 2
        return z[:n], z[n] * self.problem.p_scale, z[n + 1] * self.p2_scale

    def evaluate(self, z: np.ndarray):
        """``(G, scaled monodromy, mats, setup)`` at ``z = (x, p1, p2)`` scaled."""
        X, p1, p2 = self._split(z)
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
        g = _solve(B, rhs)[n]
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


def follow_curve(problem: Problem, bif: Bifurcation, key2: str, to2: float,
                 options: Options, progress: Callable[[str], None] | None = None) -> dict:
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
    system = CurveSystem(single, key2, abs(to2 - p2_0), CURVE_MULTIPLIER[bif.kind])
    n = len(bif.state)
    scale0 = single.x_scale(single.setup(bif.param, {key2: p2_0}).model)
    z = np.concatenate([bif.state / scale0, [bif.param / single.p_scale, p2_0 / system.p2_scale]])
    curve = {"kind": bif.kind, "params": [problem.key, key2], "points": [], "stopped": ""}
    lo, hi = min(p2_0, to2), max(p2_0, to2)

    def record(z, M, setup):
        X, p1, p2 = system._split(z)
        point = _finish_point(single, X, p1, [M * scale0[:, None] / scale0[None, :]], setup)
        curve["points"].append({"param": p1, "param2": p2, "amplitude_m": list(point.amplitude_m),
                                "multipliers": [[float(m.real), float(m.imag)]
                                                for m in point.multipliers]})

    def correct(z_pred, tangent):
        z = z_pred.copy()
        for it in range(NEWTON_MAX_ITER):
            G, _M, _mats, _setup = system.evaluate(z)
            D = system.jacobian(z)
            A = np.vstack([D, tangent])
            dz = _solve(A, -np.append(G, tangent @ (z - z_pred)))
            z = z + dz
            if np.max(np.abs(dz)) < 1e3 * NEWTON_STEP_TOL:
                G, M, _mats, setup = system.evaluate(z)
                return z, np.vstack([system.jacobian(z), tangent]), M, setup, it + 1
        raise OrbitFailure("bifurcation-curve corrector did not converge",
                           z[-1] * system.p2_scale)

    try:
        # first refine the start on the curve at the fixed second parameter
        guess = np.zeros(len(z))
        guess[-1] = 1.0
        z, A, M, setup, _ = correct(z, guess)
        system.border(M - system.sigma * np.eye(n))
        guess = np.zeros(len(z))
        guess[-1] = 1.0 if to2 > p2_0 else -1.0
        tangent = tangent_of(A, guess)
    except OrbitFailure as exc:
        curve["stopped"] = f"failed at the start: {exc.reason}"
        return curve
    record(z, M, setup)
    ds = options.ds
    while len(curve["points"]) < options.max_points:
        try:
            z_new, A, M, setup, iters = correct(z + ds * tangent, tangent)
            new_tangent = tangent_of(A, tangent)
            if new_tangent @ tangent < 0.5:
                raise OrbitFailure("tangent turned by more than 60 degrees in one step")
        except OrbitFailure as exc:
            ds *= 0.5
            if ds < options.ds_min:
                curve["stopped"] = f"failed: {exc.reason} near {key2} = {z[-1] * system.p2_scale:.6g}"
                break
            continue
        z, tangent = z_new, new_tangent
        system.border(M - system.sigma * np.eye(n))
        record(z, M, setup)
        if progress and len(curve["points"]) % 10 == 0:
            last = curve["points"][-1]
            progress(f"{bif.kind} curve: {problem.key} = {last['param']:.6g}, "
                     f"{key2} = {last['param2']:.6g}")
        p2 = z[-1] * system.p2_scale
        if not lo - 1e-9 * system.p2_scale <= p2 <= hi + 1e-9 * system.p2_scale:
            curve["stopped"] = f"{key2} left the range at {p2:.6g}"
            break
        ds = min(options.ds_max, ds * 1.5) if iters <= 3 else (ds * 0.7 if iters > 5 else ds)
    else:
        curve["stopped"] = f"reached {options.max_points} points"
    values = [pt["param2"] for pt in curve["points"]]
    if values:
        curve["param2_min"] = min(values)
        curve["param2_max"] = max(values)
    return curve
