"""Magnet repulsion, power-law fit ``F = k s^-z``."""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from .base import Effect


@dataclasses.dataclass(frozen=True)
class MagnetParams(Params):
    section = "effects.magnets"
    k: float = param(0.0025, "N m^z", "repulsion coefficient (s in metres)", 0.0, 1e6)
    z: float = param(0.93, "-", "repulsion exponent", 0.0, 10.0, low_open=True)


class Magnets(Effect):
    """Repulsion pushing the top magnet up and the bottom one down. A centre
    distance at or below zero is a guard (the step is rejected)."""

    name = "magnets"
    Params = MagnetParams
    summary = "magnet repulsion k s^-z between the two magnets"
    priority = 10

    def parameters(self, sides):
        return {"k": self.params.k, "minus_z": -self.params.z}

    def pair(self):
        return [
            "if s <= 0.0:",
            "    return MAGNET_CONTACT",
            f"fm = {self.p('k')} * s ** {self.p('minus_z')}",
            "f0 += fm",
            "f1 -= fm",
        ]

    def potential(self, s: float) -> float:
        """Potential energy of the repulsion, J (zero at infinity for z > 1)."""
        p = self.params
        if p.z == 1.0:
            import math
            return -p.k * math.log(s)
        return p.k * s ** (1.0 - p.z) / (p.z - 1.0)
