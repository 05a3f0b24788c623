"""The digital twin: follow a device from its commands and laser readings.

A :class:`Twin` estimates the state of a device (magnet positions and
velocities) and chosen parameters (``device.gap``,
``effects.viscosity.eta``, ...) with their uncertainty, continuously, by an
ensemble Kalman filter. Its members are the lanes of one
:class:`~mcdea_sim.ensemble.Ensemble`: each lane is the scene's device with
its own parameter values (written into its input array, no compile) and
its own state, and all of them are advanced together, one compiled call per
update.

Every ``update_period`` seconds (an update window ``(t_prev, t]``):

1. **forecast**: each member's parameters take a random-walk step (in
   log space, relative standard deviation ``walk`` per square root of a
   second, set per parameter; multiplied by ``boost`` while the innovations
   exceed their bound, so that a device that changed is followed fast and a
   steady one is estimated tightly) and its velocities one of
   ``velocity_noise`` (model error); the commands of the window are given to
   every lane as one piecewise-linear table (no cut per command), and the
   ensemble advances to ``t`` (the members integrate with ``taylor`` where
   the scene's effects are smooth, see :func:`members_integration`);
2. **predicted readings**: each member's laser readings at the times of the
   window's readings (cubic Hermite interpolation of its samples, which
   carry positions and velocities: exact at the sample times, error
   ``O(h^4)`` between them);
3. **analysis**: the ensemble transform Kalman filter (ETKF, Hunt, Kostelich
   and Szunyogh, Physica D 230, 2007), asynchronous: the members' states at
   ``t`` and parameters are updated with every reading of the window
   through their ensemble covariance with the predicted readings (for a
   linear model this is the Kalman filter; ``tests/test_twin.py`` compares
   it with a textbook one);
4. **innovation statistics**: the normalised innovation squared
   ``NIS = d^T S^-1 d`` (``d``: readings minus the mean prediction, ``S``:
   the ensemble's prediction covariance plus the laser noise), which for a
   device that matches its twin is chi-square with as many degrees of
   freedom as readings; the bound is its ``1 - alpha`` quantile. Summed over
   the last ``window`` seconds, it decides :class:`Health`.

Readings that are not finite (REP 117: ``-Inf`` too close, ``+Inf`` too far,
``NaN`` invalid), late (their window was already assimilated), duplicated
or out of order are counted (:attr:`Twin.counts`); late and bad ones are
dropped, out-of-order ones used. A command that arrives after its window
was assimilated is applied at the start of the next one (counted).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
import threadpoolctl

from .. import codes, scenes
from ..changes import ParameterSlots, check_key, current_value
from ..ensemble import Ensemble
from ..params import ConfigError, Params, param
from ..scenes import Scene
from ..sensor import SIGN
from ..signals import U_ENABLED, U_PARAMETERS, U_SIDE, Constant, Piecewise

#: laser noise assumed at least this, m (a noise-free recording would make
#: the laser covariance singular)
MIN_NOISE_STD = 1e-7
#: default bounds of a parameter: this factor either side of its start
#: (within the range its field allows)
BOUND_FACTOR = 3.0
#: guard events of members that mean the device failed (ERROR)
FAULT_EVENTS = ("breakdown", "step_failed", "gent_lock", "magnet_contact")
#: a step command becomes a ramp this short, s (the members' input stays
#: continuous; the adaptive step shrinks over it as over a jump); knots of
#: the command model are at least this far apart (a command late or out of
#: order is put after the last knot by this much: a segment of a few ulp
#: with a voltage change across it is a slope of 1e20 V/s, whose Taylor
#: series wrecked the members' state)
JUMP_S = 1e-6
#: the estimates steady (within drift / 4) this long while the device
#: matches are the new reference a drift is measured from, s
REFERENCE_S = 10.0
#: an update whose NIS exceeds this many times its degrees of freedom (the
#: readings far outside what the ensemble predicts: a change, a bad start)
#: is damped: the laser variance scaled up so the NIS would be this, so the
#: linear update does not overshoot (the NIS reported is the undamped one)
ROBUST_NIS = 4.0
#: the laser noise is estimated from third differences: a first estimate
#: from this many, the final one from NOISE_SAMPLES (about 0.5 s of both
#: lasers at 1 kHz: a 3 % standard error)
MIN_NOISE_SAMPLES = 40
NOISE_SAMPLES = 1000
#: joining a moving device: its state from this many last readings of a laser
JOIN_READINGS = 6
#: and the members' velocities spread this much about the fit, m/s
JOIN_VELOCITY_SPREAD = 0.02
#: the scene's drive before the first command is sampled this often, s
DRIVE_KNOT_S = 1e-4
#: health levels (diagnostic_msgs/DiagnosticStatus values)
OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
#: innovation ratio above which the twin has lost the device (ERROR)
LOST_RATIO = 100.0

#: the members' integration methods a twin may choose (``TwinSettings.method``)
MEMBER_METHODS = ("auto", "taylor", "dop853", "scene")

#: the series order of ``taylor`` members (unless the scene sets one): at the
#: members' tolerances fewer, longer steps than the order from rtol (8 at
#: 1e-6) for about the same cost each
TAYLOR_ORDER = 12

#: units of parameters in messages, by field name (SI)
UNITS = {"eta": "Pa s", "gap": "m", "mass": "kg", "shear_modulus": "Pa", "k": "N m^z",
         "magnet_radius": "m", "frame_radius": "m", "thickness": "m"}


@dataclasses.dataclass(frozen=True)
class TwinSettings(Params):
    """How the twin filters (every field checked when built)."""
    section = "twin"
    members: int = param(32, "-", "ensemble members (lanes of one ensemble)", 2, 4096)
    update_period: float = param(0.05, "s", "time between filter updates", 1e-4, 1.0)
    spread: float = param(0.1, "-", "initial relative standard deviation of each parameter",
                          0.0, 2.0)
    walk: float = param(0.002, "1/sqrt(s)",
                        "relative random walk of each parameter, std per sqrt(s)", 0.0, 10.0)
    boost: float = param(20.0, "-", "factor on the random walk while the innovations exceed "
                                    "their bound", 1.0, 1e4)
    position_spread: float = param(2e-5, "m", "initial std of the magnet positions", 0.0, 0.01)
    velocity_spread: float = param(2e-3, "m/s", "initial std of the magnet velocities", 0.0, 10.0)
    velocity_noise: float = param(2e-3, "m/s/sqrt(s)",
                                  "random walk of the magnet velocities (model error)", 0.0, 10.0)
    noise_std: float = param(0.0, "m", "laser noise assumed (0: the scene's sensor.noise_std)",
                             0.0, 0.01)
    inflation: float = param(1.0, "-", "multiplicative inflation of the prior covariance",
                             1.0, 10.0)
    alpha: float = param(1e-5, "-", "false-alarm probability of each chi-square bound",
                         0.0, 0.5, low_open=True)
    window: float = param(0.5, "s", "innovation statistics are summed over this long", 0.0, 100.0,
                          low_open=True)
    warn_after: float = param(0.25, "s", "innovations above their bound this long: WARN",
                              0.0, 1e4)
    clear_after: float = param(2.0, "s", "innovations within their bound and estimates steady "
                                         "this long: OK again", 0.0, 1e4)
    drift: float = param(0.05, "-", "an estimate this far (relative) from where it settled is a "
                                    "WARN (0: only the innovations)", 0.0, 10.0)
    start_grace: float = param(1.0, "s", "the health is not judged this long after the start "
                                         "(the filter converging)", 0.0, 1e4)
    silence_after: float = param(1.0, "s", "no readings for this long: WARN", 0.0, 1e4,
                                 low_open=True)
    seed: int = param(0, "-", "random seed of the ensemble", 0, 2**32 - 1)
    threads: int = param(1, "-", "threads of the ensemble's compiled loop (0: numba's default, "
                                 "one per core)", 0, 1024)
    join: bool = param(False, None, "start the members' state from the first readings (a "
                                    "device already moving) instead of the scene's initial state")
    dense_interval: float = param(0.005, "s", "a command this soon after the previous one is "
                                              "a sample of a stream (else a step)", 0.0, 10.0)
    model_error_std: float = param(0.0, "m", "model error added to the laser noise (commands "
                                             "timed by their arrival: DDS jitter)", 0.0, 0.01)
    method: str = param("auto", "", "the members' integration method (auto: taylor when every "
                                    "effect of the scene is smooth and the scene integrates with "
                                    "dop853, else the scene's; scene: the scene's own)",
                        choices=MEMBER_METHODS)
    rtol: float = param(1e-6, "-", "relative tolerance of the members' adaptive steps (0: the "
                                   "scene's)", 0.0, 1.0)
    atol: float = param(1e-9, "m", "absolute tolerance of the members' adaptive steps (0: the "
                                    "scene's)", 0.0, 1.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.join, bool):
            raise ConfigError(f"twin.join = {self.join!r}: allowed values are true, false")
        for name in ("members", "seed", "threads"):
            value = getattr(self, name)
            if value != int(value):
                raise ConfigError(f"twin.{name} = {value!r}: expected a whole number")
            object.__setattr__(self, name, int(value))


def parse_keys(text: str | Sequence[str]) -> list[str]:
    """``KEY[,KEY...]`` -> keys (one line of error for none or a repeat)."""
    keys = [k.strip() for k in (text.split(",") if isinstance(text, str) else text)]
    keys = [k for k in keys if k]
    if not keys:
        raise ConfigError("--params: name at least one parameter, e.g. device.gap")
    if len(set(keys)) != len(keys):
        raise ConfigError(f"--params {','.join(keys)}: a parameter is named twice")
    return keys


def parse_per_key(items: Sequence[str] | None, keys: Sequence[str], what: str) -> dict[str, float]:
    """``KEY=VALUE`` items (``--walk``, ``--spread``) -> mapping, keys among ``keys``."""
    out = {}
    for item in items or []:
        for part in item.split(","):
            key, sep, raw = part.partition("=")
            key = key.strip()
            if not sep or key not in keys:
                raise ConfigError(f"{what} {part!r}: expected KEY=VALUE with KEY one of --params "
                                  f"({', '.join(keys)})")
            try:
                value = float(raw)
            except ValueError:
                raise ConfigError(f"{what} {part!r}: {raw!r} is not a number") from None
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{what} {part!r}: expected a number >= 0")
            out[key] = value
    return out


# ---- the filter's algebra -------------------------------------------------------
@dataclasses.dataclass
class Analysis:
    """What one ETKF analysis found."""
    ensemble: np.ndarray      # (n, N) analysis ensemble
    innovation: np.ndarray    # (p,) readings minus the mean prediction
    nis: float                # normalised innovation squared
    dof: int                  # degrees of freedom (readings)


def etkf(X: np.ndarray, Y: np.ndarray, observed: np.ndarray, noise_var: np.ndarray | float,
         inflation: float = 1.0) -> Analysis:
    """One ensemble transform Kalman filter analysis (Hunt et al. 2007).

    Parameters
    ----------
    X:
        Prior ensemble, ``(n, N)``: one column per member (any vector: state
        and parameters).
    Y:
        The members' predicted observations, ``(p, N)``.
    observed:
        The observations, ``(p,)``.
    noise_var:
        Observation noise variances (diagonal ``R``), scalar or ``(p,)``.
    inflation:
        Multiplicative inflation ``rho`` of the prior covariance.

    Returns the analysis ensemble (mean and anomalies as the Kalman filter
    updates a Gaussian with the ensemble's mean and ``rho`` times its
    covariance) and the innovation statistics with ``S = rho Yc Yc^T /
    (N - 1) + R``.
    """
    n_members = X.shape[1]
    x_mean = X.mean(axis=1)
    A = X - x_mean[:, None]
    y_mean = Y.mean(axis=1)
    B = Y - y_mean[:, None]
    d = np.asarray(observed, dtype=float) - y_mean
    r_inv = 1.0 / np.broadcast_to(np.asarray(noise_var, dtype=float), d.shape)
    C = B.T * r_inv                                   # (N, p): Yc^T R^-1
    M = (n_members - 1) / inflation * np.eye(n_members) + C @ B
    w, V = np.linalg.eigh(M)
    w = np.maximum(w, 1e-300)
    Cd = C @ d
    VtCd = V.T @ Cd
    w_mean = V @ (VtCd / w)
    transform = (V * np.sqrt((n_members - 1) / w)) @ V.T
    X_new = x_mean[:, None] + A @ (w_mean[:, None] + transform)
    nis = float(d @ (r_inv * d) - VtCd @ (VtCd / w))
    return Analysis(X_new, d, nis, int(d.shape[0]))


_CHI2_CACHE: dict[tuple[int, float], float] = {}


def chi2_bound(dof: int, alpha: float) -> float:
    """The ``1 - alpha`` quantile of chi-square with ``dof`` degrees of freedom."""
    key = (int(dof), float(alpha))
    if key not in _CHI2_CACHE:
        from scipy.special import chdtri
        _CHI2_CACHE[key] = float(chdtri(dof, alpha)) if dof > 0 else 0.0
        if len(_CHI2_CACHE) > 4096:
            _CHI2_CACHE.clear()
    return _CHI2_CACHE[key]


def hermite(t: np.ndarray, d: np.ndarray, v: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of positions ``d`` with slopes ``v`` at
    increasing times ``t`` (last axis), evaluated at ``at`` (inside
    ``[t[0], t[-1]]``); ``d``, ``v``: ``(..., K)``."""
    j = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    t0, t1 = t[j], t[j + 1]
    h = t1 - t0
    s = (at - t0) / h
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    return (h00 * d[..., j] + h10 * h * v[..., j] + h01 * d[..., j + 1] + h11 * h * v[..., j + 1])


