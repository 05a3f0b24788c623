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
2. Register it in :data:`METHODS` below.
3. ``tests/test_integrators.py`` checks the order of every entry (and its
   dense output and error estimate where it has them).
"""

from __future__ import annotations

from .base import Method
from .dop853 import DOP853
from .dopri5 import DOPRI5
from .rk4 import RK4
from .rosenbrock23 import ROS23

METHODS: dict[str, Method] = {m.name: m for m in (RK4, DOPRI5, DOP853, ROS23)}

__all__ = ["METHODS", "Method"]
