"""Tension-only membrane: a membrane wrinkles instead of carrying compression."""

from __future__ import annotations

import dataclasses

from ..params import Params
from .base import Effect, latched_flag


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
        raw = self.local("raw_stress", k)
        return [f"{raw} = sig{k}", f"if sig{k} < 0.0:", f"    sig{k} = 0.0"]

    def post_step(self, k, side):
        raw = self.local("raw_stress", k)
        return latched_flag(self.flag(k), on=f"{raw} < 0.0", off=f"{raw} >= 0.0",
                            on_event=f"SLACK + {k}", off_event=f"TAUT + {k}")
