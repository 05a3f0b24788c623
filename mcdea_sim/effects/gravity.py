"""Gravity on the magnet assemblies (the paper ignores it)."""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from .base import Effect


@dataclasses.dataclass(frozen=True)
class GravityParams(Params):
    section = "effects.gravity"
    g: float = param(9.81, "m/s^2", "gravitational acceleration, acting downwards", -100.0, 100.0)


class Gravity(Effect):
    name = "gravity"
    Params = GravityParams
    summary = "weight m g of each magnet assembly, downwards"
    priority = 60

    def parameters(self, sides):
        # weight of each side's moving mass, N
        return {"weight": (sides[0].mass * self.params.g, sides[1].mass * self.params.g)}

    def force(self, k, side):
        return [f"f{k} -= {self.p('weight', k)}"]
