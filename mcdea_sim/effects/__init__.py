"""The registry of physical effects. A scene names the effects it enables.

Every module of this package that defines an :class:`Effect` subclass with a
``name`` is an effect: the registry finds them itself, so adding an effect is
adding its module (and its rows in the effects tables of docs/model.md and
the README, and its test; see ``effects.base``). The
registry lists them in the order the model composes them (priority, name).
"""

from __future__ import annotations

from ..params import ConfigError
from ..registry import subclasses
from .base import Effect

REGISTRY: dict[str, type[Effect]] = subclasses(__name__, __path__, Effect, "effects",
                                                 lambda c: (c.priority, c.name))


def create(name: str, params_mapping) -> Effect:
    """Build the named effect from its scene block; unknown names list the known ones."""
    if name not in REGISTRY:
        raise ConfigError(f"effects.{name}: unknown effect; allowed: {', '.join(REGISTRY)}")
    cls = REGISTRY[name]
    return cls(cls.Params.from_mapping(params_mapping, f"effects.{name}"))


__all__ = ["REGISTRY", "Effect", "create"]
