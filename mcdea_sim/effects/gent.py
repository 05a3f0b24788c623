"""Gent hyperelastic membrane (neo-Hookean as the ``law: neo_hookean`` option)."""

from __future__ import annotations

import dataclasses
import math

from ..params import Params, param
from .base import Effect, latched_flag

#: the compiled functions of the Gent law, in :mod:`mcdea_sim.effect_kernels`
#: (importing numba only when one is used); still importable from here
KERNELS = ("first_invariant", "locking_margin", "gent_stress", "gent_stress_sq",
           "neo_hookean_stress")


def __getattr__(name: str):
    if name in KERNELS:
        from .. import effect_kernels
        return getattr(effect_kernels, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def gent_energy_density(l1: float, l2: float, mu: float, locking: float) -> float:
    """Strain energy per reference volume, J/m^3 (for energy checks)."""
    from .. import effect_kernels
    i1 = effect_kernels.first_invariant(l1, l2)[0]
    if math.isinf(locking):
        return 0.5 * mu * (i1 - 3.0)
    return -0.5 * mu * locking * math.log(effect_kernels.locking_margin(i1, locking))


@dataclasses.dataclass(frozen=True)
class GentParams(Params):
    section = "effects.gent"
    shear_modulus: float = param(431.5e3, "Pa", "shear modulus mu", 0.0, 1e10, low_open=True)
    locking: float = param(11.35, "-", "Gent limiting-stretch constant J", 0.0, 1e6,
                           low_open=True)
    law: str = param("gent", "", "hyperelastic law", choices=("gent", "neo_hookean"))
    lock_warning: float = param(0.0, "-", "report a near_lock event when the locking margin "
                                "1 - (I1 - 3)/J falls below this (0: off; re-armed above twice it)",
                                0.0, 0.5)


class Gent(Effect):
    name = "gent"
    Params = GentParams
    summary = "membrane elasticity (Gent, or neo-Hookean with law: neo_hookean)"
    priority = 10
    flags_per_side = 1

    def parameters(self, sides):
        p = self.params
        return {"mu": p.shear_modulus, "locking": p.locking, "inv_locking": 1.0 / p.locking,
                "warn": p.lock_warning, "rearm": 2.0 * p.lock_warning}

    def variant(self):
        # the near-lock check is code after every step: only there when asked for
        return (self.params.law, self.params.lock_warning > 0.0)

    def kernels(self):
        from .. import effect_kernels
        return {"gent_stress_sq": effect_kernels.gent_stress_sq}

    def stress(self, k, side):
        if self.params.law == "neo_hookean":
            return [f"sig{k} += {self.p('mu')} * (l1sq{k} - l3sq{k})"]
        el, margin = self.local("stress", k), self.local("margin", k)
        return [
            (f"{el}, {margin} = gent_stress_sq(l1sq{k}, l2sq{k}, l3sq{k}, {self.p('mu')}, "
             f"{self.p('inv_locking')})"),
            f"if {margin} <= 0.0:",
            "    return GENT_LOCK",
            f"sig{k} += {el}",
        ]

    def post_step(self, k, side):
        if self.params.lock_warning <= 0.0 or self.params.law != "gent":
            return []
        margin = self.local("margin", k)
        return latched_flag(self.flag(k), on=f"{margin} < {self.p('warn')}",
                            off=f"{margin} > {self.p('rearm')}", on_event=f"NEAR_LOCK + {k}")

    def limit_margins(self, k, side, y):
        """The locking margin ``1 - (I1 - 3)/J`` of the membrane (none for a
        neo-Hookean one, which does not lock)."""
        if self.params.law != "gent":
            return {}
        from .. import effect_kernels, ground_kernels
        L, lp = side.annulus_width, side.prestretch
        _, l1 = ground_kernels.membrane_stretch(float(y[k]), L, L ** 2, lp)
        i1, _ = effect_kernels.first_invariant(l1, lp)
        return {"locking_margin": float(effect_kernels.locking_margin(i1, self.params.locking))}

    def energy_density(self, l1: float, l2: float) -> float:
        p = self.params
        locking = math.inf if p.law == "neo_hookean" else p.locking
        return gent_energy_density(l1, l2, p.shear_modulus, locking)
