"""The twin itself (:class:`Twin`): the ensemble Kalman filter that ties the
members, the command model, the readings, the filter's algebra and the
health judgement together, one update per window (see the package's
docstring for the steps), and what an update found (:class:`TwinUpdate`)."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

try:
    import threadpoolctl
except ImportError:     # no rosdep key: a colcon install may lack it; the BLAS keeps its threads
    threadpoolctl = None

from ... import scenes
from ...changes import ParameterSlots, check_key, current_value
from ...ensemble import Ensemble
from ...params import ConfigError
from ...scenes import Scene
from ...signals import Signal
from ...simulator import Samples
from .commands import CommandModel
from .etkf import chi2_bound, robust_etkf
from .health import LEVEL_NAMES, Health
from .members import MemberFaults, members_integration
from .readings import (
    MIN_NOISE_SAMPLES,
    MIN_NOISE_STD,
    NOISE_SAMPLES,
    ReadingBuffer,
    join_states,
    last_readings,
    noise_of_third_differences,
    predict_readings,
    third_differences,
)
from .settings import TwinSettings, parse_keys

#: default bounds of a parameter: this factor either side of its start
#: (within the range its field allows)
BOUND_FACTOR = 3.0


@dataclasses.dataclass
class TwinUpdate:
    """What one update of the twin found (times in s of the twin's time line)."""
    t: float
    keys: list[str]
    mean: np.ndarray              # parameter estimates (SI)
    std: np.ndarray               # their standard deviations (the spread and the wander)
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
    spread: np.ndarray | None = None   # the ensemble's standard deviations alone

    def as_dict(self) -> dict:
        spread = self.std if self.spread is None else self.spread
        return {"t": self.t, "estimates": {k: {"mean": float(m), "std": float(s),
                                               "spread": float(e)}
                                           for k, m, s, e in zip(self.keys, self.mean, self.std,
                                                                 spread)},
                "state": {"mean": self.state_mean.tolist(), "std": self.state_std.tolist()},
                "readings": self.readings, "nis": self.nis, "dof": self.dof,
                "nis_bound": self.bound, "window_ratio": self.window_ratio,
                "rms_innovation_m": self.rms_innovation,
                "predicted": [None if p is None else {"t": p[0], "range_m": p[1], "std_m": p[2]}
                              for p in self.predicted],
                "level": LEVEL_NAMES[self.level], "message": self.message,
                "member_events": self.member_events}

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
        self._blas = threadpoolctl.ThreadpoolController() if threadpoolctl is not None else None
        laser = settings.noise_std or model_scene.sensor.noise_std
        #: whether the laser noise is still to be estimated from the readings
        self.estimate_noise = laser == 0.0
        self._noise_floor = max(model_scene.sensor.resolution / math.sqrt(12.0), MIN_NOISE_STD)
        self.laser_noise = max(laser, self._noise_floor)
        self._thirds: list[np.ndarray] = []
        self.model_error_std = settings.model_error_std
        #: the standard deviation of a reading about the model's prediction, m
        self.noise_std = math.hypot(self.laser_noise, settings.model_error_std)
        self.counts = collections.Counter(
            {k: 0 for k in ("updates", "readings_received", "readings_used", "readings_late",
                            "readings_out_of_order", "readings_duplicate", "readings_nan",
                            "readings_skipped", "damped_updates",
                            "readings_out_of_range", "readings_missing", "commands",
                            "commands_late", "member_resets")})
        #: the command model: what the members get as the voltage of each membrane
        self.commands = CommandModel(lanes, self.counts, settings.dense_interval)
        # only taylor's steps stop at the breaks of a command table
        self.commands.cut_every_change = model_scene.integrator.method != "taylor"
        #: the readings received and not yet assimilated
        self.readings = ReadingBuffer(self.sensor, float(sample_period), self.counts)
        self._joined = False
        #: the members' guard events, failed steps and restarts
        self.faults = MemberFaults(model, n)
        #: guard events of all members since the start, by name
        self.event_counts = self.faults.event_counts
        self.health = Health(settings, self.keys)
        #: ``(t, mean)`` of the updates within ``wander_window``
        self._means: collections.deque = collections.deque()
        self.last: TwinUpdate | None = None

    # ---- inputs -----------------------------------------------------------------
    def add_command(self, t: float, side: int, volts: float | Signal, exact: bool = False) -> None:
        """A voltage command on membrane ``side`` (0 = I) from ``t`` on (s).

        ``exact``: the device applied it at ``t`` (its own record): the members
        hold it from ``t`` on, as the device did (:meth:`CommandModel.add_exact`).
        Otherwise it is a requested command timed by when it was sent
        (:meth:`CommandModel.add`: commands come in time order; the members
        get them as a piecewise-linear voltage). A waveform segment
        (:class:`~mcdea_sim.signals.Waveform`) is always exact."""
        if exact or isinstance(volts, Signal):
            self.commands.add_exact(t, side, volts, self.t)
        else:
            self.commands.add(t, side, volts, self.t)

    @property
    def _knots(self) -> list[list[tuple[float, float]] | None]:
        """The command model's knots ``(t, V)`` per membrane."""
        return self.commands.knots

    @property
    def streaming(self) -> bool:
        """Whether the last commands on a membrane came as a stream (within
        ``dense_interval`` of each other)."""
        return self.commands.streaming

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
        self.readings.add(t, side, ranges, self.t)

    def add_reading(self, t: float, side: int, value: float) -> None:
        """One reading (the node's callback)."""
        self.add_readings(np.array([t]), side, np.array([value]))

    def drop_readings(self, before: float) -> int:
        """Drop the buffered readings older than ``before`` (s): a twin that
        fell behind skips them (the count, also in ``readings_skipped``)."""
        return self.readings.drop(before)

    @property
    def newest_reading(self) -> float:
        """Time of the newest reading received (s; -inf before any)."""
        return self.readings.newest

    # ---- the filter ---------------------------------------------------------------
    def _bounds(self, given: Mapping[str, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
        from ..fit import parameter_range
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
        samples = self._forecast(t_end)
        self.t = t_end
        times, sides, values = self.readings.take(t_end)
        end_states = np.stack([lane.y for lane in lanes], axis=1)
        fault = self.faults.events(lanes)
        predicted = predict_readings(self.sensor.standoff, t_start, start_states, samples, t_end,
                                     end_states, times, sides)
        # a member whose step failed has invalid samples: NaN predictions or state
        good = np.isfinite(end_states).all(axis=0) & np.isfinite(predicted).all(axis=0)
        if self.faults.failed_steps(lanes):
            good &= np.array([len(x) == 0 or bool(x.valid.all()) for x in samples])
        assimilate = len(times) > 0
        if self.estimate_noise and len(times):
            self._estimate_noise(times, sides, values)
        if s.join and not self._joined:
            # joined from this window's readings, or still waiting for enough
            # of both lasers': either way nothing to assimilate yet
            self._joined = len(times) > 0 and join_states(
                end_states, self.t, times, sides, values, self.sensor.standoff, self.noise_std,
                self.rng)
            assimilate = False
        X = np.vstack([end_states, self.z])
        nis, dof, rms = 0.0, 0, 0.0
        if assimilate and good.sum() >= 2:
            with (self._blas.limit(limits=1, user_api="blas") if self._blas is not None
                  else contextlib.nullcontext()):
                result, damped = robust_etkf(X[:, good], predicted[:, good], values,
                                             self.noise_std ** 2, s.inflation)
            self.counts["damped_updates"] += int(damped)
            X[:, good] = result.ensemble
            nis, dof = result.nis, result.dof
            rms = float(np.sqrt(np.mean(result.innovation ** 2)))
            self.counts["readings_used"] += dof
        if not good.all():
            self.faults.replace(lanes, good, X, self.rng, self.counts)
        self.states, self.z = X[:self.n_states].copy(), X[self.n_states:].copy()
        self.z = np.clip(self.z, self.bounds[0][:, None], self.bounds[1][:, None])
        self.counts["updates"] += 1
        theta = np.exp(self.z)
        mean, spread = theta.mean(axis=1), theta.std(axis=1, ddof=1)
        newest = self.readings.newest_usable
        silent = t_end - newest if math.isfinite(newest) else t_end - self.t0
        level, message = self.health.observe(t_end, nis, dof, mean, spread, fault, silent)
        std = self._honest_std(t_end, mean, spread, self.health.ratio())
        pred_last, meas_last = last_readings(times, sides, values, predicted, good)
        update = TwinUpdate(t_end, list(self.keys), mean, std, self.states.mean(axis=1),
                            self.states.std(axis=1, ddof=1), dof, nis, dof,
                            chi2_bound(dof, s.alpha) if dof else 0.0, self.health.ratio(),
                            pred_last, meas_last, rms, level, message, dict(self.event_counts),
                            spread)
        self.last = update
        return update

    def _honest_std(self, t: float, mean: np.ndarray, spread: np.ndarray,
                    ratio: float) -> np.ndarray:
        """The reported standard deviation: the ensemble's spread while the
        innovations are within their bound (``ratio`` <= 1: the model
        explains the readings, and the spread was measured to cover the
        truth at 2 std on 98-100 % of the updates); beyond it, the spread
        and how far the estimates wandered over the last ``wander_window``
        s, in quadrature (what the readings cannot rule out: never a tight
        std on a wandering mean)."""
        window = self.settings.wander_window
        if window <= 0:
            return spread
        means = self._means
        means.append((t, mean.copy()))
        while means and means[0][0] <= t - window:
            means.popleft()
        if ratio <= 1.0 or len(means) < 2:
            return spread
        wander = np.std(np.array([m for _, m in means]), axis=0)
        return np.hypot(spread, wander)

    def _forecast(self, t_end: float) -> list[Samples]:
        """Every member from the twin's time to ``t_end`` with the commands of
        the window: one ensemble call, or one per piece of the device's exact
        commands that starts in it (a waveform segment, held voltages after
        one); each lane's samples."""
        self.commands.apply(self.t)
        pieces = self.commands.exact_pieces(self.t, t_end)
        if not pieces or pieces[0][0] > self.t:
            pieces.insert(0, (self.t, [None, None]))
        parts = []
        for i, (_, signals) in enumerate(pieces):
            for side, signal in enumerate(signals):
                if signal is not None:
                    self.commands.give(side, signal)
            until = pieces[i + 1][0] if i + 1 < len(pieces) else t_end
            parts.append(self.ensemble.advance(until, exact=True))
        if len(parts) == 1:
            return parts[0]
        return [Samples.concat([part[i] for part in parts]) for i in range(len(parts[0]))]

    def _estimate_noise(self, times, sides, values) -> None:
        """The laser noise from a window's readings, when neither the settings
        nor the scene give it (:func:`~.readings.noise_of_third_differences`)."""
        self._thirds.extend(third_differences(times, sides, values, self.readings.reading_period))
        third = np.concatenate(self._thirds) if self._thirds else np.zeros(0)
        if len(third) < MIN_NOISE_SAMPLES:
            return
        self.laser_noise = max(noise_of_third_differences(third), self._noise_floor)
        self.noise_std = math.hypot(self.laser_noise, self.model_error_std)
        if len(third) >= NOISE_SAMPLES:
            self.estimate_noise = False
            self._thirds = []

    def estimates(self) -> dict[str, tuple[float, float]]:
        """``key -> (mean, std)`` now."""
        theta = np.exp(self.z)
        return {k: (float(m), float(s)) for k, m, s in
                zip(self.keys, theta.mean(axis=1), theta.std(axis=1, ddof=1))}

