"""The health judgement of a twin: OK / WARN / ERROR from its updates
(:class:`Health`), and parameter values for the messages."""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence

import numpy as np

from .etkf import chi2_bound
from .settings import TwinSettings

#: the estimates steady (within drift / 4) this long while the device
#: matches are the new reference a drift is measured from, s
REFERENCE_S = 10.0
#: health levels (diagnostic_msgs/DiagnosticStatus values)
OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
#: innovation ratio above which the twin has lost the device (ERROR)
LOST_RATIO = 100.0
#: units of parameters in messages, by field name (SI)
UNITS = {"eta": "Pa s", "gap": "m", "mass": "kg", "shear_modulus": "Pa", "k": "N m^z",
         "magnet_radius": "m", "frame_radius": "m", "thickness": "m"}


def describe_value(key: str, value: float) -> str:
    """``550 Pa s``, ``1.35 mm``: a parameter value for a person."""
    unit = UNITS.get(key.rsplit(".", 1)[-1], "")
    if unit == "m":
        return f"{value * 1e3:.4g} mm"
    return f"{value:.4g} {unit}".rstrip()


class Health:
    """OK / WARN / ERROR of a twin from its updates.

    WARN (an episode) when the innovations summed over ``window`` exceed
    their chi-square bound for longer than ``warn_after``, or when an
    estimate has moved by more than ``drift`` (relative, and three standard
    deviations) from where it settled; the message says which estimates
    moved since the episode began ("effects.viscosity.eta moved from
    550 Pa s to 470 Pa s in 1.2 s"). The episode ends, OK again, once the
    innovations have been within their bound and every estimate steady
    (within ``drift`` / 4) for ``clear_after``; where they settled is then
    the new reference. WARN too when no usable readings came for
    ``silence_after``. ERROR when most members report a fault event
    (breakdown, failed step) or the innovations exceed :data:`LOST_RATIO`
    times their bound for ``warn_after``. Nothing is judged during
    ``start_grace`` (the filter converging)."""

    def __init__(self, settings: TwinSettings, keys: Sequence[str]) -> None:
        self.settings = settings
        self.keys = list(keys)
        self.history: collections.deque = collections.deque()   # (t, nis, dof)
        self.means: collections.deque = collections.deque()     # (t, mean) over clear_after
        self.exceed_since: float | None = None
        self.within_since: float | None = None
        self.lost_since: float | None = None
        #: the estimates where the device last settled: (t, mean, std)
        self.reference: tuple[float, np.ndarray, np.ndarray] | None = None
        #: the WARN episode under way: its start and the reference it began from
        self.episode: tuple[float, tuple[float, np.ndarray, np.ndarray]] | None = None
        self.level = OK
        self.message = "starting"
        self.last_change = ""
        self.warnings = 0
        self.errors = 0
        self.exceeding = False
        self.start: float | None = None
        self._next_reference = -math.inf
        self._nis_sum = 0.0
        self._dof_sum = 0

    @property
    def boosting(self) -> bool:
        """Whether the parameters' walk is boosted: while the innovations
        exceed their bound (the device no longer matches)."""
        return self.exceeding

    def ratio(self) -> float:
        """The NIS summed over the window divided by its chi-square bound."""
        bound = chi2_bound(self._dof_sum, self.settings.alpha) if self._dof_sum else 0.0
        return self._nis_sum / bound if bound > 0 else 0.0

    def observe(self, t: float, nis: float, dof: int, mean: np.ndarray, std: np.ndarray,
                fault: str | None, silent_for: float) -> tuple[int, str]:
        s = self.settings
        if dof:
            self.history.append((t, nis, dof))
            self._nis_sum += nis
            self._dof_sum += dof
        while self.history and self.history[0][0] <= t - s.window:
            _, old_nis, old_dof = self.history.popleft()
            self._nis_sum -= old_nis
            self._dof_sum -= old_dof
        if not self.history:
            self._nis_sum, self._dof_sum = 0.0, 0
        self.means.append((t, mean.copy(), std.copy()))
        while self.means and self.means[0][0] < t - max(s.clear_after, REFERENCE_S):
            self.means.popleft()
        ratio = self.ratio()
        if self.start is None:
            self.start = t
        if t - self.start < s.start_grace:   # converging: not judged yet
            self.history.clear()
            self._nis_sum, self._dof_sum = 0.0, 0
            self.reference = (t, mean.copy(), std.copy())
            self.level, self.message = (ERROR, fault) if fault else (
                OK, f"converging ({t - self.start:.2f} s)")
            return self.level, self.message
        self.exceeding = ratio > 1.0
        if self.exceeding:
            self.exceed_since = t if self.exceed_since is None else self.exceed_since
            self.within_since = None
        else:
            self.exceed_since = None
            self.within_since = t if self.within_since is None else self.within_since
        innovations = self.exceed_since is not None and t - self.exceed_since >= s.warn_after
        drifted = self._drifted(mean, std)
        if self.episode is None and (innovations or drifted):
            self.episode = (t, self.reference or (t, mean.copy(), std.copy()))
        level, message = OK, f"matching (innovations {ratio:.2f} of their bound)"
        if self.episode is not None:
            moved = self.moved(t, mean, std)
            if "moved from" in moved:
                self.last_change = moved
            steady = (not self.exceeding and self.within_since is not None
                      and t - self.within_since >= s.clear_after
                      and self._steady(t, s.clear_after))
            if steady:
                self.episode = None
                self.reference = (t, mean.copy(), std.copy())
            else:
                level = WARN
                if self.exceeding:
                    message = (f"innovations above their bound for {t - self.exceed_since:.2f} s "
                               f"({ratio:.1f} of it): {moved}")
                elif drifted:
                    message = f"estimates moved: {moved}"
                else:
                    message = f"settling after a change: {moved}"
        if (self.episode is None and not self.exceeding and t >= self._next_reference
                and self._steady(t, REFERENCE_S)):
            # settled for a while: where the estimates are is the reference
            self.reference = (t, mean.copy(), std.copy())
            self._next_reference = t + 1.0
        if level == OK and self.last_change:
            message += f"; last change: {self.last_change}"
        if silent_for >= s.silence_after:
            level, message = WARN, f"no usable readings for {silent_for:.1f} s"
        if ratio > LOST_RATIO:
            self.lost_since = t if self.lost_since is None else self.lost_since
        else:
            self.lost_since = None
        if self.lost_since is not None and t - self.lost_since >= s.warn_after:
            level, message = ERROR, (f"lost the device: innovations {ratio:.0f} times their "
                                     "bound")
        if fault:
            level, message = ERROR, fault
        if level == WARN and self.level != WARN:
            self.warnings += 1
        if level == ERROR and self.level != ERROR:
            self.errors += 1
        self.level, self.message = level, message
        return level, message

    def _drifted(self, mean: np.ndarray, std: np.ndarray) -> bool:
        """An estimate more than ``drift`` (and 3 std) from the reference."""
        if self.reference is None or self.settings.drift <= 0:
            return False
        _, ref, ref_std = self.reference
        change = np.abs(mean - ref)
        return bool(np.any((change > self.settings.drift * np.abs(ref))
                           & (change > 3.0 * np.hypot(std, ref_std))))

    def _steady(self, t: float, span: float) -> bool:
        """Every estimate within ``drift`` / 4 of where it is now over the
        last ``span`` s."""
        if not self.means or t - self.means[0][0] < 0.9 * span:
            return False
        now = self.means[-1][1]
        recent = np.array([m for when, m, _ in self.means if when >= t - span])
        spread = np.max(np.abs(recent - now), axis=0)
        return bool(np.all(spread <= max(self.settings.drift, 1e-3) / 4 * np.abs(now)))

    def moved(self, t: float, mean: np.ndarray, std: np.ndarray) -> str:
        """Which estimates moved since the episode began (more than three
        combined standard deviations)."""
        if self.episode is None:
            return "no estimate has moved"
        began, (_, mean0, std0) = self.episode
        parts = []
        for i, key in enumerate(self.keys):
            change = mean[i] - mean0[i]
            if abs(change) > 3.0 * math.hypot(std[i], std0[i]):
                parts.append(f"{key} moved from {describe_value(key, mean0[i])} to "
                             f"{describe_value(key, mean[i])} in {t - began:.1f} s")
        if not parts:
            return ("no estimated parameter has moved (" + ", ".join(self.keys)
                    + "): the change is elsewhere")
        return "; ".join(parts)
