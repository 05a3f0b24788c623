"""Tension-only membrane: a membrane wrinkles instead of carrying compression."""

from __future__ import annotations

import dataclasses

from ..params import Params
from ..signals import U_FLAGS
from .base import Effect


@dataclasses.dataclass(frozen=True)
class TensionOnlyParams(Params):
    section = "effects.tension_only"


class TensionOnly(Effect):
    """Clamps the total radial stress at zero from below and reports the
    moments a membrane goes slack and becomes taut again."""

    name = "tension_only"
    Params = TensionOnlyParams
    summary = "no compressive stress: the membrane goes slack (events slack/taut)"
    priority = 90
    flags_per_side = 1

    def stress_limit(self, k, side):
        # the unclamped stress is kept: the post-step check needs its sign
        return [f"sraw{k} = sig{k}", f"if sig{k} < 0.0:", f"    sig{k} = 0.0"]

    def post_step(self, k, side):
        flag = f"u[{k} * U_SIDE + {U_FLAGS + self.flag_slot}]"
        return [
            f"if sraw{k} < 0.0 and {flag} == 0.0:",
            f"    {flag} = 1.0",
            f"    event = SLACK + {k}",
            f"elif sraw{k} >= 0.0 and {flag} == 1.0:",
            f"    {flag} = 0.0",
            f"    event = TAUT + {k}",
        ]
