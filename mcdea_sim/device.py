"""Geometry and mass of one MCDEA: the parameters every effect shares.

Default values are the published prototype's (Cao et al., Phys. Rev. Applied
12, 044033, 2019). The flat-state magnet centre distance ``gap`` is not
published; its default is calibrated against the paper's case-(a) sweep
(see ``docs/calibration.md``: ``mcdea-sim fit --target-peaks``).
"""

from __future__ import annotations

import dataclasses
import math

from .params import ConfigError, Params, param

#: Flat-state magnet centre distance g, m. Calibrated: see docs/calibration.md.
CALIBRATED_GAP = 1.35e-3


def __getattr__(name: str):
    # the compiled membrane_stretch lives in mcdea_sim.ground_kernels (numba
    # is imported when it is first used); still importable from here
    if name == "membrane_stretch":
        from . import ground_kernels
        return ground_kernels.membrane_stretch
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclasses.dataclass(frozen=True)
class DeviceParams(Params):
    """Geometry and moving mass of the device (both sides, unless an
    ``asymmetry`` effect overrides side II)."""

    section = "device"

    magnet_radius: float = param(7.5e-3, "m", "magnet radius a", 0.0, 1.0, low_open=True)
    frame_radius: float = param(15.0e-3, "m", "frame inner radius b", 0.0, 1.0, low_open=True)
    thickness: float = param(100e-6, "m", "membrane thickness H0 before prestretch",
                             0.0, 0.1, low_open=True)
    prestretch: float = param(1.2, "-", "biaxial prestretch lambda_p", 1.0, 10.0)
    mass: float = param(1.35e-3, "kg", "moving mass on each membrane m", 0.0, 10.0,
                        low_open=True)
    gap: float = param(CALIBRATED_GAP, "m", "flat-state magnet centre distance g",
                       0.0, 1.0, low_open=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.frame_radius <= self.magnet_radius:
            raise ConfigError(
                f"{self.section}.frame_radius = {self.frame_radius!r} must be larger than "
                f"{self.section}.magnet_radius = {self.magnet_radius!r} (the membrane is the annulus between them)")


@dataclasses.dataclass(frozen=True)
class Side:
    """Constants of one membrane-and-magnet side, derived from DeviceParams."""

    magnet_radius: float   # a, m
    annulus_width: float   # L = b - a, m
    thickness: float       # H0, m
    prestretch: float      # lambda_p
    mass: float            # m, kg

    @classmethod
    def from_device(cls, device: DeviceParams) -> Side:
        return cls(magnet_radius=device.magnet_radius,
                   annulus_width=device.frame_radius - device.magnet_radius,
                   thickness=device.thickness, prestretch=device.prestretch, mass=device.mass)

    @property
    def force_area_factor(self) -> float:
        """2 pi a, m: circumference at which the membrane pulls on the magnet."""
        return 2.0 * math.pi * self.magnet_radius
