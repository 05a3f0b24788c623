"""Independent references for the ROS tests, written from docs/model.md
(not from mcdea_sim's model code): the static equilibrium of the two magnets
under constant voltages, solved with scipy."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import fsolve

EPS0 = 8.8541878128e-12  # F/m


def membrane_force(d: float, phi: float, dev, gent, maxwell) -> float:
    """Vertical force of a membrane on its magnet at displacement ``d`` (m)
    under voltage ``phi`` (V), static (no dashpot), N (docs/model.md)."""
    a, b = dev.magnet_radius, dev.frame_radius
    L = b - a
    lp = dev.prestretch
    l1 = lp * math.sqrt(d * d + L * L) / L
    l2 = lp
    H = dev.thickness / (l1 * l2)
    E = phi / H
    I1 = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2)
    sig = (gent.shear_modulus * (l1**2 - 1.0 / (l1**2 * l2**2)) / (1.0 - (I1 - 3.0) / gent.locking)
           - EPS0 * maxwell.permittivity * E**2)
    return -2.0 * math.pi * a * H * sig * d / math.sqrt(d * d + L * L)


def static_equilibrium(scene, phi_I: float, phi_II: float) -> tuple[float, float]:
    """(d_I, d_II) in m where membrane and magnet forces balance (docs/model.md)."""
    effects = {e.name: e.params for e in scene.effects}
    dev, gent, maxwell, magnets = scene.device, effects["gent"], effects["maxwell"], effects["magnets"]

    def residual(x):
        d1, d2 = x
        s = dev.gap + d1 - d2
        f_mag = magnets.k * s ** (-magnets.z)
        return [membrane_force(d1, phi_I, dev, gent, maxwell) + f_mag,
                membrane_force(d2, phi_II, dev, gent, maxwell) - f_mag]

    sol = fsolve(residual, [2e-3, -2e-3], xtol=1e-13)
    # forces are of order 0.1 N; 1e-9 N is a displacement error far below 1 nm
    assert np.max(np.abs(residual(sol))) < 1e-9, residual(sol)
    return float(sol[0]), float(sol[1])
