"""Stability guard of fixed explicit steps: detect a step too large for the
dynamics (or a stiff scene) and cope.

A fixed-step explicit Runge-Kutta method is stable only while ``h * lambda``
lies inside its stability region for every eigenvalue ``lambda`` of the
Jacobian; outside it the numerical solution grows without bound while
staying finite for a while, so no guard in the right-hand side notices. This
module linearises the model at the current state (finite differences of the
compiled right-hand side) and finds how many equal substeps of the scene's
step are needed so that

- every eigenvalue, scaled by :data:`STABILITY_MARGIN`, lies inside the
  method's stability region ``|R(z)| <= 1`` (``R`` from the Butcher table), and
- oscillatory modes (``|Im lambda| >= |Re lambda|``) and the second harmonic of
  the drive are resolved: ``h * |lambda| <= RESOLVE``.

Strongly damped real eigenvalues (the stiff part) only need stability. If more
than :data:`MAX_SUBSTEPS` substeps would be needed, the scene is stiff and the
simulator switches to the L-stable ``rosenbrock23`` (see ``Simulator``).
Adaptive methods control their error themselves and are not checked.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np

from ..codes import SIDES
from .methods import Method

if TYPE_CHECKING:
    from ..model import Model

#: eigenvalues times this must lie in the stability region (the Jacobian
#: changes between checks; 1.5 leaves room for a 50 % stiffer state)
STABILITY_MARGIN = 1.5
#: largest h |lambda| for an oscillatory mode or the drive's second harmonic:
#: about 12 steps per period (RK4 amplitude error (h w)^6 / 144 = 1e-4 per step)
RESOLVE = 0.5
#: more substeps than this: the scene is stiff, use an implicit method
MAX_SUBSTEPS = 64
#: simulated time between two checks, s
CHECK_INTERVAL = 0.02
#: relative size of the finite-difference perturbation of a state
FD_RELATIVE = 1e-6
#: typical size of each kind of state, in units of ``Model.state_scale`` (m)
FD_TYPICAL = 1e-3


def jacobian(model: Model, t: float, y: np.ndarray, inputs: np.ndarray) -> np.ndarray | None:
    """d(dy/dt)/dy at ``(t, y)`` by central differences (one-sided next to a
    physical limit); ``None`` if the state itself is past a limit."""
    y = np.asarray(y, dtype=float)
    f0, status = model.derivative(t, y, inputs)
    if status != 0:
        return None
    n = y.shape[0]
    jac = np.zeros((n, n))
    for j in range(n):
        delta = FD_RELATIVE * max(abs(y[j]), FD_TYPICAL * model.state_scale[j])
        up = y.copy()
        up[j] += delta
        down = y.copy()
        down[j] -= delta
        f_up, s_up = model.derivative(t, up, inputs)
        f_down, s_down = model.derivative(t, down, inputs)
        if s_up == 0 and s_down == 0:
            jac[:, j] = (f_up - f_down) / (2.0 * delta)
        elif s_up == 0:
            jac[:, j] = (f_up - f0) / delta
        elif s_down == 0:
            jac[:, j] = (f0 - f_down) / delta
        else:
            return None
    return jac


@functools.cache
def stability_polynomial(method: Method) -> np.ndarray:
    """Coefficients (highest power first, for ``np.polyval``) of the
    stability function of an explicit Runge-Kutta method,
    ``R(z) = 1 + z b^T (I - z A)^-1 1 = 1 + sum_k z^k b^T A^(k-1) 1``
    (``A`` strictly lower triangular, so the sum ends at the stage count)."""
    A, B = np.asarray(method.tableau[0], dtype=float), np.asarray(method.tableau[1], dtype=float)
    power = np.ones(B.shape[0])          # A^(k-1) 1
    coefficients = [1.0]                 # lowest power first
    for _ in range(B.shape[0]):
        coefficients.append(float(B @ power))
        power = A @ power
    return np.array(coefficients[::-1])


def substeps_needed(method: Method, step: float, eigenvalues: np.ndarray,
                    drive_omega: float = 0.0) -> int:
    """Smallest number of equal substeps of ``step`` (s) that keeps the method
    stable and resolves the oscillatory dynamics (see the module docstring);
    ``eigenvalues`` in 1/s, ``drive_omega`` the drive's angular frequency,
    rad/s. May exceed :data:`MAX_SUBSTEPS` (then the scene is stiff)."""
    eigenvalues = np.asarray(eigenvalues, dtype=complex)
    oscillatory = eigenvalues[np.abs(eigenvalues.imag) >= np.abs(eigenvalues.real)]
    fastest_oscillation = max(2.0 * drive_omega, float(np.max(np.abs(oscillatory), initial=0.0)))
    decaying = STABILITY_MARGIN * eigenvalues[eigenvalues.real <= 0.0]
    R = stability_polynomial(method)
    n = max(1, math.ceil(step * fastest_oscillation / RESOLVE))
    limit = 64 * MAX_SUBSTEPS
    while n <= limit:
        if np.all(np.abs(np.polyval(R, decaying * (step / n))) <= 1.0):
            return n
        n = n + 1 if n < 8 else math.ceil(n * 1.25)
    return n


def check(model: Model, method: Method, step: float, t: float, y: np.ndarray,
          inputs: np.ndarray, drive_hz: float) -> tuple[int, np.ndarray]:
    """(substeps needed, eigenvalues) at the current state; 1 where the state
    cannot be linearised (the guards of the right-hand side act there)."""
    jac = jacobian(model, t, y, inputs)
    if jac is None or not np.isfinite(jac).all():
        return 1, np.zeros(0, dtype=complex)
    eigenvalues = np.linalg.eigvals(jac)
    return substeps_needed(method, step, eigenvalues, 2.0 * math.pi * drive_hz), eigenvalues


def limit_margins(model: Model, y: np.ndarray) -> dict[str, float]:
    """How far a state is from the physical limits the guards watch: magnet
    centre distance, m, and what each effect reports of its own limits per
    membrane (:meth:`Effect.limit_margins <mcdea_sim.effects.base.Effect.limit_margins>`,
    named ``<margin>_I``, ``<margin>_II``: e.g. ``gent``'s locking margin
    ``1 - (I1 - 3)/J``, 0 at the locking stretch)."""
    out = {"magnet_distance_m": float(model.device.gap + y[0] - y[1])}
    for k, name in enumerate(SIDES):
        for effect in model.effects:
            for margin, value in effect.limit_margins(k, model.sides[k], y).items():
                out[f"{margin}_{name}"] = float(value)
    return out
