"""The time-series fit: a recording's commands applied to every lane, the
simulated readings at the measurement times, and the residuals against the
measured ones (:func:`fit`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ...ensemble import Ensemble
from ...scenes import Scene
from ...sensor import SIGN, LaserParams
from ...signals import Constant, Signal
from ...simulator import Samples
from .measurements import Measurements
from .parameters import (
    parameter_range,
    parameter_value,
    parse_bounds,
    scenes_at,
    unique_keys,
)
from .problem import MAX_EVALUATIONS, LeastSquaresProblem
from .result import NOISE_FACTOR, FitResult

#: relative parameter step of the forward-difference Jacobian (time series):
#: large against the integrator's error (rtol 1e-9), small against the phase
#: drift a long oscillating record has per unit of relative change
RELATIVE_STEP = 1e-5
#: residual of a reading the simulation could not produce (a failed step), m
FAILED_RESIDUAL_M = 0.01
#: simulate_lanes runs the lanes as one ensemble up to this many command times
TOGETHER_MAX_ROUNDS = 2
#: where the reading error is not known it is estimated from the residual
#: itself (white reading noise: the RMS of successive differences / sqrt(2);
#: a residual the model left, smooth, has small differences), and the
#: residual RMS must also stay below this fraction of the readings' own RMS
#: about their mean (a fit that explains less than 3/4 of the signal's
#: variance explains nothing the data allow)
SIGNAL_FRACTION = 0.5


def simulate_lanes(data: Measurements, lane_scenes: Sequence[Scene],
                   together: bool | None = None, threads: int | None = None) -> list[Samples]:
    """Simulate every scene with the measurements' commands.

    ``together``: one :class:`Ensemble` advanced command by command (every
    lane to the command's float64 time with ``exact=True``, then each lane's
    ``set_command``); otherwise each lane alone with ``set_command(...,
    at_time=t)`` as replay does. Both give each lane the same samples bit
    for bit (``tests/test_fit.py``). Default (None): together when the
    commands fall at no more than :data:`TOGETHER_MAX_ROUNDS` times
    (``benchmarks/bench_fit.py``: each ensemble call costs a parallel
    region, which on a loaded machine costs more than a short stretch of
    stepping)."""
    t_end = data.t_end + data.sample_period
    commands = [c for c in data.commands if c[0] <= t_end]
    times = sorted({c[0] for c in commands})
    if together is None:
        together = len(times) <= TOGETHER_MAX_ROUNDS
    sims = [s.simulator(data.sample_period) for s in lane_scenes]
    for sim in sims:
        if data.t0 != sim.t:
            sim.integrator.reset(data.t0, sim.y.copy())
    if not together:
        out = []
        for sim in sims:
            parts = [sim.apply_signal(side, as_signal(volts), at_time=at)
                     for at, side, volts in commands]
            parts.append(sim.advance(t_end, exact=True))
            out.append(Samples.concat(parts))
        return out
    ensemble = Ensemble(sims, threads)
    lanes: list[list[Samples]] = [[] for _ in sims]
    pending = iter(commands)
    command = next(pending, None)
    for at in times:
        if at > min(ensemble.t):
            for lane, samples in enumerate(ensemble.advance(at, exact=True)):
                lanes[lane].append(samples)
        while command is not None and command[0] == at:
            for sim in sims:
                sim.apply_signal(command[1], as_signal(command[2]))
            command = next(pending, None)
    for lane, samples in enumerate(ensemble.advance(t_end, exact=True)):
        lanes[lane].append(samples)
    return [Samples.concat(p) for p in lanes]


def as_signal(command) -> Signal:
    """A command of the measurements as a signal: volts held, or the signal itself."""
    return command if isinstance(command, Signal) else Constant(value=float(command))


def predicted_ranges(samples: Samples, times: np.ndarray, side: int, sensor: LaserParams
                     ) -> np.ndarray:
    """Noise-free readings (m) at ``times`` from simulated samples: cubic
    interpolation of the displacement between samples (exact on the
    sample grid); NaN where the simulation was not valid."""
    from scipy.interpolate import CubicSpline
    t = samples.t
    d = samples.data[:, 1 + side]
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, d, valid = t[keep], d[keep], samples.valid[keep]
    if not valid.all() or len(t) < 4:
        return np.full(len(times), np.nan)
    period = t[1] - t[0]
    # readings within 1 ns of a sample are that sample (log times are integer ns)
    k = np.rint((times - t[0]) / period).astype(np.int64)
    on_grid = (k >= 0) & (k < len(t)) & (np.abs(t[np.clip(k, 0, len(t) - 1)] - times) < 1e-9)
    d_at = np.empty(len(times))
    d_at[on_grid] = d[k[on_grid]]
    if (~on_grid).any():
        d_at[~on_grid] = CubicSpline(t, d)(times[~on_grid])
    return sensor.standoff + SIGN[side] * d_at


def time_series_residuals(data: Measurements, keys: Sequence[str], thetas) -> list[np.ndarray]:
    """Simulated minus measured readings (um) of each parameter vector."""
    lane_scenes = scenes_at(data.scene, keys, thetas)
    out = []
    for lane_scene, samples in zip(lane_scenes, simulate_lanes(data, lane_scenes)):
        parts = []
        for side, (t, measured) in enumerate(data.readings):
            if not len(t):
                continue
            simulated = predicted_ranges(samples, t, side, lane_scene.sensor)
            r = (simulated - measured) * 1e6
            parts.append(np.where(np.isfinite(r), r, FAILED_RESIDUAL_M * 1e6))
        out.append(np.concatenate(parts))
    return out


def fit(data: Measurements, keys: Sequence[str], bounds: Sequence[str] | None = None,
        max_evaluations: int = MAX_EVALUATIONS) -> FitResult:
    """Fit ``keys`` (scene fields) to the readings of ``data`` by bounded least squares."""
    keys = unique_keys(keys)
    start = [parameter_value(data.scene, k) for k in keys]
    lower, upper = parse_bounds(bounds, keys, start, [parameter_range(data.scene, k) for k in keys])
    problem = LeastSquaresProblem(keys, start, lambda thetas: time_series_residuals(data, keys, thetas),
                       RELATIVE_STEP)
    result = problem.solve(lower, upper, max_evaluations)
    result.rms_before *= 1e-6
    result.rms_after *= 1e-6
    allowed, basis = residual_allowed(data, problem.final_residual * 1e-6)
    if not result.rms_after <= allowed:
        result.problems.append(("residual_too_large", (
            f"the residual RMS {result.rms_after:.4g} m is above what the data allow, "
            f"{allowed:.4g} m ({basis}): the model does not explain the readings")))
    result.extra = {"recording": str(data.path), "source": data.source,
                    "scene": data.scene.name, "time_base": data.time_base,
                    "sample_period_s": data.sample_period, "commands": len(data.commands),
                    "readings": data.n_readings, "skipped": data.skipped, "topics": data.topics,
                    "rms_unit": "m", "rms_allowed": allowed, "rms_allowed_basis": basis}
    if data.note:
        result.extra["scene_replaced"] = data.note
    return result


def residual_allowed(data: Measurements, residual: np.ndarray) -> tuple[float, str]:
    """The largest residual RMS (m) of a fit that explains ``data``, and what
    it rests on. Where the sensor's noise and resolution are known:
    :data:`NOISE_FACTOR` times the reading error (noise, resolution step /
    sqrt(12), float32 rounding of the Range message). Elsewhere the reading
    error is estimated from ``residual`` (m, side I then side II, in time
    order): RMS of successive differences / sqrt(2), white noise's RMS; and
    the residual must also be below :data:`SIGNAL_FRACTION` of the readings'
    RMS about their mean."""
    values = np.concatenate([v for _, v in data.readings if len(v)])
    rounding = float(np.sqrt(np.mean(np.spacing(np.abs(values).astype(np.float32))
                                     .astype(float) ** 2) / 12.0))
    if data.noise_known:
        sensor = data.scene.sensor
        error = math.sqrt(sensor.noise_std ** 2 + sensor.resolution ** 2 / 12.0 + rounding ** 2)
        return NOISE_FACTOR * error, (f"{NOISE_FACTOR:g} x the reading error {error:.3g} m: noise "
                                      f"{sensor.noise_std:g} m, resolution {sensor.resolution:g} m, "
                                      "float32 rounding")
    signal = float(np.sqrt(np.mean(np.concatenate(
        [(v - np.mean(v)) ** 2 for _, v in data.readings if len(v)]))))
    steps, start = [], 0
    for t, _ in data.readings:
        part = residual[start:start + len(t)]
        start += len(t)
        if len(part) > 1:
            steps.append(np.diff(part))
    noise = float(np.sqrt(np.mean(np.concatenate(steps) ** 2) / 2.0)) if steps else math.inf
    allowed = min(max(NOISE_FACTOR * noise, NOISE_FACTOR * rounding), SIGNAL_FRACTION * signal)
    return allowed, (f"the sensor's noise is not stated: {NOISE_FACTOR:g} x the reading noise "
                     f"{noise:.3g} m estimated from the residual's successive differences, at "
                     f"most {SIGNAL_FRACTION:g} x the readings' RMS {signal:.3g} m about their mean")


def series(data: Measurements, keys: Sequence[str], thetas) -> list[list[np.ndarray]]:
    """Simulated readings at the measurement times for each parameter vector
    (per vector, per side), for plots."""
    lane_scenes = scenes_at(data.scene, keys, thetas)
    return [[predicted_ranges(samples, t, side, sc.sensor) if len(t) else t
             for side, (t, _) in enumerate(data.readings)]
            for sc, samples in zip(lane_scenes, simulate_lanes(data, lane_scenes))]
