"""Periodic orbits of the driven device and their stability.

A drive of period ``T`` (every AC-driven membrane at one frequency) makes
the device a periodically forced system. A periodic orbit of period
``m T`` (``m = 1``, or ``2`` after a period doubling) is a fixed point of
the map ``x0 -> x(m T)`` taken at the drive's phase ``t = 0 mod T``. The
package finds such orbits by shooting (single, or multiple shooting with
``K`` segments where the orbit's multipliers make single shooting
ill-conditioned), follows them by pseudo-arclength continuation in one
parameter, computes the Floquet multipliers (eigenvalues of the monodromy
matrix ``dx(m T)/dx0``), detects and locates folds, period doublings and
Neimark-Sacker points, switches onto the period-two branch at a period
doubling, and follows a fold or period-doubling point in two parameters.

Parameters (``--param``): every drive, device and effect parameter is
runtime data (the input array ``u``), so ``drive.freq`` (every AC-driven
membrane together), ``drive.I.<field>`` / ``drive.II.<field>``
(``ratio``, ``phase``, ``dc``, ``ac``, ``rms``), ``device.<field>``
(``gap``, ``mass``, ...) and ``effects.<effect>.<field>``
(``effects.viscosity.eta``) all change without a compile and are
continued the same way.

The rooms, from the ground up:

:mod:`~mcdea_sim.studies.orbits.space`
    the scene's parameters by key and the driven model at one point
:mod:`~mcdea_sim.studies.orbits.period_map`
    :func:`period_map`, the one function that steps the compiled model: the
    monodromy from central differences of its fixed-step map (the ``2 n +
    1`` trajectories as the lanes of one block), shown as accurate as the
    variational equations in ``tests/test_orbits.py``
:mod:`~mcdea_sim.studies.orbits.shooting`
    the shooting residual, Newton, the pseudo-arclength corrector, the
    start orbit from a brute-force run
:mod:`~mcdea_sim.studies.orbits.continuation`
    the one predictor-corrector with step control (:func:`follow`)
:mod:`~mcdea_sim.studies.orbits.bifurcations`
    test functions and the location of a bifurcation
:mod:`~mcdea_sim.studies.orbits.branches`
    branches in one parameter, branch switching
:mod:`~mcdea_sim.studies.orbits.curves`
    bifurcation curves in two parameters (a :class:`Curve` is a
    :class:`Branch` too)
:mod:`~mcdea_sim.studies.orbits.diagram`
    the bifurcation diagram: :func:`compute` (its branches from a
    brute-force start) and :func:`follow_bifurcations` (its curves)
"""

from .bifurcations import KINDS, Bifurcation, crossed, locate, test_functions
from .branches import Failure, OrbitBranch, continue_branch, switch_to_period_two
from .continuation import (
    DS_MAX,
    DS_MIN,
    DS_START,
    Branch,
    ContinuationOptions,
    StepControl,
    follow,
    tangent_of,
)
from .curves import BifurcationCurveSystem, Curve, follow_curve
from .diagram import BifurcationDiagram, compute, follow_bifurcations
from .period_map import (
    MAX_STEP,
    MIN_STEPS_PER_PERIOD,
    STABILITY_MARGIN,
    TRAJECTORIES,
    X_SCALE,
    PeriodMapResult,
    is_stable,
    monodromy_of,
    multipliers_of,
    period_map,
    steps_per_period,
)
from .shooting import (
    OrbitPoint,
    ShootingProblem,
    newton,
    orbit_point,
    resegment,
    segments_for,
    settle,
    start_orbit,
)
from .space import DrivenModel, OrbitFailure, ParameterSpace

__all__ = [
    "DS_MAX", "DS_MIN", "DS_START", "KINDS", "MAX_STEP", "MIN_STEPS_PER_PERIOD",
    "STABILITY_MARGIN", "TRAJECTORIES", "X_SCALE",
    "Bifurcation", "BifurcationCurveSystem", "BifurcationDiagram", "Branch",
    "ContinuationOptions", "Curve", "DrivenModel", "Failure", "OrbitBranch", "OrbitFailure",
    "OrbitPoint", "ParameterSpace", "PeriodMapResult", "ShootingProblem", "StepControl",
    "compute", "continue_branch", "crossed", "follow", "follow_bifurcations",
    "follow_curve", "is_stable", "locate", "monodromy_of", "multipliers_of", "newton",
    "orbit_point", "period_map", "resegment", "segments_for", "settle", "start_orbit",
    "steps_per_period", "switch_to_period_two", "tangent_of", "test_functions",
]
