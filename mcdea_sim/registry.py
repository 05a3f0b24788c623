"""Registries that find their entries themselves: one module an entry.

:func:`subclasses` imports every module of a package and collects the
subclasses of a base class that the module defines with a ``name``:
effects (``effects.REGISTRY``) and subcommands (``commands.REGISTRY``) are
found this way, so adding one is adding its module.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterable


def subclasses(package: str, path: Iterable[str], base: type, what: str,
               order: Callable[[type], object]) -> dict[str, type]:
    """Every subclass of ``base`` with a ``name`` defined in a module of
    ``package`` (``path``: its ``__path__``), by name, in ``order``; two of
    one name are an ImportError naming both (``what``: "effects", ...)."""
    found: dict[str, type] = {}
    for info in pkgutil.iter_modules(path):
        module = importlib.import_module(f"{package}.{info.name}")
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, base) and value.name
                    and value.__module__ == module.__name__):
                if value.name in found:
                    raise ImportError(f"{what} {found[value.name].__module__} and "
                                      f"{module.__name__} both are named {value.name!r}")
                found[value.name] = value
    return {cls.name: cls for cls in sorted(found.values(), key=order)}
