"""Calibration targets: published numbers, each with the measurement that
reproduces it.

A target file (YAML; the paper's is ``targets/paper.yaml``) lists

``parameters``
    the scene fields a calibration may move (``device.gap``, ...), each
    with its physical bounds (``low``, ``high``), why they are the bounds
    (``why``) and whether it is fitted unless others are named (``fit``);
``starts``
    starting points of the fit (mappings of some of those keys to values);
``targets``
    the published numbers, each with its ``kind`` (how it is measured, one
    of :data:`KINDS`), ``source`` (figure or table of the publication),
    ``value`` and ``tolerance`` (its unit: Hz, s, or the second
    parameter's), ``weight``, the ``scene`` and its ``set`` overrides, and
    the kind's ``measure`` options.

Every measurement runs through the public functions of
:mod:`mcdea_sim.studies.experiments` (sweeps), :mod:`mcdea_sim.studies.orbits`
(continuation, bifurcations, two-parameter curves) and the scene's own
simulator (brute-force runs). One :class:`Evaluation` holds what was
computed at one parameter point, so targets measured from the same
computation (two peaks of one sweep, two period doublings of one branch)
share it.

A measurement says whether what it looks for exists. Where it does not (a
period doubling the branch never reaches), it still gives a value that
joins the real one continuously where the thing appears (the frequency of
the multiplier nearest -1; the second parameter's start value; a capped
onset time) and a ``gap``: how far it is from existing (``1 - |mu|``, or
minus the growth rate). :func:`residuals` turns both into numbers a least
squares fit can use: ``(value - published) / tolerance`` and
``gap`` over the scale of its unit.

To add a kind: a :class:`~mcdea_sim.params.Params` subclass for its
``measure`` options (:mod:`.options`), a function ``measure(evaluation,
target) -> Measurement`` and a function giving the command that measures it
(a module of their own, as :mod:`.sweep`, :mod:`.branches`, :mod:`.onset`),
and an entry in :data:`KINDS` (:mod:`.kinds`).

One module per job, from the bottom up: :mod:`.options` (the measure
options) and :mod:`.target` (one target), :mod:`.measurement` (what a
measurement found, its residuals, and :class:`~.measurement.Point`: what a
measurement uses of its parameter point), :mod:`.sweep`, :mod:`.branches`
and :mod:`.onset` (the measurements of each kind), :mod:`.kinds` (the
kinds), :mod:`.file` (the target file's format, reading and checks) and
:mod:`.evaluation` (one parameter point, measuring by kind).
"""

from .branches import (
    REAL_TOL,
    command_branch,
    measure_fold,
    measure_period_doubled_branch,
    measure_period_doubling,
    measure_threshold,
    nearest_to_minus_one,
    stable_period_two,
)
from .evaluation import Evaluation
from .file import (
    MAX_FILE_CHARS,
    PARAMETER_FIELDS,
    TARGET_FIELDS,
    TOP_LEVEL,
    Parameter,
    TargetFile,
    from_mapping,
    load,
    resolve,
    targets_dir,
)
from .kinds import KINDS, Kind
from .measurement import (
    GAP_SCALES,
    GROWTH_GAP_SCALE,
    MISSING_RESIDUAL,
    MULTIPLIER_GAP_SCALE,
    Measurement,
    met,
    residuals,
)
from .onset import (
    command_onset,
    floquet_growth,
    growth_rate,
    measure_onset_time,
    onset_of,
    subharmonic_amplitude,
)
from .options import (
    PICKS,
    BranchExistsOptions,
    BranchOptions,
    OnsetOptions,
    SweepPeakOptions,
    ThresholdOptions,
)
from .sweep import command_sweep_peak, measure_sweep_peak
from .target import Target

__all__ = [
    "GAP_SCALES", "GROWTH_GAP_SCALE", "KINDS", "MAX_FILE_CHARS", "MISSING_RESIDUAL",
    "MULTIPLIER_GAP_SCALE", "PARAMETER_FIELDS", "PICKS", "REAL_TOL", "TARGET_FIELDS",
    "TOP_LEVEL", "BranchExistsOptions", "BranchOptions", "Evaluation", "Kind", "Measurement",
    "OnsetOptions", "Parameter", "SweepPeakOptions", "Target", "TargetFile",
    "ThresholdOptions", "command_branch", "command_onset", "command_sweep_peak",
    "floquet_growth", "from_mapping", "growth_rate", "load", "measure_fold",
    "measure_onset_time", "measure_period_doubled_branch", "measure_period_doubling",
    "measure_sweep_peak", "measure_threshold", "met", "nearest_to_minus_one", "onset_of",
    "residuals", "resolve", "stable_period_two", "subharmonic_amplitude", "targets_dir",
]
