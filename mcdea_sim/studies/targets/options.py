"""The ``measure`` options of a target, one class per kind."""

from __future__ import annotations

import dataclasses

from ...params import Params, param

PICKS = ("highest", "lowest", "nearest")
#: ``param`` under another name: a field of these classes is called ``param``
declare = param


@dataclasses.dataclass(frozen=True)
class SweepPeakOptions(Params):
    """A chirp sweep (``mcdea-sim sweep``) and the peak of one kind."""
    section = "measure"
    start: float = declare(0.0, "Hz", "start frequency of the sweep", 0.0, 1e5)
    end: float = declare(120.0, "Hz", "end frequency of the sweep", 0.0, 1e5)
    rate: float = declare(1.0, "Hz/s", "sweep rate", 0.0, 1e5, low_open=True)
    sample_rate: float = declare(2000.0, "Hz", "samples per second analysed", 0.0, 1e7,
                               low_open=True)
    harmonic: str = declare("primary", "", "response harmonic of the peak",
                          choices=("super", "primary", "sub"))
    mode: str = declare("in-phase", "", "mode of the peak", choices=("in-phase", "antiphase"))


@dataclasses.dataclass(frozen=True)
class BranchOptions(Params):
    """A continuation of periodic orbits in ``param`` over ``[start, end]``
    (``mcdea-sim orbits``) and the bifurcation picked on it."""
    section = "measure"
    param: str = declare("drive.freq", None, "continuation parameter")
    start: float = declare(0.0, "-", "start of the continuation range", None, None)
    end: float = declare(1.0, "-", "end of the continuation range", None, None)
    pick: str = declare("nearest", "", "which bifurcation of the window (nearest: to the "
                      "published value)", choices=PICKS)
    window_low: float | None = declare(None, None, "bifurcations below this are not this "
                                     "target's (default: the whole range)")
    window_high: float | None = declare(None, None, "bifurcations above this are not this "
                                      "target's (default: the whole range)")
    settle: float = declare(4.0, "s", "brute-force run before shooting", 0.0, 1e3, low_open=True)
    max_step: float = declare(0.01, "-", "largest continuation step (scaled; 1 is the range): "
                            "small enough not to step over a narrow period-doubling interval",
                            0.0, 1.0, low_open=True)


@dataclasses.dataclass(frozen=True)
class BranchExistsOptions(Params):
    """A continuation with the period-two branches switched onto."""
    section = "measure"
    param: str = declare("drive.freq", None, "continuation parameter")
    start: float = declare(0.0, "-", "start of the continuation range", None, None)
    end: float = declare(1.0, "-", "end of the continuation range", None, None)
    settle: float = declare(4.0, "s", "brute-force run before shooting", 0.0, 1e3, low_open=True)
    max_step: float = declare(0.01, "-", "largest continuation step (scaled)", 0.0, 1.0,
                            low_open=True)


@dataclasses.dataclass(frozen=True)
class ThresholdOptions(Params):
    """A bifurcation of a one-parameter continuation followed in a second
    parameter (``orbits --follow``), and the extreme of the second parameter
    along the curve (where the bifurcation appears)."""
    section = "measure"
    bifurcation: str = declare("fold", "", "kind of bifurcation followed",
                             choices=("fold", "period_doubling"))
    param: str = declare("drive.freq", None, "first continuation parameter")
    start: float = declare(0.0, "-", "start of the first continuation's range", None, None)
    end: float = declare(1.0, "-", "end of the first continuation's range", None, None)
    pick: str = declare("highest", "", "which bifurcation of the range is followed",
                      choices=("highest", "lowest"))
    param2: str = declare("drive.I.ratio", None, "second parameter")
    to2: float = declare(0.0, "-", "where the curve takes the second parameter", None, None)
    extreme: str = declare("min", "", "the threshold is the curve's smallest (min) or largest "
                         "(max) value of the second parameter", choices=("min", "max"))
    settle: float = declare(4.0, "s", "brute-force run before shooting", 0.0, 1e3, low_open=True)
    max_step: float = declare(0.01, "-", "largest step of the first continuation (scaled)",
                            0.0, 1.0, low_open=True)
    max_points: int = declare(200, "-", "points of the curve", 2, 100000)


@dataclasses.dataclass(frozen=True)
class OnsetOptions(Params):
    """A brute-force run from the scene's initial state, the amplitude of
    the response at half the drive frequency in windows, and the time it
    sets in."""
    section = "measure"
    duration: float = declare(30.0, "s", "length of the run", 0.0, 1e4, low_open=True)
    coordinate: str = declare("d_I", "", "the response analysed: a magnet, or the in-phase "
                            "(d_I + d_II)/2 or antiphase (d_I - d_II)/2 coordinate",
                            choices=("d_I", "d_II", "in_phase", "antiphase"))
    window_periods: int = declare(16, "-", "analysis window, drive periods (even: a whole number "
                                "of subharmonic periods)", 2, 100000)
    level: float = declare(0.5, "-", "onset: the subharmonic amplitude reaches this fraction of "
                         "its settled value", 0.0, 1.0, low_open=True, high_open=True)
    settled_m: float = declare(1e-4, "m", "a subharmonic amplitude above this at the end of the "
                             "run counts as set in", 0.0, 1.0, low_open=True)
    reference_m: float = declare(1e-3, "m", "settled amplitude assumed when the run ends before "
                               "the onset (the growth is extrapolated to it)", 0.0, 1.0,
                               low_open=True)
    cap: float = declare(300.0, "s", "longest onset reported (no growth: this)", 0.0, 1e6,
                       low_open=True)
    seed_m: float = declare(0.0, "m", "added to d_I at the start (0: the scene's state; its "
                          "asymmetry is round-off)", 0.0, 1.0)
