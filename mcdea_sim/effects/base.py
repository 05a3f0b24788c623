"""The effect interface: one physical effect, the terms it contributes.

The model's right-hand side is generated from the effects a scene enables
and compiled with numba, so a disabled effect costs nothing. Each effect
contributes lines of code to named slots of that right-hand side; the
lines call the effect's own compiled kernels (``kernels()``) with its
parameters as literal constants.

Names available in the generated code, for side ``k`` (0 = I, 1 = II):

=============  ==========================================================
``t``          time, s
``y``          state: ``y[0:2]`` magnet positions d, m; ``y[2:4]`` velocities, m/s;
               then the extra states of effects that own some
``u``          input array (drive signal and latched flags, see ``signals``)
``cmd{k}``     commanded voltage, V
``phi{k}``     voltage across the membrane, V (an amplifier effect may redefine it)
``d{k}``       magnet position, m; ``v{k}`` its velocity, m/s
``r{k}``       sqrt(d^2 + L^2), m (membrane slant length)
``l1_{k}``     radial stretch; ``l2_{k}`` circumferential stretch (= prestretch)
``l1dot{k}``   radial stretch rate, 1/s
``H{k}``       current thickness, m; ``E{k}`` electric field, V/m
``sig{k}``     radial true stress of the membrane, Pa (stress slot adds to it)
``f{k}``       vertical force on magnet k, N (force slot adds to it)
``s``          magnet centre distance, m (pair slot); ``fm`` repulsion, N
``dy``         state derivative (rate slot of effects with extra states)
``status``     guard status to return (see ``guards``)
=============  ==========================================================

To add a new effect:

1. Write ``mcdea_sim/effects/<name>.py`` with a frozen ``Params`` dataclass
   (fields declared with :func:`mcdea_sim.params.param`) and an
   :class:`Effect` subclass that sets ``name``, ``Params`` and the slots it
   fills, calling numba ``@njit`` kernels defined in the same file.
2. Register it in ``mcdea_sim/effects/__init__.py``.
3. The parametrized tests in ``tests/test_effects.py`` check its sign and
   equilibrium behaviour; add a case there if it has a reference value.
"""

from __future__ import annotations

from typing import Any, ClassVar

from ..device import Side
from ..params import Params


class Effect:
    """One physical effect. An effect never integrates: it only says what
    it contributes to the right-hand side."""

    #: name used in scene files
    name: ClassVar[str] = ""
    #: parameter dataclass of this effect
    Params: ClassVar[type[Params]] = Params
    #: what the effect models, one line
    summary: ClassVar[str] = ""
    #: order in which effects emit code within a slot (lower first)
    priority: ClassVar[int] = 50
    #: extra states per side that this effect owns (appended after the 4 mechanical ones)
    extra_states_per_side: ClassVar[int] = 0
    #: names of those states, per side, for outputs
    extra_state_names: ClassVar[tuple[str, ...]] = ()
    #: number of latched flags per side this effect keeps in ``u``
    flags_per_side: ClassVar[int] = 0

    def __init__(self, params: Params) -> None:
        self.params = params
        #: index of this effect's first extra state (set by the model)
        self.state_offset = -1
        #: this effect's first latched flag within a side's flag block (set by the model)
        self.flag_slot = -1

    def kernels(self) -> dict[str, Any]:
        """Compiled functions that the emitted code calls, by name."""
        return {}

    def adjust_sides(self, sides: list[Side]) -> list[Side]:
        """Change the per-side constants (asymmetry); most effects leave them."""
        return sides

    # Slots. Each returns source lines for side k (or for the pair), using the
    # names documented in the module docstring.
    def voltage(self, k: int, side: Side) -> list[str]:
        return []

    def stress(self, k: int, side: Side) -> list[str]:
        return []

    def stress_limit(self, k: int, side: Side) -> list[str]:
        return []

    def force(self, k: int, side: Side) -> list[str]:
        return []

    def pair(self) -> list[str]:
        return []

    def post_step(self, k: int, side: Side) -> list[str]:
        """Lines run after each accepted step; may set ``event`` to a guard code
        and change latched flags in ``u``."""
        return []

    def initial_extra_state(self, k: int, cmd: float) -> list[float]:
        return []

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params})"


def lit(x: float) -> str:
    """A float as an exact Python literal for generated code."""
    return repr(float(x))