# ---- results ------------------------------------------------------------------
@dataclasses.dataclass
class TwinUpdate:
    """What one update of the twin found (times in s of the twin's time line)."""
    t: float
    keys: list[str]
    mean: np.ndarray              # parameter estimates (SI)
    std: np.ndarray               # their standard deviations
    state_mean: np.ndarray        # d_I, d_II, v_I, v_II, ... at t
    state_std: np.ndarray
    readings: int                 # readings assimilated
    nis: float
    dof: int
    bound: float                  # chi-square bound of this update's NIS
    window_ratio: float           # NIS summed over the window / its bound (> 1: exceeded)
    predicted: list[tuple[float, float, float] | None]   # per laser: (t, mean m, std m) of the last reading
    measured: list[tuple[float, float] | None]           # per laser: (t, m) of the last reading
    rms_innovation: float         # m
    level: int
    message: str
    member_events: dict[str, int]

    def as_dict(self) -> dict:
        return {"t": self.t, "estimates": {k: {"mean": float(m), "std": float(s)}
                                           for k, m, s in zip(self.keys, self.mean, self.std)},
                "state": {"mean": self.state_mean.tolist(), "std": self.state_std.tolist()},
                "readings": self.readings, "nis": self.nis, "dof": self.dof,
                "nis_bound": self.bound, "window_ratio": self.window_ratio,
                "rms_innovation_m": self.rms_innovation,
                "predicted": [None if p is None else {"t": p[0], "range_m": p[1], "std_m": p[2]}
                              for p in self.predicted],
                "level": LEVEL_NAMES[self.level], "message": self.message,
                "member_events": self.member_events}


