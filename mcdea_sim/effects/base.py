"""The effect interface: one physical effect, what it reads and contributes.

The model's right-hand side is generated from the effects a scene enables
and compiled with numba, so a disabled effect costs nothing. Parameter
values are never written into that code: each effect declares its
parameters (:meth:`Effect.parameters`), the model lays them out in the
input array ``u`` and the generated code reads them from there, so a new
value (``--set``, the Python API, a node parameter) costs no compile. The
code depends only on which effects are enabled and on the options that
choose code (:meth:`Effect.variant`, e.g. ``gent.law``).

Each effect contributes lines of code to named slots of the right-hand
side. The contract of every slot is checked when the model is generated
(:func:`mcdea_sim.model.check_contract`): an effect reads only the shared
names below, its own parameters (``self.p(name, k)``), its own locals
(``self.local(name, k)``) and the names it declares in :meth:`kernels`;
it writes only the outputs of the slot it fills and its own locals. No
effect can see another effect's locals, so each can be built and tested
on its own (``tests/test_effects.py``).

Prefer the squared and reciprocal names (``l1sq``, ``l3sq``, ``Esq``,
``strain_rate``) to ``r``, ``l1_``, ``H``, ``E`` and ``l1dot``: they cost no
square root and no division, and the ``taylor`` method turns each
operation into a series (a product or quotient costs order squared).

Shared names, for side ``k`` (0 = I, 1 = II):

=============  ==========================================================
``t``          time, s
``y``          state: ``y[0:2]`` magnet positions d, m; ``y[2:4]`` velocities, m/s;
               then the extra states of effects that own some
``u``          input array (drive signals, latched flags, parameters; see ``signals``)
``dy``         state derivative (voltage slot of effects with extra states writes its rows)
``cmd{k}``     commanded voltage, V
``phi{k}``     voltage across the membrane, V (voltage slot may redefine it)
``d{k}``       magnet position, m; ``v{k}`` its velocity, m/s
``r{k}``       sqrt(d^2 + L^2), m (membrane slant length); ``r2_{k}`` its square,
               m^2, ``ir2_{k}`` = 1 / r2_{k}
``l1_{k}``     radial stretch; ``l2_{k}`` circumferential stretch (= prestretch)
``l1sq{k}``    l1^2; ``l2sq{k}`` l2^2; ``l3sq{k}`` (l1 l2)^-2, the thickness stretch squared
``l1dot{k}``   radial stretch rate, 1/s; ``strain_rate{k}`` = l1dot / l1, 1/s
``H{k}``       current thickness, m; ``E{k}`` electric field, V/m; ``Esq{k}`` E^2
``sig{k}``     radial true stress of the membrane, Pa (stress slots add to it)
``f{k}``       vertical force on magnet k, N (force and pair slots add to it)
``s``          magnet centre distance, m (pair slot); ``fm`` repulsion, N
``m{k}``       moving mass of side k, kg (a device parameter)
``event``      post-step slot: the event code to report (see ``codes``)
=============  ==========================================================

Slots and what each may write: ``voltage`` (``phi{k}``, rows of ``dy``),
``stress`` and ``stress_limit`` (``sig{k}``), ``force`` (``f{k}``),
``pair`` (``f0``, ``f1``, ``fm``), ``post_step`` (``event`` and the
effect's latched flags in ``u``). Slots of the right-hand side may
``return`` a guard code.

To add a new effect:

1. Write ``mcdea_sim/effects/<name>.py`` with a frozen ``Params`` dataclass
   (fields declared with :func:`mcdea_sim.params.param`) and an
   :class:`Effect` subclass that sets ``name``, ``Params``, returns its
   parameter values from ``parameters`` and fills the slots it needs with
   lines that use ``self.p(...)`` and ``self.local(...)``, calling numba
   ``@njit`` kernels defined in :mod:`mcdea_sim.effect_kernels` (not in
   the effect's file: every effect module is imported at start-up, and
   commands that compile nothing do not import numba; ``kernels`` imports
   them when the model is compiled, ``tests/test_startup.py`` checks).
2. That is all: the registry (``effects.REGISTRY``) finds every
   :class:`Effect` subclass with a ``name`` in this package's modules itself.
3. The parametrized tests in ``tests/test_effects.py`` build it alone,
   check its contract and its sign and equilibrium behaviour; add a case
   there if it has a reference value.
4. Give it a row in the effects tables of ``docs/model.md`` and the
   README (its fields are listed in the scene reference from its ``Params``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

from ..device import Side
from ..params import Params
from ..signals import U_FLAGS, U_SIDE

#: what a parameter value may be: one number, or one per side (I, II)
ParamValue = float | tuple[float, float]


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
    #: units of those states ("V", "m", ...; sets their weight in error norms)
    extra_state_units: ClassVar[tuple[str, ...]] = ()
    #: number of latched flags per side this effect keeps in ``u``
    flags_per_side: ClassVar[int] = 0

    def __init__(self, params: Params) -> None:
        self.params = params
        #: index of this effect's first extra state (set by the model)
        self.state_offset = -1
        #: this effect's first latched flag within a side's flag block (set by the model)
        self.flag_slot = -1

    # ---- what the effect declares ------------------------------------------
    def parameters(self, sides: Sequence[Side]) -> dict[str, ParamValue]:
        """Values the generated code reads, by name (SI units; a pair for a
        value per side). Changing one costs no compile."""
        return {}

    def variant(self) -> tuple:
        """Options that choose code rather than values (part of the kernel's key)."""
        return ()

    def kernels(self) -> dict[str, Any]:
        """Compiled functions that the emitted code calls, by name."""
        return {}

    def adjust_sides(self, sides: list[Side]) -> list[Side]:
        """Change the per-side constants (asymmetry); most effects leave them."""
        return sides

    # ---- names in the generated code ------------------------------------------
    def p(self, name: str, k: int | None = None) -> str:
        """Generated name of parameter ``name`` (of side ``k`` for a per-side value)."""
        return f"p_{self.name}_{name}" + ("" if k is None else f"_{k}")

    def local(self, name: str, k: int | None = None) -> str:
        """Generated name of a local of this effect (shared between its own slots only)."""
        return f"{self.name}_{name}" + ("" if k is None else f"_{k}")

    def flag(self, k: int, index: int = 0) -> str:
        """Latched flag ``index`` of side ``k`` of this effect, in ``u``."""
        return f"u[{k * U_SIDE + U_FLAGS + self.flag_slot + index}]"

    def state(self, k: int, index: int = 0) -> int:
        """Index in ``y`` of this effect's extra state ``index`` of side ``k``."""
        return self.state_offset + k * self.extra_states_per_side + index

    # ---- slots: source lines for side k (or for the pair) ------------------------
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
        and change this effect's latched flags in ``u``."""
        return []

    def initial_extra_state(self, k: int, cmd: float) -> list[float]:
        return []

    # ---- what the effect says about a state -------------------------------------
    def limit_margins(self, k: int, side: Side, y: Sequence[float]) -> dict[str, float]:
        """How far side ``k`` of state ``y`` is from the physical limits this
        effect guards, by name (0 at the limit; reported with a step that
        failed, see ``integrators.stability.limit_margins``). Most effects
        guard none."""
        return {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params})"


def latched_flag(flag: str, on: str, off: str, on_event: str, off_event: str | None = None
                 ) -> list[str]:
    """Lines of a latched flag: set when ``on`` holds (reporting ``on_event``),
    cleared when ``off`` holds (reporting ``off_event``, if any)."""
    lines = [f"if {on} and {flag} == 0.0:", f"    {flag} = 1.0", f"    event = {on_event}",
             f"elif {off} and {flag} == 1.0:", f"    {flag} = 0.0"]
    if off_event is not None:
        lines.append(f"    event = {off_event}")
    return lines
