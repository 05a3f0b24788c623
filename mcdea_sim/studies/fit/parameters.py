"""The parameters of a fit: their values and ranges in a scene
(:mod:`mcdea_sim.keys`), the ``--params`` list, the ``--bounds``, and the
scene at each parameter vector."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ... import keys, scenes
from ...checks import range_text
from ...keys import keyed_items, span_of
from ...params import ConfigError
from ...scenes import Scene
from .result import FitError

#: default bounds: this factor below and above the start value
DEFAULT_BOUND_FACTOR = 3.0


def parameter_value(scene: Scene, key: str) -> float:
    """The value of a parameter key (:mod:`mcdea_sim.keys`: ``drive.freq``,
    ``device.gap``, ``effects.viscosity.eta``, ``sensor.standoff``,
    ``drive.I.dc``); a :class:`FitError` naming what exists when the scene
    has no such number."""
    return _parameter(scene, key).value


def parameter_range(scene: Scene, key: str) -> tuple[float, float]:
    """The range a scene allows for ``key`` (``-inf``/``inf`` where open-ended;
    an open end moved inside by a relative 1e-9)."""
    return _parameter(scene, key).bounds()


def _parameter(scene: Scene, key: str) -> keys.Parameter:
    try:
        return keys.lookup(scene, key)
    except ConfigError as exc:
        raise FitError(f"--params {key}: {exc}") from None


def parse_bounds(items: Sequence[str] | None, keys: Sequence[str], start: Sequence[float],
                 allowed: Sequence[tuple[float, float]] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``KEY=LO:HI`` items -> lower and upper bounds (physical units); the
    default is a factor :data:`DEFAULT_BOUND_FACTOR` either side of the start,
    within the range the scene allows (``allowed``, per key)."""
    allowed = list(allowed or [(-math.inf, math.inf)] * len(keys))
    lo = np.array([max(min(s / DEFAULT_BOUND_FACTOR, s * DEFAULT_BOUND_FACTOR), a[0])
                   for s, a in zip(start, allowed)])
    hi = np.array([min(max(s / DEFAULT_BOUND_FACTOR, s * DEFAULT_BOUND_FACTOR), a[1])
                   for s, a in zip(start, allowed)])
    for item, key, text in keyed_items(items, keys, "--bounds", "KEY=LO:HI",
                                              error=FitError):
        low, high = span_of(text, "--bounds", item, error=FitError)
        if not (math.isfinite(low) and math.isfinite(high)):
            raise FitError(f"--bounds {item!r}: LO and HI must be finite numbers")
        if not low < high:
            raise FitError(f"--bounds {item!r}: LO must be below HI")
        i = list(keys).index(key)
        if low < allowed[i][0] or high > allowed[i][1]:
            raise FitError(f"--bounds {item!r}: the scene allows {key} only within "
                           f"{range_text(*allowed[i])}")
        lo[i], hi[i] = low, high
    for key, s, a, b in zip(keys, start, lo, hi):
        if s == 0.0:
            raise FitError(f"--params {key}: the start value is 0; parameters are scaled by "
                           "their start, give a non-zero one with --set")
        if not a < s < b:
            raise FitError(f"--bounds {key}={range_text(a, b)[1:-1].replace(', ', ':')} exclude "
                           f"the start value {s:g} (change the start with --set {key}=...)")
    return lo, hi


def unique_keys(keys: Sequence[str]) -> list[str]:
    keys = [k.strip() for k in keys if k.strip()]
    if not keys:
        raise FitError("--params: name at least one parameter, e.g. device.gap")
    if len(set(keys)) != len(keys):
        raise FitError(f"--params {','.join(keys)}: a parameter is named twice")
    return keys


def scenes_at(scene: Scene, keys: Sequence[str], thetas: Sequence[np.ndarray]) -> list[Scene]:
    return [scenes.with_overrides(scene, {k: float(v) for k, v in zip(keys, theta)})
            for theta in thetas]
