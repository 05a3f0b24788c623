"""What a target's measurement found (:class:`Measurement`), its residuals
in tolerances (:func:`residuals`), and the helpers every kind's measurement
shares: the key of a computation in an :class:`~.evaluation.Evaluation`'s
cache and the ``--set`` arguments of the command that measures it."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from .target import Target

#: residual of a target whose measurement found nothing to measure (no
#: peak of that kind, no fold) or failed, in tolerances
MISSING_RESIDUAL = 3.0
#: gap (``1 - |mu|`` of the multiplier nearest -1) counted as one
#: tolerance in the existence residual of a period doubling: a period
#: doubling that is missing is a qualitative miss, so a multiplier 0.3 %
#: short of -1 already costs :data:`MISSING_RESIDUAL`
MULTIPLIER_GAP_SCALE = 0.001
#: a growth rate (1/s) this far below zero counts one tolerance (onset)
GROWTH_GAP_SCALE = 0.5
#: unit of a measurement's gap -> the gap counted as one tolerance ("flag":
#: present or not, the gap is 1)
GAP_SCALES = {"multiplier": MULTIPLIER_GAP_SCALE, "growth": GROWTH_GAP_SCALE, "flag": 1.0}


class Point(Protocol):
    """What a measurement uses of the parameter point it runs at (an
    :class:`~.evaluation.Evaluation`, which dispatches to the kinds and so
    stands above them): the scene overrides of a target there, and the
    computations shared between targets."""

    def overrides(self, target: Target) -> dict[str, Any]: ...

    def cached(self, key: tuple, compute: Callable[[], Any]) -> Any: ...


@dataclasses.dataclass
class Measurement:
    """What one target's measurement found.

    ``value`` is in the target's unit. ``exists`` says whether the thing
    measured was found; where not, ``value`` is the continuous stand-in
    (module docstring) or None (nothing to stand in) and ``gap`` how far
    it is from existing (0 when it exists)."""
    value: float | None
    exists: bool
    gap: float = 0.0
    gap_unit: str = "flag"     # a key of GAP_SCALES
    detail: dict = dataclasses.field(default_factory=dict)
    failure: str = ""

    def as_dict(self) -> dict:
        return {"value": self.value, "exists": self.exists, "gap": self.gap,
                "gap_unit": self.gap_unit, "detail": self.detail, "failure": self.failure}

    @classmethod
    def from_dict(cls, d: Mapping) -> Measurement:
        return cls(d["value"], d["exists"], d.get("gap", 0.0), d.get("gap_unit", "flag"),
                   dict(d.get("detail", {})), d.get("failure", ""))


def residuals(target: Target, m: Measurement) -> tuple[float, float]:
    """``(value residual, existence residual)`` of a measurement, in
    tolerances and weighted: ``(value - published) / tolerance`` and
    ``gap`` over its unit's scale (:data:`GAP_SCALES`; at most
    :data:`MISSING_RESIDUAL`, and that where there is nothing
    to measure)."""
    w = math.sqrt(target.weight)
    if m.value is None:
        return 0.0, w * MISSING_RESIDUAL
    r_value = (m.value - target.value) / target.tolerance
    r_exist = 0.0 if m.exists else min(MISSING_RESIDUAL,
                                                   max(m.gap, 0.0) / GAP_SCALES[m.gap_unit])
    return w * r_value, w * r_exist


def met(target: Target, m: Measurement) -> bool:
    """Within the tolerance and found."""
    return m.exists and m.value is not None and abs(m.value - target.value) <= target.tolerance


def cache_key(target: Target, ev: Point, *extra) -> tuple:
    return (target.scene, tuple(sorted((k, repr(v)) for k, v in ev.overrides(target).items())),
            *extra)


def set_args(overrides: Mapping[str, Any]) -> str:
    return "".join(f" --set {k}={v!r}" if isinstance(v, float) else f" --set {k}={v}"
                   for k, v in overrides.items())
