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


#: the adaptive step of a device node on sim_time, at most this many sensor
#: periods (the node's ``max_step`` parameter, documented: 0 caps it there)
STEP_CAP_PERIODS = 0.25


def device_scene(name: str = "paper_case_a", sensor_rate: float = 1000.0, **overrides):
    """The scene a device node on sim_time simulates (its documented
    defaults): both membranes held at 0 V until commanded, the adaptive step
    capped at a quarter of the sensor period; ``overrides`` as dotted keys
    with ``__`` for the dots."""
    from mcdea_sim import scenes
    values = {"drive.I": {"kind": "constant", "value": 0.0},
              "drive.II": {"kind": "constant", "value": 0.0},
              **{k.replace("__", "."): v for k, v in overrides.items()}}
    scene = scenes.load(name, overrides=values)
    cap = STEP_CAP_PERIODS / sensor_rate
    if scene.integrator.is_adaptive and scene.integrator.max_step > cap:
        scene = scenes.load(name, overrides={**values, "integrator.max_step": cap})
    return scene


class Offline:
    """An offline run of the device's simulator in the test process, advanced
    as a lockstep test advances the node: to each step's target, a command
    at the time the simulator stands at (where the paused node applies it)."""

    def __init__(self, scene, sample_period: float = 1e-3) -> None:
        self.sim = scene.simulator(sample_period=sample_period)
        self.parts = []

    def advance(self, t: float) -> None:
        self.parts.append(self.sim.advance(t))

    def command(self, side: int, volts: float) -> float:
        """Apply ``volts`` now; the simulation time it takes effect at, s."""
        at = self.sim.t
        self.parts.append(self.sim.set_command(side, volts, at_time=at))
        return at

    def displacements(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t s, d_I m, d_II m) of every sample so far."""
        from mcdea_sim.simulator import Samples
        samples = Samples.concat([p for p in self.parts if len(p)])
        return samples.t, samples.column("d_I"), samples.column("d_II")


def assert_float32_equal(published, reference) -> None:
    """Published float32 values equal the float32 rounding of ``reference``
    (float64) within one float32 unit in the last place."""
    ref32 = np.asarray(reference, dtype=np.float64).astype(np.float32)
    pub = np.asarray(published, dtype=np.float64)
    ulp = np.spacing(np.abs(ref32)).astype(np.float64)
    worst = np.max(np.abs(pub - ref32.astype(np.float64)) / ulp)
    assert worst <= 1.0, f"{worst:.2f} float32 ulp apart"
