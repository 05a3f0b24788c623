"""The target kinds: each kind's options, measurement, command and unit."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

from ...params import Params
from .branches import (
    command_branch,
    measure_fold,
    measure_period_doubled_branch,
    measure_period_doubling,
    measure_threshold,
)
from .measurement import Measurement, Point
from .onset import command_onset, measure_onset_time
from .options import (
    BranchExistsOptions,
    BranchOptions,
    OnsetOptions,
    SweepPeakOptions,
    ThresholdOptions,
)
from .sweep import command_sweep_peak, measure_sweep_peak
from .target import Target


@dataclasses.dataclass(frozen=True)
class Kind:
    options: type[Params]
    measure: Callable[[Point, Target], Measurement]
    command: Callable[[Target, Mapping[str, float]], str]
    unit: str
    doc: str


#: target kinds: name -> options, measurement, command, unit of the value
KINDS: dict[str, Kind] = {
    "sweep_peak": Kind(SweepPeakOptions, measure_sweep_peak, command_sweep_peak, "Hz",
                       "drive frequency of the largest sweep peak of a harmonic and mode"),
    "fold": Kind(BranchOptions, measure_fold, command_branch, "param",
                 "location of a fold of a continuation"),
    "period_doubling": Kind(BranchOptions, measure_period_doubling, command_branch, "param",
                            "location of a period doubling of a continuation"),
    "period_doubled_branch": Kind(BranchExistsOptions, measure_period_doubled_branch,
                                  command_branch, "param",
                                  "a stable period-two orbit at the published parameter"),
    "threshold": Kind(ThresholdOptions, measure_threshold, command_branch, "param2",
                      "where a bifurcation appears in a second parameter (two-parameter curve)"),
    "onset_time": Kind(OnsetOptions, measure_onset_time, command_onset, "s",
                       "onset of the subharmonic in a brute-force run from the scene's start"),
}
