"""Whether the twin's error bars are honest: its coverage over a set of
devices, in simulated time (:func:`coverage_run`, :data:`DEVICES`).

Each device is case (a) with its own gap, viscosity, mass and laser noise,
driven either by a function generator's waveform (the scene's drive as a
:class:`~mcdea_sim.signals.Waveform` segment) or by a 1 kHz stream of
held samples of it; the twin knows the device's mass and noise, starts
10 % off in gap (high) and viscosity (low), and gets the device's exact
commands (what it applied, when). Its coverage is the share of the updates
after it has settled (``settle`` s) whose band of two reported standard
deviations holds the truth, per parameter: 95 % for honest Gaussian error
bars. Deterministic: the same numbers on every machine (seeded noise and
members)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np

from ... import scenes
from ...sensor import displacement_to_range
from ...signals import Piecewise, Waveform
from .filter import Twin
from .settings import TwinSettings

#: the estimated parameters
KEYS = ("device.gap", "effects.viscosity.eta")
#: the twin starts this far off: gap high, viscosity low
START_OFF = 0.10
#: the drives of the set
DRIVES = ("waveform", "stream")


@dataclasses.dataclass(frozen=True)
class Device:
    """One device of the set: case (a) with these values (SI)."""
    gap: float
    eta: float
    mass: float
    noise: float

    def describe(self) -> str:
        return (f"gap {self.gap * 1e3:.2f} mm, viscosity {self.eta:.0f} Pa s, mass "
                f"{self.mass * 1e3:.3f} g, noise {self.noise * 1e6:.1f} um")


#: the set: gap 0.9-1.6 mm, viscosity 200-900 Pa s, mass within 10 % of the
#: shipped 1.41 g, laser noise 0-5 um (a Latin hypercube of 8, fixed)
DEVICES = (
    Device(0.90e-3, 550.0, 1.30e-3, 2e-6),
    Device(1.00e-3, 800.0, 1.48e-3, 5e-6),
    Device(1.11e-3, 420.0, 1.41e-3, 2e-6),
    Device(1.20e-3, 300.0, 1.34e-3, 0.0),
    Device(1.30e-3, 900.0, 1.53e-3, 1e-6),
    Device(1.40e-3, 200.0, 1.27e-3, 3e-6),
    Device(1.50e-3, 650.0, 1.45e-3, 4e-6),
    Device(1.60e-3, 350.0, 1.55e-3, 2e-6),
)


@dataclasses.dataclass
class CoverageRun:
    """The twin over one device and drive."""
    device: Device
    drive: str
    t: np.ndarray           # (K,) update times, s
    mean: np.ndarray        # (K, 2)
    std: np.ndarray         # (K, 2) reported
    spread: np.ndarray      # (K, 2) the ensemble's alone
    level: np.ndarray       # (K,)
    settle: float

    @property
    def truth(self) -> np.ndarray:
        return np.array([self.device.gap, self.device.eta])

    def coverage(self, std: np.ndarray | None = None) -> np.ndarray:
        """Per parameter, the share of the settled updates whose 2-std band
        holds the truth (``std``: another standard deviation to judge)."""
        std = self.std if std is None else std
        after = self.t > self.settle
        return (np.abs(self.mean - self.truth) <= 2.0 * std)[after].mean(axis=0)

    @property
    def final_error(self) -> np.ndarray:
        """Relative error of the last estimates."""
        return self.mean[-1] / self.truth - 1.0

    @property
    def ok_share(self) -> float:
        """Share of the settled updates with health OK."""
        return float(np.mean(self.level[self.t > self.settle] == 0))


#: how the device starts: at rest at 0 V (the drive's start rings it up), or
#: on the drive's equilibrium (steady from the start, as a running device)
STARTS = ("rest", "steady")


def device_scene(device: Device, start: str = "rest"):
    """Case (a) with the device's values, its drive replaced by 0 V (the
    commands drive it); ``steady``: starting on its drive's equilibrium."""
    overrides = {"device.gap": device.gap, "device.mass": device.mass,
                 "effects.viscosity.eta": device.eta, "sensor.noise_std": device.noise}
    if start == "rest":
        overrides["drive.I"] = {"kind": "constant", "value": 0.0}
    elif start != "steady":
        raise ValueError(f"start {start!r}: one of {', '.join(STARTS)}")
    return scenes.load("paper_case_a", overrides)


