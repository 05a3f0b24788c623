"""An independent, plain-numpy restatement of docs/model.md, written
from the equations and not from the simulator's code, for tests to compare
against."""

from __future__ import annotations

import math

import numpy as np

EPS0 = 8.8541878128e-12
PUBLISHED = {"a": 7.5e-3, "b": 15e-3, "H0": 100e-6, "lp": 1.2, "mu": 431.5e3, "J": 11.35,
             "epsr": 2.8, "eta": 550.0, "k": 0.0025, "z": 0.93, "m": 1.35e-3}


def membrane_force(d, v, phi, p, gent=True, viscous=True, maxwell=True):
    """Vertical force of one membrane on its magnet, N."""
    L = p["b"] - p["a"]
    root = math.sqrt(d * d + L * L)
    l1 = p["lp"] * root / L
    l2 = p["lp"]
    H = p["H0"] / (l1 * l2)
    E = phi / H
    sig = 0.0
    if gent:
        I1 = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2)
        sig += p["mu"] * (l1**2 - 1.0 / (l1**2 * l2**2)) / (1.0 - (I1 - 3.0) / p["J"])
    if maxwell:
        sig -= EPS0 * p["epsr"] * E**2
    if viscous:
        l1dot = p["lp"] * d * v / (L * root)
        sig += p["eta"] * l1dot / l1
    return -2.0 * math.pi * p["a"] * H * sig * d / root


def accelerations(y, phi, p, gap, **flags):
    d1, d2, v1, v2 = y[:4]
    s = gap + d1 - d2
    fmag = p["k"] * s ** (-p["z"])
    a1 = (membrane_force(d1, v1, phi[0], p, **flags) + fmag) / p["m"]
    a2 = (membrane_force(d2, v2, phi[1], p, **flags) - fmag) / p["m"]
    return np.array([v1, v2, a1, a2])


def elastic_energy(d, p):
    """Potential of the Gent membrane force, J (zero at d = 0).

    With d dd / sqrt(d^2+L^2) = (L/lp) dl1 and H = H0/(l1 lp), the work of
    the force is (2 pi a H0 L / lp^2) times the Gent strain energy density.
    """
    L = p["b"] - p["a"]
    def density(l1):
        l2 = p["lp"]
        I1 = l1**2 + l2**2 + 1.0 / (l1**2 * l2**2)
        return -0.5 * p["mu"] * p["J"] * math.log(1.0 - (I1 - 3.0) / p["J"])
    l1 = p["lp"] * math.sqrt(d * d + L * L) / L
    return 2.0 * math.pi * p["a"] * p["H0"] * L / p["lp"]**2 * (density(l1) - density(p["lp"]))


def magnet_energy(s, p):
    return p["k"] * s ** (1.0 - p["z"]) / (p["z"] - 1.0)


def dashpot_power(d, v, p):
    """Power dissipated by one membrane's dashpot, W (>= 0)."""
    L = p["b"] - p["a"]
    root = math.sqrt(d * d + L * L)
    l1 = p["lp"] * root / L
    H = p["H0"] / (l1 * p["lp"])
    l1dot = p["lp"] * d * v / (L * root)
    sig_v = p["eta"] * l1dot / l1
    force = -2.0 * math.pi * p["a"] * H * sig_v * d / root
    return -force * v
