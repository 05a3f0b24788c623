"""High-voltage amplifier and electrode RC: first-order lag, slew limit, rails."""

from __future__ import annotations

import dataclasses

from ..params import ConfigError, Params, param
from .base import Effect


def __getattr__(name: str):
    # the compiled amplifier_rate lives in mcdea_sim.effect_kernels (numba
    # is imported when it is first used); still importable from here
    if name == "amplifier_rate":
        from .. import effect_kernels
        return effect_kernels.amplifier_rate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclasses.dataclass(frozen=True)
class AmplifierParams(Params):
    section = "effects.amplifier"
    time_constant: float = param(1e-4, "s", "first-order lag (amplifier and electrode RC)",
                                 0.0, 10.0, low_open=True)
    slew_rate: float = param(1e8, "V/s", "largest rate of change of the output",
                             0.0, 1e12, low_open=True)
    v_min: float = param(0.0, "V", "lower rail", -1e6, 1e6)
    v_max: float = param(5000.0, "V", "upper rail", -1e6, 1e6)

    def __post_init__(self):
        super().__post_init__()
        if self.v_max <= self.v_min:
            raise ConfigError(f"{self.section}.v_max = {self.v_max!r} must be above v_min = {self.v_min!r}")


class Amplifier(Effect):
    """Owns one state per side: the voltage actually across the membrane."""

    name = "amplifier"
    Params = AmplifierParams
    summary = "amplifier stage: first-order lag, slew limit, voltage rails (one state per side)"
    priority = 10
    extra_states_per_side = 1
    extra_state_names = ("amp",)
    extra_state_units = ("V",)

    def parameters(self, sides):
        p = self.params
        return {"tau": p.time_constant, "slew": p.slew_rate, "v_min": p.v_min, "v_max": p.v_max}

    def kernels(self):
        from .. import effect_kernels
        return {"amplifier_rate": effect_kernels.amplifier_rate}

    def voltage(self, k, side):
        i = self.state(k)
        return [
            f"phi{k} = y[{i}]",
            (f"dy[{i}] = amplifier_rate(cmd{k}, y[{i}], {self.p('tau')}, {self.p('slew')}, "
             f"{self.p('v_min')}, {self.p('v_max')})"),
        ]

    def initial_extra_state(self, k, cmd):
        return [min(max(cmd, self.params.v_min), self.params.v_max)]
