"""The features mode: fit the drive frequencies of the four case-(a) sweep
peaks (super/primary, in-phase/antiphase) to targets, the paper's modelled
ones by default (:func:`fit_peaks`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ...ensemble import Ensemble
from ...params import ConfigError, check_number
from ...scenes import Scene
from .. import experiments
from .parameters import (
    parameter_range,
    parameter_value,
    parse_bounds,
    scenes_at,
    unique_keys,
)
from .problem import MAX_EVALUATIONS, LeastSquaresProblem
from .result import NOISE_FACTOR, FitError, FitResult

#: the same for peak frequencies: a peak moves smoothly only on scales of
#: about 1e-3 of its frequency (envelope windows, parabolic refinement)
PEAK_RELATIVE_STEP = 1e-2
#: the case-(a) forward sweep of the features mode: 0 -> 120 Hz at 1 Hz/s
SWEEP_FROM_HZ, SWEEP_TO_HZ, SWEEP_RATE = 0.0, 120.0, 1.0
#: the paper's modelled case-(a) peaks (Cao et al. 2019), Hz, in the order of PEAK_KINDS
PAPER_MODEL_PEAKS_HZ = (31.0, 41.8, 62.3, 87.0)
PEAK_KINDS = (("super", "in-phase"), ("super", "antiphase"), ("primary", "in-phase"),
              ("primary", "antiphase"))


def parse_peaks(text: str | None) -> tuple[float, ...]:
    """``--target-peaks F1,F2,F3,F4`` (Hz, in the order of PEAK_KINDS); default the paper's."""
    if text is None or text == "":
        return PAPER_MODEL_PEAKS_HZ
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise FitError(f"--target-peaks {text!r}: expected four frequencies in Hz, "
                       "e.g. 31,41.8,62.3,87") from None
    if len(values) != len(PEAK_KINDS):
        raise FitError(f"--target-peaks {text!r}: expected four frequencies (Hz) of "
                       + ", ".join(f"{h}/{m}" for h, m in PEAK_KINDS))
    # a peak is looked for in the fitted sweep: one outside it cannot be found
    meta = {"unit": "Hz", "doc": f"a peak of the {SWEEP_FROM_HZ:g} to {SWEEP_TO_HZ:g} Hz "
                                 "sweep that is fitted", "low": SWEEP_FROM_HZ, "high": SWEEP_TO_HZ,
            "low_open": True, "high_open": False, "choices": None}
    for (harmonic, mode), value in zip(PEAK_KINDS, values):
        try:
            check_number(f"--target-peaks {harmonic}/{mode}", value, meta)
        except ConfigError as exc:
            raise FitError(str(exc)) from None
    return values


def sweep_peaks(lane_scenes: Sequence[Scene]) -> list[list[float | None]]:
    """The case-(a) forward sweep of every scene as one ensemble; per scene
    the drive frequency of the largest peak of each of PEAK_KINDS (None: missing)."""
    setups = [experiments.sweep_setup(s, SWEEP_FROM_HZ, SWEEP_TO_HZ, SWEEP_RATE) for s in lane_scenes]
    results = Ensemble([sim for sim, _, _ in setups]).run(setups[0][1])
    out = []
    for (_, _, chirp), samples in zip(setups, results):
        peaks = experiments.sweep_peaks(samples, chirp, SWEEP_RATE)
        row = []
        for harmonic, mode in PEAK_KINDS:
            match = [p for p in peaks if p.harmonic == harmonic and p.mode == mode]
            row.append(max(match, key=lambda p: p.amplitude_m).drive_hz if match else None)
        out.append(row)
    return out


def fit_peaks(scene: Scene, keys: Sequence[str], targets: Sequence[float] = PAPER_MODEL_PEAKS_HZ,
              bounds: Sequence[str] | None = None, max_evaluations: int = MAX_EVALUATIONS
              ) -> FitResult:
    """Fit ``keys`` so that the sweep's four peaks come to ``targets`` (Hz):
    least squares on the relative peak errors."""
    keys = unique_keys(keys)
    start = [parameter_value(scene, k) for k in keys]
    lower, upper = parse_bounds(bounds, keys, start, [parameter_range(scene, k) for k in keys])
    targets = np.asarray(targets, dtype=float)
    seen: list[dict] = []

    def residuals(thetas):
        rows = sweep_peaks(scenes_at(scene, keys, thetas))
        out = []
        for theta, row in zip(thetas, rows):
            peaks = np.array([np.nan if p is None else p for p in row])
            rel = peaks / targets - 1.0
            seen.append({"values": [float(v) for v in theta], "peaks_hz": [None if p is None else float(p)
                                                                           for p in row]})
            out.append(np.where(np.isfinite(rel), rel, 1.0))
        return out

    problem = LeastSquaresProblem(keys, start, residuals, PEAK_RELATIVE_STEP)
    result = problem.solve(lower, upper, max_evaluations)
    # the start and the optimum were swept as the base lanes of evaluations
    rows = {tuple(t["values"]): t["peaks_hz"] for t in seen}
    before, after = (rows.get(tuple(float(v) for v in theta)) for theta in (result.start, result.fitted))
    if before is None or after is None:
        before, after = sweep_peaks(scenes_at(scene, keys, [result.start, result.fitted]))
        result.runs += 2
    errors = [[None if p is None else p / t - 1.0 for p, t in zip(row, targets)]
              for row in (before, after)]
    missing = [f"{h}/{m}" for (h, m), p in zip(PEAK_KINDS, after) if p is None]
    if missing:
        result.problems.append(("peak_missing", f"the fitted sweep has no {', '.join(missing)} peak"))
    # what the peaks allow: each is read to about a window of the sweep (uniform: w / sqrt(12))
    resolution = min(1.0, max(0.1, 0.5 / SWEEP_RATE)) * SWEEP_RATE / math.sqrt(12.0)
    allowed = NOISE_FACTOR * float(np.sqrt(np.mean((resolution / targets) ** 2)))
    if not missing and not result.rms_after <= allowed:
        result.problems.append(("residual_too_large", (
            f"the RMS peak error {100 * result.rms_after:.3g} % is above what the peaks allow, "
            f"{100 * allowed:.3g} % ({NOISE_FACTOR:g} x their resolution, a sweep window of "
            f"{resolution * math.sqrt(12.0):g} Hz): no parameter values in the bounds put the "
            "peaks on the targets")))
    result.extra = {"scene": scene.name, "target_peaks_hz": [float(t) for t in targets],
                    "peak_kinds": [f"{h}/{m}" for h, m in PEAK_KINDS],
                    "peaks_before_hz": before, "peaks_after_hz": after,
                    "max_relative_error_before": _worst(errors[0]),
                    "max_relative_error_after": _worst(errors[1]),
                    "rms_unit": "relative", "rms_allowed": allowed, "trials": seen}
    return result


def _worst(errors: Sequence[float | None]) -> float:
    return math.inf if any(e is None for e in errors) else float(max(abs(e) for e in errors))
