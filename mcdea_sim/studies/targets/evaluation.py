"""One parameter point: :class:`Evaluation` measures targets by their kind
(:data:`~.kinds.KINDS`) and keeps what it computed, so targets measured
from the same computation share it."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ...params import ConfigError, is_finite_number
from .. import orbits
from .kinds import KINDS
from .measurement import Measurement
from .target import Target


class Evaluation:
    """Everything computed at one parameter point, shared by the targets.

    Parameters
    ----------
    values:
        Scene keys -> values set on every target's scene (the calibrated
        parameters, and ``--set`` values).
    """

    def __init__(self, values: Mapping[str, float] | None = None) -> None:
        self.values = {k: float(v) if is_finite_number(v) else v
                       for k, v in (values or {}).items()}
        self._cache: dict[tuple, Any] = {}

    def overrides(self, target: Target) -> dict[str, Any]:
        return {**target.overrides, **self.values}

    def cached(self, key: tuple, compute: Callable[[], Any]) -> Any:
        if key not in self._cache:
            try:
                self._cache[key] = (True, compute())
            except (ConfigError, orbits.OrbitFailure, ArithmeticError, ValueError) as exc:
                reason = exc.reason if isinstance(exc, orbits.OrbitFailure) else str(exc)
                self._cache[key] = (False, " ".join(reason.split()))
        ok, result = self._cache[key]
        if not ok:
            raise _Failed(result)
        return result

    def measure(self, target: Target) -> Measurement:
        try:
            return KINDS[target.kind].measure(self, target)
        except _Failed as exc:
            return Measurement(None, False, failure=str(exc))

    def measure_all(self, targets: Sequence[Target]) -> dict[str, Measurement]:
        return {t.name: self.measure(t) for t in targets}


class _Failed(Exception):
    pass
