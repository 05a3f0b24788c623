"""The registry of physical effects. A scene names the effects it enables."""

from __future__ import annotations

from ..params import ConfigError
from .amplifier import Amplifier
from .asymmetry import Asymmetry
from .base import Effect
from .breakdown import Breakdown
from .contact import Contact
from .gent import Gent
from .gravity import Gravity
from .magnets import Magnets
from .maxwell import Maxwell
from .tension_only import TensionOnly
from .viscosity import Viscosity

REGISTRY: dict[str, type[Effect]] = {
    cls.name: cls for cls in (Gent, Viscosity, Maxwell, Magnets, Gravity, TensionOnly,
                              Breakdown, Amplifier, Asymmetry, Contact)}


def create(name: str, params_mapping) -> Effect:
    """Build the named effect from its scene block; unknown names list the known ones."""
    if name not in REGISTRY:
        raise ConfigError(f"effects.{name}: unknown effect; allowed: {', '.join(REGISTRY)}")
    cls = REGISTRY[name]
    return cls(cls.Params.from_mapping(params_mapping, f"effects.{name}"))


__all__ = ["REGISTRY", "Effect", "create"]
