"""Integrators: methods (``methods/``, one module a method), step-size
control (``control``), the compiled kernels (``kernels``), the stepping
object (``base``), many integrators in one call (``lanes``), the codes of
the compiled code (``guards``) and the stability guard of fixed explicit
steps (``stability``).

The names below are loaded on first use (a module ``__getattr__``, PEP
562), not when the package is imported. The model needs
``integrators.guards`` (its generated right-hand side returns those codes)
and ``integrators.base`` needs the model; importing any submodule runs
this file first, so an init that imported ``base`` would make
``import mcdea_sim.model`` import the half-made model back through
``base``. Kept lazy, ``from mcdea_sim.integrators import guards`` imports
only ``guards`` (which imports nothing), and ``from mcdea_sim.integrators
import Integrator`` still works as before.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: public name -> submodule that defines it
_EXPORTS = {"Integrator": "base", "IntegratorSpec": "base", "Adaptive": "control",
            "FixedStep": "control", "Controller": "control", "METHODS": "methods",
            "Method": "methods"}

if TYPE_CHECKING:
    from .base import Integrator, IntegratorSpec
    from .control import Adaptive, Controller, FixedStep
    from .methods import METHODS, Method


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = ["METHODS", "Adaptive", "Controller", "FixedStep", "Integrator", "IntegratorSpec",
           "Method"]
