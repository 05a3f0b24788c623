"""The registry of physical effects. A scene names the effects it enables.

Every module of this package that defines an :class:`Effect` subclass with a
``name`` is an effect: the registry finds them itself, so adding an effect is
adding its module (and its rows in the effects tables of docs/model.md and
the README, and its test; see ``effects.base``). The
registry lists them in the order the model composes them (priority, name).
"""

from __future__ import annotations

import importlib
import pkgutil

from ..params import ConfigError
from .base import Effect


def _discover() -> dict[str, type[Effect]]:
    found: dict[str, type[Effect]] = {}
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, Effect) and value.name
                    and value.__module__ == module.__name__):
                if value.name in found:
                    raise ImportError(f"effects {found[value.name].__module__} and "
                                      f"{module.__name__} both are named {value.name!r}")
                found[value.name] = value
    return {cls.name: cls for cls in sorted(found.values(), key=lambda c: (c.priority, c.name))}


REGISTRY: dict[str, type[Effect]] = _discover()


def create(name: str, params_mapping) -> Effect:
    """Build the named effect from its scene block; unknown names list the known ones."""
    if name not in REGISTRY:
        raise ConfigError(f"effects.{name}: unknown effect; allowed: {', '.join(REGISTRY)}")
    cls = REGISTRY[name]
    return cls(cls.Params.from_mapping(params_mapping, f"effects.{name}"))


__all__ = ["REGISTRY", "Effect", "create"]
