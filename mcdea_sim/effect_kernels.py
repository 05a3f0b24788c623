"""The compiled functions of the effects that the generated right-hand side
calls (the Gent law's stress, the amplifier's rate) and the diagnostics
call too (the Gent invariant and locking margin).

They are here, not in :mod:`mcdea_sim.effects.gent` and
:mod:`mcdea_sim.effects.amplifier`, so that reading a scene (and every
command that computes nothing) does not import numba: those modules hand
them out by name and import this module when one is used.
"""

from __future__ import annotations

from numba import njit


# The invariant and the locking margin are written here once: the stresses,
# the energy and the limit margins (``Gent.limit_margins``) call them.
@njit(cache=True)
def first_invariant(l1: float, l2: float) -> tuple[float, float]:
    """``I1 = l1^2 + l2^2 + 1 / (l1 l2)^2`` of an incompressible membrane,
    and its last term ``1 / (l1 l2)^2`` (the thickness stretch squared)."""
    inv = 1.0 / (l1 * l1 * l2 * l2)
    return l1 * l1 + l2 * l2 + inv, inv


@njit(cache=True)
def locking_margin(i1: float, locking: float) -> float:
    """Gent locking margin ``1 - (I1 - 3)/J`` (<= 0: at or past the locking stretch)."""
    return 1.0 - (i1 - 3.0) / locking


@njit(cache=True)
def gent_stress(l1: float, l2: float, mu: float, locking: float) -> tuple[float, float]:
    """Radial true stress of a Gent membrane, Pa, and the locking margin
    ``1 - (I1 - 3)/J`` (<= 0: at or past the locking stretch)."""
    i1, inv = first_invariant(l1, l2)
    margin = locking_margin(i1, locking)
    return mu * (l1 * l1 - inv) / margin, margin


@njit(cache=True, error_model="numpy")
def gent_stress_sq(l1sq: float, l2sq: float, l3sq: float, mu: float, inv_locking: float
                   ) -> tuple[float, float]:
    """:func:`gent_stress` from the squared stretches ``l1^2``, ``l2^2`` and
    ``(l1 l2)^-2`` and ``1 / J`` (what the right-hand side has: no division
    but the one by the margin)."""
    margin = 1.0 - (l1sq + l2sq + l3sq - 3.0) * inv_locking
    return mu * (l1sq - l3sq) / margin, margin


@njit(cache=True)
def neo_hookean_stress(l1: float, l2: float, mu: float) -> float:
    """Radial true stress of a neo-Hookean membrane, Pa."""
    return mu * (l1 * l1 - first_invariant(l1, l2)[1])


@njit(cache=True)
def amplifier_rate(command: float, output: float, tau: float, slew: float,
                   v_min: float, v_max: float) -> float:
    """d(output)/dt, V/s: lag towards the railed command, limited to +-slew."""
    target = min(max(command, v_min), v_max)
    rate = (target - output) / tau
    return min(max(rate, -slew), slew)
