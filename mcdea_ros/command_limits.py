"""What the device node does with a voltage command that arrives on a topic.

A command is refused when it is not a finite number or lies more than
``reject_margin`` volts outside ``[v_min, v_max]`` (almost certainly a unit
or sign error; the last good voltage stays applied). A command outside the
limits but within the margin is clamped to the nearest limit. Everything
else is applied as is.
"""

from __future__ import annotations

import dataclasses
import math

ACCEPTED = "accepted"
CLAMPED = "clamped"
REJECTED_NONFINITE = "rejected_nonfinite"
REJECTED_FAR = "rejected_out_of_range"


@dataclasses.dataclass(frozen=True)
class CommandLimits:
    """Voltage limits of a membrane command, V."""
    v_min: float = 0.0
    v_max: float = 5000.0
    reject_margin: float = 1000.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.v_min) and math.isfinite(self.v_max)) or self.v_max <= self.v_min:
            raise ValueError(f"v_max = {self.v_max!r} must be a finite number above "
                             f"v_min = {self.v_min!r}")
        if not math.isfinite(self.reject_margin) or self.reject_margin < 0:
            raise ValueError(f"reject_margin = {self.reject_margin!r}: must be >= 0 V")

    def check(self, volts: float) -> tuple[float | None, str]:
        """``(volts to apply or None when refused, outcome)``."""
        if not math.isfinite(volts):
            return None, REJECTED_NONFINITE
        if volts < self.v_min - self.reject_margin or volts > self.v_max + self.reject_margin:
            return None, REJECTED_FAR
        if volts < self.v_min:
            return self.v_min, CLAMPED
        if volts > self.v_max:
            return self.v_max, CLAMPED
        return float(volts), ACCEPTED
