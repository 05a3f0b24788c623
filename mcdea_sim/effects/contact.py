"""Magnet contact: the two magnets touch when their centre distance falls to
``contact_distance`` and press on each other with a Hertz-type penalty force.

Without this effect the model has nothing to stop the magnets, and a centre
distance at or below zero is a guard (the step is rejected, and at last the
step fails). With it, the magnets bounce: the contact force is

``F_c = k * delta^n * (1 + c * delta_dot)``, ``delta = contact_distance - s``

(Hunt and Crossley's dissipative Hertz law: ``n = 1.5`` for two elastic
bodies touching at a point, ``c`` the damping that sets the coefficient of
restitution, about ``1 - 2 c v_impact / 3`` for small ``c v``). It never pulls
(``F_c >= 0``). It pushes the top magnet up and the bottom one down, like the
repulsion. Post-step events: ``contact`` when the magnets touch, ``separated``
when they part.

The default stiffness gives a penetration of a few tens of micrometres at an
impact speed of 1 m/s; such a contact lasts a fraction of a millisecond, so
scenes with contact want an adaptive method (``dopri5``).
"""

from __future__ import annotations

import dataclasses

from ..params import Params, param
from .base import Effect, latched_flag


@dataclasses.dataclass(frozen=True)
class ContactParams(Params):
    section = "effects.contact"
    contact_distance: float = param(0.5e-3, "m", "magnet centre distance at which the magnets "
                                    "touch (the magnet thickness; not published)",
                                    0.0, 1.0, low_open=True)
    stiffness: float = param(5e7, "N/m^n", "contact stiffness k", 0.0, 1e15, low_open=True)
    exponent: float = param(1.5, "-", "force exponent n (Hertz: 1.5)", 1.0, 3.0)
    damping: float = param(0.1, "s/m", "Hunt-Crossley damping c", 0.0, 1e3)


class Contact(Effect):
    """Penalty contact between the two magnets (uses side I's flag slot to
    remember whether they touch)."""

    name = "contact"
    Params = ContactParams
    summary = "magnets touch at contact_distance: Hertz penalty with Hunt-Crossley damping"
    priority = 20
    flags_per_side = 1

    def parameters(self, sides):
        p = self.params
        return {"distance": p.contact_distance, "stiffness": p.stiffness,
                "exponent": p.exponent, "damping": p.damping}

    def pair(self):
        pen, fc = self.local("penetration"), self.local("force")
        return [
            f"{pen} = {self.p('distance')} - s",
            f"if {pen} > 0.0:",
            # closing speed of the magnets: ds/dt = v0 - v1
            (f"    {fc} = {self.p('stiffness')} * {pen} ** {self.p('exponent')} * "
             f"(1.0 - {self.p('damping')} * (v0 - v1))"),
            f"    if {fc} > 0.0:",
            f"        f0 += {fc}",
            f"        f1 -= {fc}",
        ]

    def post_step(self, k, side):
        if k != 0:
            return []
        pen = self.local("penetration")
        return latched_flag(self.flag(0), on=f"{pen} > 0.0", off=f"{pen} <= 0.0",
                            on_event="CONTACT", off_event="SEPARATED")