def describe_value(key: str, value: float) -> str:
    """``550 Pa s``, ``1.35 mm``: a parameter value for a person."""
    unit = UNITS.get(key.rsplit(".", 1)[-1], "")
    if unit == "m":
        return f"{value * 1e3:.4g} mm"
    return f"{value:.4g} {unit}".rstrip()


class Health:
    """OK / WARN / ERROR of a twin from its updates.

    WARN (an episode) when the innovations summed over ``window`` exceed
    their chi-square bound for longer than ``warn_after``, or when an
    estimate has moved by more than ``drift`` (relative, and three standard
    deviations) from where it settled; the message says which estimates
    moved since the episode began ("effects.viscosity.eta moved from
    550 Pa s to 470 Pa s in 1.2 s"). The episode ends, OK again, once the
    innovations have been within their bound and every estimate steady
    (within ``drift`` / 4) for ``clear_after``; where they settled is then
    the new reference. WARN too when no usable readings came for
    ``silence_after``. ERROR when most members report a fault event
    (breakdown, failed step) or the innovations exceed :data:`LOST_RATIO`
    times their bound for ``warn_after``. Nothing is judged during
    ``start_grace`` (the filter converging)."""

    def __init__(self, settings: TwinSettings, keys: Sequence[str]) -> None:
        self.settings = settings
        self.keys = list(keys)
        self.history: collections.deque = collections.deque()   # (t, nis, dof)
        self.means: collections.deque = collections.deque()     # (t, mean) over clear_after
        self.exceed_since: float | None = None
        self.within_since: float | None = None
        self.lost_since: float | None = None
        #: the estimates where the device last settled: (t, mean, std)
        self.reference: tuple[float, np.ndarray, np.ndarray] | None = None
        #: the WARN episode under way: its start and the reference it began from
        self.episode: tuple[float, tuple[float, np.ndarray, np.ndarray]] | None = None
        self.level = OK
        self.message = "starting"
        self.last_change = ""
        self.warnings = 0
        self.errors = 0
        self.exceeding = False
        self.start: float | None = None
        self._next_reference = -math.inf
        self._nis_sum = 0.0
        self._dof_sum = 0

    @property
    def boosting(self) -> bool:
        """Whether the parameters' walk is boosted: while the innovations
        exceed their bound (the device no longer matches)."""
        return self.exceeding

    def ratio(self) -> float:
        """The NIS summed over the window divided by its chi-square bound."""
        bound = chi2_bound(self._dof_sum, self.settings.alpha) if self._dof_sum else 0.0
        return self._nis_sum / bound if bound > 0 else 0.0

    def observe(self, t: float, nis: float, dof: int, mean: np.ndarray, std: np.ndarray,
                fault: str | None, silent_for: float) -> tuple[int, str]:
        s = self.settings
        if dof:
            self.history.append((t, nis, dof))
            self._nis_sum += nis
            self._dof_sum += dof
        while self.history and self.history[0][0] <= t - s.window:
            _, old_nis, old_dof = self.history.popleft()
            self._nis_sum -= old_nis
            self._dof_sum -= old_dof
        if not self.history:
            self._nis_sum, self._dof_sum = 0.0, 0
        self.means.append((t, mean.copy(), std.copy()))
        while self.means and self.means[0][0] < t - max(s.clear_after, REFERENCE_S):
            self.means.popleft()
        ratio = self.ratio()
        if self.start is None:
            self.start = t
        if t - self.start < s.start_grace:   # converging: not judged yet
            self.history.clear()
            self._nis_sum, self._dof_sum = 0.0, 0
            self.reference = (t, mean.copy(), std.copy())
            self.level, self.message = (ERROR, fault) if fault else (
                OK, f"converging ({t - self.start:.2f} s)")
            return self.level, self.message
        self.exceeding = ratio > 1.0
        if self.exceeding:
            self.exceed_since = t if self.exceed_since is None else self.exceed_since
            self.within_since = None
        else:
            self.exceed_since = None
            self.within_since = t if self.within_since is None else self.within_since
        innovations = self.exceed_since is not None and t - self.exceed_since >= s.warn_after
        drifted = self._drifted(mean, std)
        if self.episode is None and (innovations or drifted):
            self.episode = (t, self.reference or (t, mean.copy(), std.copy()))
        level, message = OK, f"matching (innovations {ratio:.2f} of their bound)"
        if self.episode is not None:
            moved = self.moved(t, mean, std)
            if "moved from" in moved:
                self.last_change = moved
            steady = (not self.exceeding and self.within_since is not None
                      and t - self.within_since >= s.clear_after
                      and self._steady(t, s.clear_after))
            if steady:
                self.episode = None
                self.reference = (t, mean.copy(), std.copy())
            else:
                level = WARN
                if self.exceeding:
                    message = (f"innovations above their bound for {t - self.exceed_since:.2f} s "
                               f"({ratio:.1f} of it): {moved}")
                elif drifted:
                    message = f"estimates moved: {moved}"
                else:
                    message = f"settling after a change: {moved}"
        if (self.episode is None and not self.exceeding and t >= self._next_reference
                and self._steady(t, REFERENCE_S)):
            # settled for a while: where the estimates are is the reference
            self.reference = (t, mean.copy(), std.copy())
            self._next_reference = t + 1.0
        if level == OK and self.last_change:
            message += f"; last change: {self.last_change}"
        if silent_for >= s.silence_after:
            level, message = WARN, f"no usable readings for {silent_for:.1f} s"
        if ratio > LOST_RATIO:
            self.lost_since = t if self.lost_since is None else self.lost_since
        else:
            self.lost_since = None
        if self.lost_since is not None and t - self.lost_since >= s.warn_after:
            level, message = ERROR, (f"lost the device: innovations {ratio:.0f} times their "
                                     "bound")
        if fault:
            level, message = ERROR, fault
        if level == WARN and self.level != WARN:
            self.warnings += 1
        if level == ERROR and self.level != ERROR:
            self.errors += 1
        self.level, self.message = level, message
        return level, message

    def _drifted(self, mean: np.ndarray, std: np.ndarray) -> bool:
        """An estimate more than ``drift`` (and 3 std) from the reference."""
        if self.reference is None or self.settings.drift <= 0:
            return False
        _, ref, ref_std = self.reference
        change = np.abs(mean - ref)
        return bool(np.any((change > self.settings.drift * np.abs(ref))
                           & (change > 3.0 * np.hypot(std, ref_std))))

    def _steady(self, t: float, span: float) -> bool:
        """Every estimate within ``drift`` / 4 of where it is now over the
        last ``span`` s."""
        if not self.means or t - self.means[0][0] < 0.9 * span:
            return False
        now = self.means[-1][1]
        recent = np.array([m for when, m, _ in self.means if when >= t - span])
        spread = np.max(np.abs(recent - now), axis=0)
        return bool(np.all(spread <= max(self.settings.drift, 1e-3) / 4 * np.abs(now)))

    def moved(self, t: float, mean: np.ndarray, std: np.ndarray) -> str:
        """Which estimates moved since the episode began (more than three
        combined standard deviations)."""
        if self.episode is None:
            return "no estimate has moved"
        began, (_, mean0, std0) = self.episode
        parts = []
        for i, key in enumerate(self.keys):
            change = mean[i] - mean0[i]
            if abs(change) > 3.0 * math.hypot(std[i], std0[i]):
                parts.append(f"{key} moved from {describe_value(key, mean0[i])} to "
                             f"{describe_value(key, mean[i])} in {t - began:.1f} s")
        if not parts:
            return ("no estimated parameter has moved (" + ", ".join(self.keys)
                    + "): the change is elsewhere")
        return "; ".join(parts)


