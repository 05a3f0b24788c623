"""Gravity on the magnet assemblies (the paper ignores it)."""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from .base import Effect, lit


@dataclasses.dataclass(frozen=True)
class GravityParams(Params):
    section = "effects.gravity"
    g: float = param(9.81, "m/s^2", "gravitational acceleration, acting downwards", -100.0, 100.0)


class Gravity(Effect):
    name = "gravity"
    Params = GravityParams
    summary = "weight m g of each magnet assembly, downwards"
    priority = 60

    def force(self, k, side):
        return [f"f{k} -= {lit(side.mass * self.params.g)}"]