def drive_commands(scene, drive: str, duration: float) -> list[tuple[float, int, object]]:
    """Case (a)'s drive of membrane I as the device applies it: one waveform
    segment from t = 0, or a held sample every millisecond."""
    base = scenes.load("paper_case_a").drive[0]
    if drive == "waveform":
        return [(0.0, 0, Waveform(dc=base.dc, amplitude=base.ac, freq=base.freq, start=0.0))]
    if drive != "stream":
        raise ValueError(f"drive {drive!r}: one of {', '.join(DRIVES)}")
    times = np.arange(0.0, duration, 1e-3)
    volts = base.at(times)
    return [(float(t), 0, float(v)) for t, v in zip(times, volts)]


def device_readings(scene, commands, duration: float, seed: int):
    """The device's laser readings under ``commands`` (exact cuts at their
    times), with its laser noise."""
    sim = scene.simulator(1e-3)
    held = [(t, v) for t, _, v in commands if not isinstance(v, Waveform)]
    if held:
        sim.set_signal(0, Piecewise(times=tuple(t for t, _ in held),
                                    values=tuple(v for _, v in held), hold=True))
    else:
        sim.apply_signal(0, commands[0][2])
    samples = sim.advance(duration, exact=True)
    rng = np.random.default_rng(seed)
    return samples.t, [displacement_to_range(samples.data[:, 1 + k], k, scene.sensor,
                                             samples.valid, rng) for k in (0, 1)]


def updates(twin: Twin, t: np.ndarray, readings, commands, duration: float,
            exact: bool = True) -> Iterator:
    """The twin's updates over ``duration`` s (every ``update_period``, at
    whole multiples of it): before each, the commands that start in its
    window (``exact``: as the device applied them) and its readings
    (``t``, one array per laser in ``readings``)."""
    period = twin.settings.update_period
    fed = 0
    for k in range(math.floor(duration / period + 1e-9)):
        t_end = (k + 1) * period
        while fed < len(commands) and commands[fed][0] < t_end:
            at, side, value = commands[fed]
            twin.add_command(at, side, value, exact=exact)
            fed += 1
        lo, hi = np.searchsorted(t, [t_end - period, t_end], side="right")
        for side in (0, 1):
            twin.add_readings(t[lo:hi], side, readings[side][lo:hi])
        yield twin.update(t_end)


def coverage_run(device: Device, drive: str, duration: float = 10.0, seed: int = 0,
                 settle: float = 3.0, settings: TwinSettings | None = None,
                 start_state: str = "rest") -> CoverageRun:
    """The twin (default settings, the device's mass and noise known, gap
    and viscosity 10 % off) over ``duration`` s of the device under
    ``drive``, given its exact commands, the device starting from
    ``start_state`` (:data:`STARTS`)."""
    scene = device_scene(device, start_state)
    commands = drive_commands(scene, drive, duration)
    t, readings = device_readings(scene, commands, duration, seed)
    start = {"device.gap": device.gap * (1 + START_OFF),
             "effects.viscosity.eta": device.eta * (1 - START_OFF)}
    twin = Twin(scene, KEYS, settings or TwinSettings(seed=seed), start=start, sample_period=1e-3)
    rows = [(u.t, u.mean, u.std, u.spread, u.level)
            for u in updates(twin, t, readings, commands, duration)]
    return CoverageRun(device, drive, np.array([r[0] for r in rows]),
                       np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                       np.array([r[3] for r in rows]), np.array([r[4] for r in rows]), settle)
