"""Laser displacement sensor model: what a reading of the magnet is.

Sensor I sits above magnet I looking down, sensor II below magnet II
looking up, each at ``standoff`` from its magnet's flat-membrane position.
A reading is the distance from the sensor to the magnet:

    range_I  = standoff - d_I      (magnet I moving up comes closer)
    range_II = standoff + d_II     (magnet II moving down comes closer)

Readings outside ``[min_range, max_range]`` are out of range; REP 117 says
to report -Inf (too close), +Inf (too far) and NaN (invalid). This module
is the one place that converts between displacement and reading.

Where the lasers sit (the device's URDF, ``urdf/mcdea.urdf``, states the
same): in the device frame, z up, origin midway between the two magnet
centres when both membranes are flat (``device.gap`` apart), magnet I's
flat position is ``z = +gap/2`` and magnet II's ``z = -gap/2``; laser I is
at ``z = gap/2 + standoff`` with its beam pointing down, laser II at
``z = -gap/2 - standoff`` pointing up (:func:`laser_height`, :data:`BEAM`).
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
#: vertical direction each beam points in (up positive): laser I looks down
#: at magnet I, laser II up at magnet II (so SIGN = -BEAM)
BEAM = (-1.0, 1.0)
#: vertical position of each magnet's flat-state centre, in units of the gap
MAGNET_HEIGHT = (0.5, -0.5)


def magnet_height(side: int, gap: float) -> float:
    """Height of magnet ``side``'s centre with its membrane flat, m, in the
    device frame (origin midway between the magnets, z up; ``gap``: the
    flat-state magnet centre distance, m)."""
    return MAGNET_HEIGHT[side] * gap


def laser_height(side: int, params: LaserParams, gap: float) -> float:
    """Height of laser ``side`` in the device frame, m: ``standoff`` from its
    magnet's flat position, on the side its beam comes from."""
    return magnet_height(side, gap) - BEAM[side] * params.standoff


def reading_variance(params: LaserParams) -> float:
    """Variance of a reading about the true distance, m^2: the white noise
    plus the quantisation (uniform over one ``resolution`` step: q^2 / 12)."""
    return params.noise_std ** 2 + params.resolution ** 2 / 12.0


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
