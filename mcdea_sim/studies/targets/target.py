"""One target: a published number and how it is measured (read from the
target file by :mod:`.file`, measured by the kinds of :mod:`.kinds`)."""

from __future__ import annotations

import dataclasses
from typing import Any

from ...params import Params


@dataclasses.dataclass(frozen=True)
class Target:
    """One published number and how it is measured."""
    name: str
    kind: str
    source: str
    value: float
    tolerance: float
    weight: float
    scene: str
    set: tuple[tuple[str, Any], ...]
    measure: Params
    measured: float | None = None     # the experiment's number, where published (not fitted)
    note: str = ""

    @property
    def overrides(self) -> dict[str, Any]:
        return dict(self.set)
