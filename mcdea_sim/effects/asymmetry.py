"""Unequal sides: side II differs from side I (the paper blames such
asymmetry for reduced stability in experiments)."""

from __future__ import annotations

import dataclasses

from ..device import Side
from ..params import Params, param
from .base import Effect


@dataclasses.dataclass(frozen=True)
class AsymmetryParams(Params):
    section = "effects.asymmetry"
    mass_factor: float = param(1.0, "-", "side II mass / side I mass", 0.0, 100.0, low_open=True)
    prestretch_factor: float = param(1.0, "-", "side II prestretch / side I prestretch",
                                     0.5, 2.0)
    thickness_factor: float = param(1.0, "-", "side II thickness / side I thickness",
                                    0.0, 100.0, low_open=True)


class Asymmetry(Effect):
    name = "asymmetry"
    Params = AsymmetryParams
    summary = "side II mass, prestretch or thickness scaled relative to side I"
    priority = 0

    def adjust_sides(self, sides):
        p = self.params
        second = sides[1]
        sides[1] = Side(magnet_radius=second.magnet_radius, annulus_width=second.annulus_width,
                        thickness=second.thickness * p.thickness_factor,
                        prestretch=max(1.0, second.prestretch * p.prestretch_factor),
                        mass=second.mass * p.mass_factor)
        return sides
