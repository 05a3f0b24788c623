"""Dielectric breakdown: a field above the film's strength removes the field
for good (a latched fault: the electrodes short)."""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from ..signals import U_ENABLED, U_SIDE
from .base import Effect


@dataclasses.dataclass(frozen=True)
class BreakdownParams(Params):
    section = "effects.breakdown"
    field: float = param(90e6, "V/m", "breakdown field strength (silicone: 80-100 V/um)",
                         0.0, 1e10, low_open=True)


class Breakdown(Effect):
    name = "breakdown"
    Params = BreakdownParams
    summary = "field above the breakdown strength removes the field (latched fault)"
    priority = 80

    def parameters(self, sides):
        return {"field": self.params.field}

    def voltage(self, k, side):
        return [f"phi{k} = phi{k} * u[{k * U_SIDE + U_ENABLED}]"]

    def post_step(self, k, side):
        enabled = f"u[{k * U_SIDE + U_ENABLED}]"
        return [
            f"if {enabled} != 0.0 and abs(E{k}) > {self.p('field')}:",
            f"    {enabled} = 0.0",
            f"    event = BREAKDOWN + {k}",
        ]
