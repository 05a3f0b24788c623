"""Laser displacement sensor model: what a reading of the magnet is.

Sensor I sits above magnet I looking down, sensor II below magnet II
looking up, each at ``standoff`` from its magnet's flat-membrane position.
A reading is the distance from the sensor to the magnet:

    range_I  = standoff - d_I      (magnet I moving up comes closer)
    range_II = standoff + d_II     (magnet II moving down comes closer)

Readings outside ``[min_range, max_range]`` are out of range; REP 117 says
to report -Inf (too close), +Inf (too far) and NaN (invalid). This module
is the one place that converts between displacement and reading.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .params import ConfigError, Params, param


@dataclasses.dataclass(frozen=True)
class LaserParams(Params):
    section = "sensor"
    standoff: float = param(0.030, "m", "distance from sensor to the magnet at d = 0", 0.0, 10.0,
                            low_open=True)
    min_range: float = param(0.020, "m", "smallest measurable distance", 0.0, 10.0)
    max_range: float = param(0.040, "m", "largest measurable distance", 0.0, 10.0, low_open=True)
    noise_std: float = param(0.0, "m", "standard deviation of white measurement noise", 0.0, 1.0)
    resolution: float = param(0.0, "m", "quantisation step of readings (0: none)", 0.0, 1.0)
    field_of_view: float = param(0.001, "rad", "beam divergence reported in the message", 0.0, 3.2)

    def __post_init__(self):
        super().__post_init__()
        if self.max_range <= self.min_range:
            raise ConfigError(f"sensor.max_range = {self.max_range!r} must exceed "
                              f"min_range = {self.min_range!r}")


SIGN = (-1.0, 1.0)   # range = standoff + SIGN[side] * d


def displacement_to_range(d: np.ndarray | float, side: int, params: LaserParams,
                          valid: np.ndarray | bool = True,
                          rng: np.random.Generator | None = None) -> np.ndarray:
    """Readings (m) for displacements ``d`` of magnet ``side``, with noise and
    resolution applied and REP 117 values for out-of-range or invalid samples."""
    d = np.asarray(d, dtype=float)
    reading = params.standoff + SIGN[side] * d
    if params.noise_std > 0 and rng is not None:
        reading = reading + rng.normal(0.0, params.noise_std, size=reading.shape)
    if params.resolution > 0:
        reading = np.round(reading / params.resolution) * params.resolution
    reading = np.where(reading < params.min_range, -math.inf, reading)
    reading = np.where(reading > params.max_range, math.inf, reading)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(d)
    return np.where(ok, reading, math.nan)


def range_to_displacement(reading: np.ndarray | float, side: int, params: LaserParams) -> np.ndarray:
    """Inverse of :func:`displacement_to_range` for in-range readings (m)."""
    return (np.asarray(reading, dtype=float) - params.standoff) * SIGN[side]