# ---- the twin -------------------------------------------------------------------
def share_signal(lanes: Sequence, side: int, signal) -> None:
    """``lane.set_signal(side, signal)`` for every lane of one model: the
    signal encoded once (by the first lane) and its input array copied to
    the others, each keeping its own latched flags and parameter values as
    :meth:`~mcdea_sim.simulator.Simulator.set_signal` keeps them (encoding
    a command table per lane cost more than the members' integration at a
    1 kHz command stream)."""
    first = lanes[0]
    first.set_signal(side, signal)
    n = len(first.model.parameter_names)
    parameters = slice(U_PARAMETERS, U_PARAMETERS + n)
    for lane in lanes[1:]:
        if lane.model is not first.model or len(lane.inputs) < U_PARAMETERS + n:
            lane.set_signal(side, signal)
            continue
        lane.signals[side] = signal
        inputs = first.inputs.copy()
        for k in (0, 1):
            keep = slice(k * U_SIDE + U_ENABLED, (k + 1) * U_SIDE)
            inputs[keep] = lane.inputs[keep]
        inputs[parameters] = lane.inputs[parameters]
        lane.inputs = inputs
        lane.integrator.invalidate()


def taylor_capable(scene: Scene) -> bool:
    """Whether every effect of ``scene`` is a smooth function of the state
    (the ``taylor`` method has their series: not ``contact``,
    ``tension_only``, ``amplifier``)."""
    try:
        scenes.with_overrides(scene, {"integrator.method": "taylor"}).simulator(1e-3)
    except ConfigError:
        return False
    return True


def members_integration(scene: Scene, settings: TwinSettings) -> Scene:
    """``scene`` with the members' integration method of ``settings.method``:
    ``taylor``, ``dop853``, the scene's own (``scene``), or ``auto``:
    ``taylor`` when the scene integrates with adaptive ``dop853`` (the
    default) and all its effects are smooth, else the scene's own. A
    ``taylor`` the scene's effects do not allow is one line of error."""
    method, spec = settings.method, scene.integrator
    if method == "scene":
        return scene
    if method == "auto":
        if not (spec.method == "dop853" and spec.is_adaptive and taylor_capable(scene)):
            return scene
        method = "taylor"
    overrides: dict[str, object] = {}
    if method != spec.method or not spec.is_adaptive:
        overrides = {"integrator.method": method, "integrator.adaptive": True}
    if method == "taylor" and not spec.order:
        overrides["integrator.order"] = TAYLOR_ORDER
    if not overrides:
        return scene
    try:
        out = scenes.with_overrides(scene, overrides)
        if method == "taylor":
            out.simulator(1e-3)   # the effects' series, or the error naming what has none
    except ConfigError as exc:
        raise ConfigError(f"twin.method = {method!r}: {exc}") from None
    return out


