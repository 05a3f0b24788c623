"""Maxwell pressure: the electric field squeezes the membrane."""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from .base import Effect

#: vacuum permittivity, F/m
EPS0 = 8.8541878128e-12


@dataclasses.dataclass(frozen=True)
class MaxwellParams(Params):
    section = "effects.maxwell"
    permittivity: float = param(2.8, "-", "relative permittivity eps_r", 1.0, 1e4)


class Maxwell(Effect):
    """``sig -= eps0 eps_r E^2`` with ``E = phi / H``."""

    name = "maxwell"
    Params = MaxwellParams
    summary = "Maxwell stress of the field: -eps0 eps_r E^2"
    priority = 20

    def parameters(self, sides):
        return {"eps": EPS0 * self.params.permittivity}   # absolute permittivity, F/m

    def stress(self, k, side):
        return [f"sig{k} -= {self.p('eps')} * Esq{k}"]
