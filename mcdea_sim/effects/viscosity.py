"""Kelvin-Voigt viscosity: a dashpot in parallel with the elastic membrane."""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from .base import Effect


@dataclasses.dataclass(frozen=True)
class ViscosityParams(Params):
    section = "effects.viscosity"
    eta: float = param(550.0, "Pa s", "Kelvin-Voigt viscosity", 0.0, 1e12)


class Viscosity(Effect):
    """``sig_v = eta * l1dot / l1``."""

    name = "viscosity"
    Params = ViscosityParams
    summary = "Kelvin-Voigt dashpot in parallel: sig_v = eta l1dot / l1"
    priority = 30

    def parameters(self, sides):
        return {"eta": self.params.eta}

    def stress(self, k, side):
        return [f"sig{k} += {self.p('eta')} * strain_rate{k}"]