class Twin:
    """An ensemble Kalman filter that follows one device.

    Parameters
    ----------
    scene:
        The device model (its drive is what the device gets until the first
        command; scheduled changes are left out: the twin does not know them).
    keys:
        Parameters to estimate (``device.FIELD``, ``effects.EFFECT.FIELD``).
    settings:
        How to filter (:class:`TwinSettings`).
    start:
        Start values of the estimated parameters (default: the scene's).
    walk, spread:
        Per-key random walk (1/sqrt(s)) and initial relative std,
        overriding the settings' ones.
    bounds:
        Per-key ``(low, high)``; default a factor :data:`BOUND_FACTOR`
        either side of the start, within the field's range.
    sample_period:
        Sample period of the members, s (the readings' period is best:
        readings then fall on samples).
    t0, y0:
        Start time, s, and state (default: the scene's initial state).
    """

    def __init__(self, scene: Scene, keys: Sequence[str], settings: TwinSettings | None = None,
                 start: Mapping[str, float] | None = None, walk: Mapping[str, float] | None = None,
                 spread: Mapping[str, float] | None = None,
                 bounds: Mapping[str, tuple[float, float]] | None = None,
                 sample_period: float = 1e-3, t0: float = 0.0,
                 y0: np.ndarray | None = None) -> None:
        self.settings = settings = settings or TwinSettings()
        self.keys = parse_keys(keys)
        data = dict(scene.source)
        data.pop("changes", None)
        model_scene = members_integration(scenes.from_mapping(data), settings)
        if model_scene.integrator.is_adaptive:   # the members need not be more exact than the laser
            tolerances = {f"integrator.{k}": getattr(settings, k) for k in ("rtol", "atol")
                          if getattr(settings, k) > 0}
            if tolerances:
                model_scene = scenes.with_overrides(model_scene, tolerances)
        for key in self.keys:
            check_key(key, model_scene.device, model_scene.effects, "--params")
        start = dict(start or {})
        for key in start:
            if key not in self.keys:
                raise ConfigError(f"start value of {key}: not among --params ({', '.join(self.keys)})")
        if start:
            model_scene = scenes.with_overrides(model_scene, start)
        self.scene = model_scene
        self.sensor = model_scene.sensor
        base = np.array([current_value(k, model_scene.device, model_scene.effects) for k in self.keys])
        if np.any(base <= 0):
            bad = self.keys[int(np.argmax(base <= 0))]
            raise ConfigError(f"--params {bad}: the start value is {base[base <= 0][0]:g}; the twin "
                              "estimates positive parameters (in log space)")
        self.start = base
        self.walk = np.array([(walk or {}).get(k, settings.walk) for k in self.keys])
        self.spread_of = spread_of = np.array([(spread or {}).get(k, settings.spread)
                                               for k in self.keys])
        self.bounds = self._bounds(bounds or {})
        model = model_scene.model()
        self.slots = ParameterSlots(model.device, model.effects, self.keys)
        self.rng = np.random.default_rng(settings.seed)
        n = settings.members
        lanes = [model_scene.simulator(sample_period, model=model) for _ in range(n)]
        self.ensemble = Ensemble(lanes, threads=settings.threads or None)
        self.n_states = model.n_states
        y_start = np.array(lanes[0].y if y0 is None else y0, dtype=float)
        states = np.repeat(y_start[:, None], n, axis=1)
        states[0:2] += settings.position_spread * self.rng.standard_normal((2, n))
        states[2:4] += settings.velocity_spread * self.rng.standard_normal((2, n))
        self.z = (np.log(base)[:, None] + spread_of[:, None] * self.rng.standard_normal((len(base), n)))
        self.z = np.clip(self.z, self.bounds[0][:, None], self.bounds[1][:, None])
        self.t = self.t0 = float(t0)
        #: member states at ``t`` (columns), written into the lanes at the next update
        self.states = states
        self._blas = threadpoolctl.ThreadpoolController()
        laser = settings.noise_std or model_scene.sensor.noise_std
        #: whether the laser noise is still to be estimated from the readings
        self.estimate_noise = laser == 0.0
        self._noise_floor = max(model_scene.sensor.resolution / math.sqrt(12.0), MIN_NOISE_STD)
        self.laser_noise = max(laser, self._noise_floor)
        self._thirds: list[np.ndarray] = []
        self.model_error_std = settings.model_error_std
        #: the standard deviation of a reading about the model's prediction, m
        self.noise_std = math.hypot(self.laser_noise, settings.model_error_std)
        #: the command model: per membrane, the knots (t, V) of the piecewise-linear
        #: voltage the members get (None: the scene's drive, until the first command)
        self._knots: list[list[tuple[float, float]] | None] = [None, None]
        self._last_command: list[tuple[float, float] | None] = [None, None]
        self._knots_changed = [False, False]
        self._streaming = [False, False]
        self._joined = False
        self._readings: list[tuple[np.ndarray, int, np.ndarray]] = []
        self._last_reading_t = [-math.inf, -math.inf]
        self._last_seen = [-math.inf, -math.inf]   # newest reading time per side (any window)
        self._last_usable = [-math.inf, -math.inf]   # the same of readings that can be used
        self.counts = collections.Counter(
            {k: 0 for k in ("updates", "readings_received", "readings_used", "readings_late",
                            "readings_out_of_order", "readings_duplicate", "readings_nan",
                            "readings_skipped", "damped_updates",
                            "readings_out_of_range", "readings_missing", "commands",
                            "commands_late", "member_resets")})
        self.event_counts: collections.Counter = collections.Counter()
        self._events_seen = [0] * n
        self._failed_total = 0
        #: only the breakdown effect latches a fault
        self._can_latch = model.effect("breakdown") is not None
        self._failed_seen = [0] * n
        self.health = Health(settings, self.keys)
        self.last: TwinUpdate | None = None
        #: the readings' period, s (gaps count readings missing)
        self.reading_period = float(sample_period)

    # ---- inputs -----------------------------------------------------------------
    def add_command(self, t: float, side: int, volts: float) -> None:
        """A voltage command on membrane ``side`` (0 = I) from ``t`` on (s);
        commands come in time order (one arriving before the last is applied
        at the last one's time, counted as late).

        The members get the commands as a piecewise-linear voltage (one
        compiled call per update, however many commands): a command that
        follows the previous one within ``dense_interval`` is a sample of a
        stream (a knot at the middle of its hold interval, the interval
        estimated from the previous one), any other a step (a jump within
        :data:`JUMP_S`). The device holds each command (zero-order hold);
        on a stream the two differ by the hold's ripple."""
        if side not in (0, 1) or not math.isfinite(volts) or not math.isfinite(t):
            return
        self.counts["commands"] += 1
        floor = self.t
        last = self._last_command[side]
        if last is not None:
            floor = max(floor, last[0])
        if t < floor:   # its window is assimilated (or it is older than the last command)
            self.counts["commands_late"] += 1
            t = floor
        knots = self._knots[side]
        if knots is None:
            knots = self._knots[side] = self._drive_knots(side, t)
        start = max(self.t, knots[-1][0])
        self._streaming[side] = last is not None and 0.0 < t - last[0] <= self.settings.dense_interval
        if self._streaming[side]:
            at = max(t + 0.5 * (t - last[0]), start + JUMP_S)
            knots.append((at, float(volts)))
        else:
            before = knots[-1][1]
            at = max(t, start + JUMP_S)
            knots.append((at, before))
            knots.append((at + JUMP_S, float(volts)))
        self._last_command[side] = (float(t), float(volts))
        self._knots_changed[side] = True

    def _drive_knots(self, side: int, t: float) -> list[tuple[float, float]]:
        """Knots of the scene's drive from the twin's time to ``t`` (the first
        command on ``side``), every :data:`DRIVE_KNOT_S` (one when it is constant)."""
        signal = self.ensemble.lanes[0].signals[side]
        times = [self.t]
        if not isinstance(signal, Constant) and t > self.t:
            times = list(np.arange(self.t, t, DRIVE_KNOT_S))
        values = signal.at(np.array(times))
        return [(float(a), float(b)) for a, b in zip(times, values)]

    @property
    def streaming(self) -> bool:
        """Whether the last commands on a membrane came as a stream (within
        ``dense_interval`` of each other)."""
        return any(self._streaming)

    def set_model_error(self, std: float, respread: bool = False) -> None:
        """Model error added to the laser noise from now on, m (the node
        drops it once the device says when it applied its commands);
        ``respread``: the parameters' spread back to the initial one about
        their means (what was learnt with the larger error is less sure)."""
        self.noise_std = math.hypot(self.laser_noise, float(std))
        self.model_error_std = float(std)
        if respread:
            centre = self.z.mean(axis=1, keepdims=True)
            self.z = centre + self.spread_of[:, None] * self.rng.standard_normal(self.z.shape)
            self.z = np.clip(self.z, self.bounds[0][:, None], self.bounds[1][:, None])

    def add_readings(self, t: np.ndarray | float, side: int, ranges: np.ndarray | float) -> None:
        """Laser ``side`` readings (m, REP 117 values allowed) at times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ranges = np.atleast_1d(np.asarray(ranges, dtype=float))
        if side not in (0, 1) or t.shape != ranges.shape or not len(t):
            return
        self.counts["readings_received"] += len(t)
        order = np.concatenate([[t[0] < self._last_seen[side]], np.diff(t) < 0])
        self.counts["readings_out_of_order"] += int(order.sum())
        self._last_seen[side] = max(self._last_seen[side], float(t.max()))
        late = t <= self.t
        self.counts["readings_late"] += int(late.sum())
        nan = np.isnan(ranges) & ~late
        self.counts["readings_nan"] += int(nan.sum())
        inside = (ranges >= self.sensor.min_range) & (ranges <= self.sensor.max_range)
        out = ~np.isnan(ranges) & ~inside & ~late
        self.counts["readings_out_of_range"] += int(out.sum())
        keep = ~late & inside & np.isfinite(t)
        if keep.any():
            self._readings.append((t[keep], side, ranges[keep]))
            self._last_usable[side] = max(self._last_usable[side], float(t[keep].max()))

    def add_reading(self, t: float, side: int, value: float) -> None:
        """One reading (the node's callback)."""
        self.add_readings(np.array([t]), side, np.array([value]))

    def drop_readings(self, before: float) -> int:
        """Drop the buffered readings older than ``before`` (s): a twin that
        fell behind skips them (the count, also in ``readings_skipped``)."""
        kept, dropped = [], 0
        for t, side, r in self._readings:
            old = t < before
            dropped += int(old.sum())
            if not old.all():
                kept.append((t[~old], side, r[~old]))
        self._readings = kept
        self.counts["readings_skipped"] += dropped
        return dropped

    @property
    def newest_reading(self) -> float:
        """Time of the newest reading received (s; -inf before any)."""
        return max(self._last_seen)

    # ---- the filter ---------------------------------------------------------------
    def _bounds(self, given: Mapping[str, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
        from .fit import parameter_range
        lo, hi = [], []
        for key, s in zip(self.keys, self.start):
            field_lo, field_hi = parameter_range(self.scene, key)
            a, b = given.get(key, (s / BOUND_FACTOR, s * BOUND_FACTOR))
            a, b = max(a, field_lo, 1e-300), min(b, field_hi)
            if not a < s < b:
                raise ConfigError(f"bounds of {key} ({a:g}, {b:g}) exclude its start value {s:g}")
            lo.append(math.log(a))
            hi.append(math.log(b))
        return np.array(lo), np.array(hi)

    def _write_parameters(self) -> None:
        values = self.slot_values = self.slots.slot_values(np.exp(self.z).T)
        for lane, row in zip(self.ensemble.lanes, values):
            lane.set_parameter_values(self.slots.index, row)

    def _apply_commands(self) -> None:
        """Give every lane the command model's knots from the twin's time on
        (one table per membrane, only when commands came)."""
        for side in (0, 1):
            knots = self._knots[side]
            if knots is None or not self._knots_changed[side]:
                continue
            times = np.array([k[0] for k in knots])
            values = np.array([k[1] for k in knots])
            first = max(int(np.searchsorted(times, self.t, side="right")) - 1, 0)
            times, values = times[first:], values[first:]
            if times[0] < self.t:   # the value now, as the first knot
                values[0] = np.interp(self.t, times, values) if len(times) > 1 else values[0]
                times[0] = self.t
            self._knots[side] = list(zip(times.tolist(), values.tolist()))
            if len(times) == 1:
                signal = Constant(value=float(values[0]))
            else:
                signal = Piecewise(times=tuple(times.tolist()), values=tuple(values.tolist()),
                                   hold=False)
            share_signal(self.ensemble.lanes, side, signal)
            self._knots_changed[side] = False

    def _take_readings(self, t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Readings of the window ``(self.t, t_end]``: times, sides, values (sorted)."""
        inside, later = [], []
        for t, side, r in self._readings:
            now = t <= t_end
            if now.all():
                inside.append((t, np.full(len(t), side), r))
            elif now.any():
                inside.append((t[now], np.full(int(now.sum()), side), r[now]))
                later.append((t[~now], side, r[~now]))
            else:
                later.append((t, side, r))
        self._readings = later
        if not inside:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros(0)
        t = np.concatenate([x[0] for x in inside])
        sides = np.concatenate([x[1] for x in inside])
        values = np.concatenate([x[2] for x in inside])
        order = np.lexsort((t, sides))
        t, sides, values = t[order], sides[order], values[order]
        same = np.concatenate([[False], (np.diff(t) == 0) & (np.diff(sides) == 0)])
        self.counts["readings_duplicate"] += int(same.sum())
        t, sides, values = t[~same], sides[~same], values[~same]
        for side in (0, 1):   # gaps of more than a reading period: readings missing
            mine = t[sides == side]
            if not len(mine):
                continue
            previous = self._last_reading_t[side]
            steps = np.diff(np.concatenate([[previous], mine]) if math.isfinite(previous) else mine)
            gaps = np.rint(steps / self.reading_period) - 1
            self.counts["readings_missing"] += int(np.clip(gaps, 0, None).sum())
            self._last_reading_t[side] = max(previous, float(mine[-1]))
        return t, sides, values

    def update(self, t_end: float | None = None) -> TwinUpdate:
        """Forecast to ``t_end`` (default one ``update_period`` on) and assimilate
        the readings of ``(t_prev, t_end]``."""
        s = self.settings
        t_end = self.t + s.update_period if t_end is None else float(t_end)
        if not t_end > self.t:
            raise ValueError(f"update to t = {t_end!r}: not after the twin's time {self.t!r}")
        dt = t_end - self.t
        n = s.members
        lanes = self.ensemble.lanes
        # forecast: the random walks of this window, then the commands, one ensemble call
        walk = self.walk * (s.boost if self.health.boosting else 1.0)
        self.z += (walk * math.sqrt(dt))[:, None] * self.rng.standard_normal(self.z.shape)
        self.z = np.clip(self.z, self.bounds[0][:, None], self.bounds[1][:, None])
        if s.velocity_noise > 0:
            self.states[2:4] += s.velocity_noise * math.sqrt(dt) * self.rng.standard_normal((2, n))
        for i, lane in enumerate(lanes):
            lane.integrator.reset(self.t, self.states[:, i])
        self._write_parameters()
        t_start, start_states = self.t, self.states
        self._apply_commands()
        samples = self.ensemble.advance(t_end, exact=True)
        self.t = t_end
        times, sides, values = self._take_readings(t_end)
        end_states = np.stack([lane.y for lane in lanes], axis=1)
        fault = self._member_events()
        predicted = self._predict(t_start, start_states, samples, end_states, times, sides)
        # a member whose step failed has invalid samples: NaN predictions or state
        good = np.isfinite(end_states).all(axis=0) & np.isfinite(predicted).all(axis=0)
        if self._failed_steps():
            good &= np.array([len(x) == 0 or bool(x.valid.all()) for x in samples])
        assimilate = len(times) > 0
        if self.estimate_noise and len(times):
            self._estimate_noise(times, sides, values)
        if s.join and not self._joined and len(times):
            end_states = self._join(end_states, times, sides, values)
            assimilate = not self._joined
        X = np.vstack([end_states, self.z])
        nis, dof, rms = 0.0, 0, 0.0
        if assimilate and good.sum() >= 2:
            with self._blas.limit(limits=1, user_api="blas"):
                result = etkf(X[:, good], predicted[:, good], values, self.noise_std ** 2,
                              s.inflation)
                excess = result.nis / (result.dof * ROBUST_NIS)
                if excess > 1.0:   # far from linear-Gaussian: a smaller step (R inflated)
                    nis = result.nis
                    result = etkf(X[:, good], predicted[:, good], values,
                                  excess * self.noise_std ** 2, s.inflation)
                    result.nis = nis
                    self.counts["damped_updates"] += 1
            X[:, good] = result.ensemble
            nis, dof = result.nis, result.dof
            rms = float(np.sqrt(np.mean(result.innovation ** 2)))
            self.counts["readings_used"] += dof
        if not good.all():
            self._replace_members(good, X)
        self.states, self.z = X[:self.n_states].copy(), X[self.n_states:].copy()
        self.z = np.clip(self.z, self.bounds[0][:, None], self.bounds[1][:, None])
        self.counts["updates"] += 1
        theta = np.exp(self.z)
        mean, std = theta.mean(axis=1), theta.std(axis=1, ddof=1)
        newest = max(self._last_usable)
        silent = t_end - newest if math.isfinite(newest) else t_end - self.t0
        level, message = self.health.observe(t_end, nis, dof, mean, std, fault, silent)
        pred_last: list[tuple[float, float, float] | None] = [None, None]
        meas_last: list[tuple[float, float] | None] = [None, None]
        for side in (0, 1):
            rows = np.flatnonzero(sides == side)
            if len(rows) and good.any():
                r = rows[-1]
                pred_last[side] = (float(times[r]), float(predicted[r, good].mean()),
                                   float(predicted[r, good].std(ddof=1)) if good.sum() > 1 else 0.0)
                meas_last[side] = (float(times[r]), float(values[r]))
        update = TwinUpdate(t_end, list(self.keys), mean, std, self.states.mean(axis=1),
                            self.states.std(axis=1, ddof=1), dof, nis, dof,
                            chi2_bound(dof, s.alpha) if dof else 0.0, self.health.ratio(),
                            pred_last, meas_last, rms, level, message, dict(self.event_counts))
        self.last = update
        return update

    def _estimate_noise(self, times, sides, values) -> None:
        """The laser noise from a window's readings, when neither the settings
        nor the scene give it: the third differences of readings one period
        apart are the noise's (``20 sigma^2``) and hardly the motion's (about
        ``(2 pi f h)^3`` of the amplitude: 2e-3 of it at 63 Hz and 1 kHz)."""
        parts = []
        for side in (0, 1):
            t, r = times[sides == side], values[sides == side]
            if len(t) < 8:
                continue
            even = np.abs(np.diff(t) - self.reading_period) < 0.1 * self.reading_period
            run = even[:-2] & even[1:-1] & even[2:]
            third = np.diff(r, 3)[run]
            parts.append(third)
        self._thirds.extend(parts)
        third = np.concatenate(self._thirds) if self._thirds else np.zeros(0)
        if len(third) < MIN_NOISE_SAMPLES:
            return
        # the standard deviation of the differences within 5 robust deviations
        # (a step of a command is not noise)
        mad = 1.4826 * float(np.median(np.abs(third - np.median(third))))
        inside = third[np.abs(third - np.median(third)) <= 5.0 * max(mad, 1e-300)]
        sigma = float(np.std(inside)) / math.sqrt(20.0)
        self.laser_noise = max(sigma, self._noise_floor)
        self.noise_std = math.hypot(self.laser_noise, self.model_error_std)
        if len(third) >= NOISE_SAMPLES:
            self.estimate_noise = False
            self._thirds = []

    def _join(self, states: np.ndarray, times, sides, values) -> np.ndarray:
        """Members' positions and velocities at the twin's time from the
        window's readings (a quadratic through each laser's last
        :data:`JOIN_READINGS`), spread by the laser noise and
        :data:`JOIN_VELOCITY_SPREAD`; a laser without readings leaves its
        magnet as it was."""
        n = self.settings.members
        for side in (0, 1):
            rows = np.flatnonzero(sides == side)[-JOIN_READINGS:]
            if len(rows) < 3:
                continue
            d = (values[rows] - self.sensor.standoff) * SIGN[side]
            tau = times[rows] - self.t
            c = np.polyfit(tau, d, 2)
            states[side] = c[2] + self.noise_std * self.rng.standard_normal(n)
            states[2 + side] = c[1] + JOIN_VELOCITY_SPREAD * self.rng.standard_normal(n)
            self._joined = True
        return states

    def _predict(self, t_start: float, start_states: np.ndarray, samples, end_states: np.ndarray,
                 times: np.ndarray, sides: np.ndarray) -> np.ndarray:
        """Predicted readings ``(p, N)`` of every member at ``times``."""
        n = self.settings.members
        out = np.full((len(times), n), np.nan)
        if not len(times):
            return out
        lengths = {len(x) for x in samples}
        if len(lengths) == 1:
            stack = np.stack([x.data for x in samples]) if lengths != {0} else np.zeros((n, 0, 7))
            grid = stack[0, :, 0] if stack.shape[1] else np.zeros(0)
            knots = np.concatenate([[t_start], grid, [self.t]])
            pos = np.concatenate([start_states[None, 0:2].transpose(2, 0, 1),
                                  stack[:, :, 1:3], end_states[None, 0:2].transpose(2, 0, 1)], axis=1)
            vel = np.concatenate([start_states[None, 2:4].transpose(2, 0, 1),
                                  stack[:, :, 3:5], end_states[None, 2:4].transpose(2, 0, 1)], axis=1)
            keep = np.concatenate([[True], np.diff(knots) > 1e-12])
            knots, pos, vel = knots[keep], pos[:, keep], vel[:, keep]
            for side in (0, 1):
                rows = np.flatnonzero(sides == side)
                if len(rows):
                    d = hermite(knots, pos[:, :, side], vel[:, :, side], times[rows])   # (N, r)
                    out[rows] = (self.sensor.standoff + SIGN[side] * d).T
            return out
        for i, x in enumerate(samples):   # lanes with different sample rows (a failed one)
            knots = np.concatenate([[t_start], x.t, [self.t]])
            pos = np.concatenate([start_states[0:2, i][:, None], x.data[:, 1:3].T,
                                  end_states[0:2, i][:, None]], axis=1)
            vel = np.concatenate([start_states[2:4, i][:, None], x.data[:, 3:5].T,
                                  end_states[2:4, i][:, None]], axis=1)
            keep = np.concatenate([[True], np.diff(knots) > 1e-12])
            for side in (0, 1):
                rows = np.flatnonzero(sides == side)
                if len(rows):
                    d = hermite(knots[keep], pos[side, keep], vel[side, keep], times[rows])
                    out[rows, i] = self.sensor.standoff + SIGN[side] * d
        return out

    def _failed_steps(self) -> bool:
        """Whether a member's step failed since the last update (its samples
        are then invalid)."""
        failed = sum(lane.failed_steps for lane in self.ensemble.lanes)
        new, self._failed_total = failed > self._failed_total, failed
        return new

    def _member_events(self) -> str | None:
        """Count the members' new guard events; the fault message when most
        members report a fault event or hold a latched breakdown."""
        n = self.settings.members
        faulted: collections.Counter = collections.Counter()
        for i, lane in enumerate(self.ensemble.lanes):
            for event in lane.events[self._events_seen[i]:]:
                name = event.kind if event.side is None else f"{event.kind}_{event.side}"
                self.event_counts[name] += 1
                if event.kind in FAULT_EVENTS:
                    faulted[name] += 1
            self._events_seen[i] = len(lane.events)
        if not self._can_latch:
            latched = [0, 0]
        else:
            faults = [lane.faults() for lane in self.ensemble.lanes]
            latched = [sum(f[k] for f in faults) for k in (0, 1)]
        for k in (0, 1):
            if latched[k] > n // 2:
                return (f"breakdown of membrane {codes.SIDES[k]}: the field is removed in "
                        f"{latched[k]} of {n} members")
        worst = faulted.most_common(1)
        if worst and worst[0][1] > n // 2:
            return f"{worst[0][0]} in {worst[0][1]} of {n} members"
        return None

    def _replace_members(self, good: np.ndarray, X: np.ndarray) -> None:
        """Members that failed (a failed step, readings they cannot predict)
        restart from good ones (state and parameters), their latched faults
        cleared unless most members hold one."""
        bad = np.flatnonzero(~good)
        self.counts["member_resets"] += len(bad)
        if not good.any():
            return
        donors = self.rng.choice(np.flatnonzero(good), size=len(bad))
        X[:, bad] = X[:, donors]
        latched = sum(any(lane.faults()) for lane in self.ensemble.lanes)
        if latched <= self.settings.members // 2:
            for i in bad:
                self.ensemble.lanes[i].clear_faults()

    def estimates(self) -> dict[str, tuple[float, float]]:
        """``key -> (mean, std)`` now."""
        theta = np.exp(self.z)
        return {k: (float(m), float(s)) for k, m, s in
                zip(self.keys, theta.mean(axis=1), theta.std(axis=1, ddof=1))}


__all__ = ["MEMBER_METHODS", "Analysis", "Health", "Twin", "TwinSettings", "TwinUpdate",
           "chi2_bound", "etkf", "hermite", "members_integration", "parse_keys", "parse_per_key",
           "share_signal", "taylor_capable"]
