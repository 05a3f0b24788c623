"""What a fit says: its error, its result, and the factor it is judged by."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...params import ConfigError

#: a fit explains a recording when its residual RMS is within this factor of
#: the reading error the data allow (laser noise, resolution step / sqrt(12),
#: float32 rounding), where they are known (our recordings; a scene whose
#: sensor states its noise or resolution)
NOISE_FACTOR = 2.0


class FitError(ConfigError):
    """Measurements that cannot be fitted, or a fit that fails (the message says why)."""


@dataclasses.dataclass
class FitResult:
    """What a fit found."""
    keys: list[str]
    start: np.ndarray
    fitted: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    rms_before: float            # residual RMS at the start (m, or relative for peaks)
    rms_after: float
    n_residuals: int
    runs: int                    # simulated trajectories (ensemble lanes)
    evaluations: int             # ensemble calls
    message: str
    extra: dict = dataclasses.field(default_factory=dict)
    converged: bool = True       # the optimizer's own criterion (not: evaluations ran out)
    at_bound: list[str] = dataclasses.field(default_factory=list)   # keys ended at a bound
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    #: what the fit found wrong with itself: (kind, one-line reason), kinds of
    #: :data:`mcdea_sim.status.KINDS`; empty when the fit fitted
    problems: list[tuple[str, str]] = dataclasses.field(default_factory=list)

    @property
    def fitted_ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        """Everything, as plain data (non-finite numbers stay: write it with
        :func:`mcdea_sim.status.dumps`, which makes them null with
        :meth:`null_reasons`)."""
        return {"converged": self.converged,
                "parameters": {k: {"start": float(s), "fitted": float(f), "stderr": float(e),
                                   "relative_change": float(f / s - 1.0),
                                   "at_bound": k in self.at_bound,
                                   "bounds": ([float(self.lower[i]), float(self.upper[i])]
                                              if self.lower is not None else None)}
                               for i, (k, s, f, e) in enumerate(zip(self.keys, self.start,
                                                                    self.fitted, self.stderr))},
                "correlation": [[float(c) for c in row] for row in self.correlation],
                "rms_before": self.rms_before, "rms_after": self.rms_after,
                "residuals": self.n_residuals, "runs": self.runs,
                "evaluations": self.evaluations, "message": self.message,
                "problems": [{"kind": k, "message": m} for k, m in self.problems], **self.extra}

    def null_reasons(self) -> dict[str, str]:
        """Why a value of :meth:`as_dict` that is not finite is null (by its JSON path)."""
        reasons = {}
        for i, key in enumerate(self.keys):
            if not math.isfinite(self.stderr[i]):
                reasons[f"parameters.{key}.stderr"] = (
                    "not finite: the data do not determine this parameter (J^T J is singular)")
            for j in range(len(self.keys)):
                reasons[f"correlation[{i}][{j}]"] = "not finite: a standard error is zero or not finite"
        for when in ("before", "after"):
            reasons[f"max_relative_error_{when}"] = "a peak is missing from the sweep"
        return reasons
