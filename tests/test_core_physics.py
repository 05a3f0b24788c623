"""The model against an independent restatement of the published equations:
static equilibrium, linear modes, energy conservation and dissipation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference import (
    PUBLISHED,
    accelerations,
    dashpot_power,
    elastic_energy,
    magnet_energy,
    membrane_force,
)
from scipy import integrate, optimize

from mcdea_sim import scenes
from mcdea_sim.integrators import IntegratorSpec
from mcdea_sim.signals import Constant
from mcdea_sim.simulator import Simulator


@pytest.fixture(scope="module")
def case_a():
    return scenes.load("paper_case_a")


def _scene_values(scene) -> dict:
    """The published parameters with the scene's calibrated mass and viscosity."""
    eta = next(e.params.eta for e in scene.effects if e.name == "viscosity")
    return {**PUBLISHED, "m": scene.device.mass, "eta": eta}


def test_rhs_matches_reference_equations(case_a):
    model = case_a.model()
    gap = case_a.device.gap
    values = _scene_values(case_a)
    rng = np.random.default_rng(1)
    for _ in range(50):
        y = np.array([rng.uniform(0.5e-3, 4e-3), rng.uniform(-4e-3, -0.5e-3),
                      rng.uniform(-1, 1), rng.uniform(-1, 1)])
        phi = rng.uniform(0, 4000, size=2)
        u = model.make_inputs([Constant(value=phi[0]), Constant(value=phi[1])])
        dy, status = model.derivative(0.0, y, u)
        assert status == 0
        np.testing.assert_allclose(dy, accelerations(y, phi, values, gap), rtol=1e-12, atol=1e-12)


def test_symmetric_rest_state_matches_independent_root(case_a):
    """No voltage: d_I = -d_II = d0 with the membrane force balancing the repulsion."""
    gap = case_a.device.gap
    p = PUBLISHED

    def net(d0):
        return membrane_force(d0, 0.0, 0.0, p) + p["k"] * (gap + 2 * d0) ** (-p["z"])

    d0 = optimize.brentq(net, 1e-6, 7e-3, xtol=1e-16)
    rest = case_a.model().equilibrium()
    assert rest[0] == pytest.approx(d0, rel=1e-9)
    assert rest[1] == pytest.approx(-d0, rel=1e-9)


def test_driven_rest_state_matches_independent_solve(case_a):
    """Constant voltages on both sides (asymmetric): fsolve on the reference equations."""
    gap = case_a.device.gap
    phi = (3000.0, 1200.0)
    ref = optimize.fsolve(lambda d: accelerations(np.r_[d, 0, 0], phi, PUBLISHED, gap)[2:],
                          [2e-3, -2e-3], xtol=1e-14)
    rest = case_a.model().equilibrium(phi)
    np.testing.assert_allclose(rest[:2], ref, rtol=1e-8)


def test_linear_modes_match_finite_difference_jacobian(case_a):
    """Eigenvalues of a central-difference Jacobian of the reference equations
    (undamped: viscosity off) give +-i omega for the two modes."""
    minimal = scenes.load("minimal")
    gap = minimal.device.gap
    rest = minimal.model().equilibrium()
    freqs, shapes = minimal.model().linear_modes(rest)
    y0 = np.r_[rest[:2], 0.0, 0.0]
    jac = np.zeros((4, 4))
    for j in range(4):
        h = 1e-7 if j < 2 else 1e-4
        e = np.zeros(4)
        e[j] = h
        f = lambda y: accelerations(y, (0.0, 0.0), PUBLISHED, gap, viscous=False, maxwell=False)
        jac[:, j] = (f(y0 + e) - f(y0 - e)) / (2 * h)
    omegas = np.sort(np.abs(np.linalg.eigvals(jac).imag))[::2]
    np.testing.assert_allclose(freqs, omegas / (2 * math.pi), rtol=1e-6)
    # the lower mode moves both magnets together, the upper one against each other
    assert shapes[0, 0] * shapes[1, 0] > 0
    assert shapes[0, 1] * shapes[1, 1] < 0


def _energy(y, gap):
    p = PUBLISHED
    kinetic = 0.5 * p["m"] * (y[2] ** 2 + y[3] ** 2)
    return (kinetic + elastic_energy(y[0], p) + elastic_energy(y[1], p)
            + magnet_energy(gap + y[0] - y[1], p))


@pytest.mark.parametrize("method", ["rk4", "dopri5"])
def test_energy_conserved_without_viscosity_and_voltage(method):
    """Minimal scene (elasticity + magnets): total mechanical energy is constant.

    Tolerance: relative drift below 1e-9 over 1 s (rk4 at h = 2e-5 s; dopri5 at
    rtol 1e-11), i.e. far below the energy of the oscillation itself.
    """
    scene = scenes.load("minimal")
    spec = (IntegratorSpec(method="rk4", step=2e-5) if method == "rk4"
            else IntegratorSpec(method="dopri5", rtol=1e-11, atol=1e-14))
    sim = Simulator(scene.model(), spec, scene.drive, sample_period=1e-3,
                    y0=scene.initial_state(scene.model()))
    gap = scene.device.gap
    e0 = _energy(sim.y, gap)
    samples = sim.run(1.0)
    energies = np.array([_energy(row[1:5], gap) for row in samples.data])
    oscillation = e0 - _energy(scene.model().equilibrium(), gap)
    assert oscillation > 0
    assert np.max(np.abs(energies - e0)) < 1e-9 * abs(e0) + 1e-7 * oscillation


def test_energy_lost_equals_dashpot_work():
    """Free oscillation with viscosity: E(0) - E(T) = integral of the dashpot power."""
    scene = scenes.load("free_oscillation")
    spec = IntegratorSpec(method="dopri5", rtol=1e-11, atol=1e-14)
    sim = Simulator(scene.model(), spec, scene.drive, sample_period=2e-5,
                    y0=scene.initial_state(scene.model()))
    gap = scene.device.gap
    y0 = sim.y.copy()
    samples = sim.run(0.5)
    t = np.r_[0.0, samples.t]
    states = np.vstack([y0[:4], samples.data[:, 1:5]])
    power = np.array([dashpot_power(s[0], s[2], PUBLISHED) + dashpot_power(s[1], s[3], PUBLISHED)
                      for s in states])
    work = integrate.simpson(power, x=t)
    lost = _energy(states[0], gap) - _energy(states[-1], gap)
    assert lost > 0
    assert lost == pytest.approx(work, rel=1e-6)
