"""The digital twin: follow a device from its commands and laser readings.

A :class:`Twin` estimates the state of a device (magnet positions and
velocities) and chosen parameters (``device.gap``,
``effects.viscosity.eta``, ...) with their uncertainty, continuously, by an
ensemble Kalman filter. Its members are the lanes of one
:class:`~mcdea_sim.ensemble.Ensemble`: each lane is the scene's device with
its own parameter values (written into its input array, no compile) and
its own state, and all of them are advanced together, one compiled call per
update.

Every ``update_period`` seconds (an update window ``(t_prev, t]``):

1. **forecast**: each member's parameters take a random-walk step (in
   log space, relative standard deviation ``walk`` per square root of a
   second, set per parameter; multiplied by ``boost`` while the innovations
   exceed their bound, so that a device that changed is followed fast and a
   steady one is estimated tightly) and its velocities one of
   ``velocity_noise`` (model error); the commands of the window are given to
   every lane as one piecewise-linear table (no cut per command), and the
   ensemble advances to ``t`` (the members integrate with ``taylor`` where
   the scene's effects are smooth, see :func:`members_integration`);
2. **predicted readings**: each member's laser readings at the times of the
   window's readings (cubic Hermite interpolation of its samples, which
   carry positions and velocities: exact at the sample times, error
   ``O(h^4)`` between them);
3. **analysis**: the ensemble transform Kalman filter (ETKF, Hunt, Kostelich
   and Szunyogh, Physica D 230, 2007), asynchronous: the members' states at
   ``t`` and parameters are updated with every reading of the window
   through their ensemble covariance with the predicted readings (for a
   linear model this is the Kalman filter; ``tests/test_twin.py`` compares
   it with a textbook one);
4. **innovation statistics**: the normalised innovation squared
   ``NIS = d^T S^-1 d`` (``d``: readings minus the mean prediction, ``S``:
   the ensemble's prediction covariance plus the laser noise), which for a
   device that matches its twin is chi-square with as many degrees of
   freedom as readings; the bound is its ``1 - alpha`` quantile. Summed over
   the last ``window`` seconds, it decides :class:`Health`.

Readings that are not finite (REP 117: ``-Inf`` too close, ``+Inf`` too far,
``NaN`` invalid), late (their window was already assimilated), duplicated
or out of order are counted (:attr:`Twin.counts`); late and bad ones are
dropped, out-of-order ones used. A command that arrives after its window
was assimilated is applied at the start of the next one (counted).

The package, one module per job: :mod:`.settings` (how the twin filters),
:mod:`.etkf` (the filter's algebra), :mod:`.members` (the members' integration,
the command table shared by all lanes, their faults), :mod:`.commands` (the
command model and its knots), :mod:`.readings` (the readings' buffer and
counts, the predicted readings, the laser noise, joining a moving device),
:mod:`.health` (OK / WARN / ERROR) and :mod:`.filter` (the :class:`Twin` that
ties them).
"""

from .commands import DRIVE_KNOT_S, JUMP_S, CommandModel
from .etkf import ROBUST_NIS, Analysis, chi2_bound, etkf, robust_etkf
from .filter import BOUND_FACTOR, Twin, TwinUpdate
from .health import (
    ERROR,
    LEVEL_NAMES,
    LOST_RATIO,
    OK,
    UNITS,
    WARN,
    Health,
    describe_value,
)
from .members import (
    FAULT_EVENTS,
    TAYLOR_ORDER,
    MemberFaults,
    members_integration,
    share_signal,
    taylor_capable,
)
from .readings import MIN_NOISE_STD, ReadingBuffer, hermite, predict_readings
from .settings import MEMBER_METHODS, TwinSettings, parse_keys, parse_per_key

__all__ = ["BOUND_FACTOR", "DRIVE_KNOT_S", "ERROR", "FAULT_EVENTS", "JUMP_S", "LEVEL_NAMES",
           "LOST_RATIO", "MEMBER_METHODS", "MIN_NOISE_STD", "OK", "ROBUST_NIS", "TAYLOR_ORDER",
           "UNITS", "WARN", "Analysis", "CommandModel", "Health", "MemberFaults", "ReadingBuffer",
           "Twin", "TwinSettings", "TwinUpdate", "chi2_bound", "describe_value", "etkf", "hermite",
           "members_integration", "parse_keys", "parse_per_key", "predict_readings",
           "robust_etkf", "share_signal", "taylor_capable"]
