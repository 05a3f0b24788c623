"""The registry of integration methods: one module a method.

An explicit Runge-Kutta method is only its Butcher table (``erk``); a
method that is not (``rosenbrock23``) writes its own source. Every method
provides the functions listed in ``methods.base`` and ``kernels``
compiles them with the model and the stepping loop.

To add a method:

1. Write ``mcdea_sim/integrators/methods/<name>.py``: an
   :class:`~.erk.ERKTable` passed to :func:`~.erk.erk` (``A, B, C`` and,
   for an embedded pair, ``E`` and a dense-output matrix ``P``), or a
   :class:`Method` whose ``source(n)`` returns the five functions (see
   ``rosenbrock23``).
2. That is all: :data:`METHODS` below finds every module-level
   :class:`Method` of this package's modules itself.
3. ``tests/test_integrators.py`` checks the order of every entry (and its
   dense output and error estimate where it has them).
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import Method


def _discover() -> dict[str, Method]:
    found: dict[str, Method] = {}
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{info.name}")
        for value in vars(module).values():
            if isinstance(value, Method):
                if value.name in found and found[value.name] is not value:
                    raise ImportError(f"two methods are named {value.name!r}")
                found[value.name] = value
    return {name: found[name] for name in sorted(found)}


#: every method, by name (in name order)
METHODS: dict[str, Method] = _discover()

__all__ = ["METHODS", "Method"]
