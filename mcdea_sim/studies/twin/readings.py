"""The laser readings of a twin: the buffer that takes them in and counts
what is wrong with them (:class:`ReadingBuffer`), the members' predicted
readings (:func:`predict_readings`, cubic Hermite interpolation of their
samples), the laser noise from the readings' third differences, and the
members' start from the readings of a device already moving
(:func:`join_states`)."""

from __future__ import annotations

import collections
import math

import numpy as np

from ...sensor import SIGN

#: laser noise assumed at least this, m (a noise-free recording would make
#: the laser covariance singular)
MIN_NOISE_STD = 1e-7
#: the laser noise is estimated from third differences: a first estimate
#: from this many, the final one from NOISE_SAMPLES (about 0.5 s of both
#: lasers at 1 kHz: a 3 % standard error)
MIN_NOISE_SAMPLES = 40
NOISE_SAMPLES = 1000
#: joining a moving device: its state from this many last readings of a
#: laser, through a polynomial of this degree (a quartic through 5 readings
#: at 1 kHz: velocity within 0.012, 0.022 and 0.064 m/s RMS of a 2 mm
#: oscillation at 63, 95 and 120 Hz with 2 um noise; the quadratic through 6
#: used before was 0.19 m/s and 41 um off at 63 Hz, so far outside the
#: members' spread that the first analyses drove the parameters to their
#: bounds, depending on the phase the twin joined at)
JOIN_READINGS = 5
JOIN_DEGREE = 4
#: and the members' velocities spread this much about the fit, m/s
JOIN_VELOCITY_SPREAD = 0.05


class ReadingBuffer:
    """Readings received and not yet assimilated, per laser, and the counts
    of those that cannot be used (``counts``: the twin's counters).

    Readings that are not finite (REP 117), late (at or before the twin's
    time), out of the laser's range are counted and dropped; out-of-order
    ones are counted and used; duplicates and missing ones are counted when
    a window is taken (:meth:`take`)."""

    def __init__(self, sensor, reading_period: float, counts: collections.Counter) -> None:
        self.sensor = sensor
        #: the readings' period, s (gaps count readings missing)
        self.reading_period = reading_period
        self.counts = counts
        self._readings: list[tuple[np.ndarray, int, np.ndarray]] = []
        self._last_reading_t = [-math.inf, -math.inf]
        self._last_seen = [-math.inf, -math.inf]   # newest reading time per side (any window)
        self._last_usable = [-math.inf, -math.inf]   # the same of readings that can be used

    def add(self, t: np.ndarray | float, side: int, ranges: np.ndarray | float, now: float) -> None:
        """Laser ``side`` readings (m, REP 117 values allowed) at times ``t``
        (s), the twin being at ``now`` (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ranges = np.atleast_1d(np.asarray(ranges, dtype=float))
        if side not in (0, 1) or t.shape != ranges.shape or not len(t):
            return
        self.counts["readings_received"] += len(t)
        order = np.concatenate([[t[0] < self._last_seen[side]], np.diff(t) < 0])
        self.counts["readings_out_of_order"] += int(order.sum())
        self._last_seen[side] = max(self._last_seen[side], float(t.max()))
        late = t <= now
        self.counts["readings_late"] += int(late.sum())
        nan = np.isnan(ranges) & ~late
        self.counts["readings_nan"] += int(nan.sum())
        inside = (ranges >= self.sensor.min_range) & (ranges <= self.sensor.max_range)
        out = ~np.isnan(ranges) & ~inside & ~late
        self.counts["readings_out_of_range"] += int(out.sum())
        keep = ~late & inside & np.isfinite(t)
        if keep.any():
            self._readings.append((t[keep], side, ranges[keep]))
            self._last_usable[side] = max(self._last_usable[side], float(t[keep].max()))

    def drop(self, before: float) -> int:
        """Drop the buffered readings older than ``before`` (s); the count
        (also in ``readings_skipped``)."""
        kept, dropped = [], 0
        for t, side, r in self._readings:
            old = t < before
            dropped += int(old.sum())
            if not old.all():
                kept.append((t[~old], side, r[~old]))
        self._readings = kept
        self.counts["readings_skipped"] += dropped
        return dropped

    @property
    def newest(self) -> float:
        """Time of the newest reading received (s; -inf before any)."""
        return max(self._last_seen)

    @property
    def newest_usable(self) -> float:
        """Time of the newest reading that can be used (s; -inf before any)."""
        return max(self._last_usable)

    def take(self, t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Readings up to ``t_end`` (the window from the twin's time): times,
        sides, values (sorted by side, then time); the rest stay buffered."""
        inside, later = [], []
        for t, side, r in self._readings:
            now = t <= t_end
            if now.all():
                inside.append((t, np.full(len(t), side), r))
            elif now.any():
                inside.append((t[now], np.full(int(now.sum()), side), r[now]))
                later.append((t[~now], side, r[~now]))
            else:
                later.append((t, side, r))
        self._readings = later
        if not inside:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros(0)
        t = np.concatenate([x[0] for x in inside])
        sides = np.concatenate([x[1] for x in inside])
        values = np.concatenate([x[2] for x in inside])
        order = np.lexsort((t, sides))
        t, sides, values = t[order], sides[order], values[order]
        same = np.concatenate([[False], (np.diff(t) == 0) & (np.diff(sides) == 0)])
        self.counts["readings_duplicate"] += int(same.sum())
        t, sides, values = t[~same], sides[~same], values[~same]
        for side in (0, 1):   # gaps of more than a reading period: readings missing
            mine = t[sides == side]
            if not len(mine):
                continue
            previous = self._last_reading_t[side]
            steps = np.diff(np.concatenate([[previous], mine]) if math.isfinite(previous) else mine)
            gaps = np.rint(steps / self.reading_period) - 1
            self.counts["readings_missing"] += int(np.clip(gaps, 0, None).sum())
            self._last_reading_t[side] = max(previous, float(mine[-1]))
        return t, sides, values


def hermite(t: np.ndarray, d: np.ndarray, v: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of positions ``d`` with slopes ``v`` at
    increasing times ``t`` (last axis), evaluated at ``at`` (inside
    ``[t[0], t[-1]]``); ``d``, ``v``: ``(..., K)``."""
    j = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    t0, t1 = t[j], t[j + 1]
    h = t1 - t0
    s = (at - t0) / h
    s2, s3 = s * s, s * s * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    return (h00 * d[..., j] + h10 * h * v[..., j] + h01 * d[..., j + 1] + h11 * h * v[..., j + 1])

def predict_readings(standoff: float, t_start: float, start_states: np.ndarray, samples,
                     t_end: float, end_states: np.ndarray, times: np.ndarray,
                     sides: np.ndarray) -> np.ndarray:
    """Predicted readings ``(p, N)`` of every member at ``times`` (laser
    ``sides``), from its states at ``t_start`` and ``t_end`` (columns) and its
    samples between (``samples``: one per member)."""
    n = start_states.shape[1]
    out = np.full((len(times), n), np.nan)
    if not len(times):
        return out
    lengths = {len(x) for x in samples}
    if len(lengths) == 1:
        stack = np.stack([x.data for x in samples]) if lengths != {0} else np.zeros((n, 0, 7))
        grid = stack[0, :, 0] if stack.shape[1] else np.zeros(0)
        knots = np.concatenate([[t_start], grid, [t_end]])
        pos = np.concatenate([start_states[None, 0:2].transpose(2, 0, 1),
                              stack[:, :, 1:3], end_states[None, 0:2].transpose(2, 0, 1)], axis=1)
        vel = np.concatenate([start_states[None, 2:4].transpose(2, 0, 1),
                              stack[:, :, 3:5], end_states[None, 2:4].transpose(2, 0, 1)], axis=1)
        keep = np.concatenate([[True], np.diff(knots) > 1e-12])
        knots, pos, vel = knots[keep], pos[:, keep], vel[:, keep]
        for side in (0, 1):
            rows = np.flatnonzero(sides == side)
            if len(rows):
                d = hermite(knots, pos[:, :, side], vel[:, :, side], times[rows])   # (N, r)
                out[rows] = (standoff + SIGN[side] * d).T
        return out
    for i, x in enumerate(samples):   # lanes with different sample rows (a failed one)
        knots = np.concatenate([[t_start], x.t, [t_end]])
        pos = np.concatenate([start_states[0:2, i][:, None], x.data[:, 1:3].T,
                              end_states[0:2, i][:, None]], axis=1)
        vel = np.concatenate([start_states[2:4, i][:, None], x.data[:, 3:5].T,
                              end_states[2:4, i][:, None]], axis=1)
        keep = np.concatenate([[True], np.diff(knots) > 1e-12])
        for side in (0, 1):
            rows = np.flatnonzero(sides == side)
            if len(rows):
                d = hermite(knots[keep], pos[side, keep], vel[side, keep], times[rows])
                out[rows, i] = standoff + SIGN[side] * d
    return out


def last_readings(times: np.ndarray, sides: np.ndarray, values: np.ndarray, predicted: np.ndarray,
                  good: np.ndarray) -> tuple[list[tuple[float, float, float] | None],
                                             list[tuple[float, float] | None]]:
    """Per laser, the last reading of a window: predicted ``(t, mean, std)``
    over the ``good`` members (m) and measured ``(t, value)``; None for a
    laser without readings (or no good member)."""
    pred_last: list[tuple[float, float, float] | None] = [None, None]
    meas_last: list[tuple[float, float] | None] = [None, None]
    for side in (0, 1):
        rows = np.flatnonzero(sides == side)
        if len(rows) and good.any():
            r = rows[-1]
            pred_last[side] = (float(times[r]), float(predicted[r, good].mean()),
                               float(predicted[r, good].std(ddof=1)) if good.sum() > 1 else 0.0)
            meas_last[side] = (float(times[r]), float(values[r]))
    return pred_last, meas_last


def third_differences(times: np.ndarray, sides: np.ndarray, values: np.ndarray,
                      reading_period: float) -> list[np.ndarray]:
    """The third differences of each laser's readings one period apart (a
    window's: times, sides, values)."""
    parts = []
    for side in (0, 1):
        t, r = times[sides == side], values[sides == side]
        if len(t) < 8:
            continue
        even = np.abs(np.diff(t) - reading_period) < 0.1 * reading_period
        run = even[:-2] & even[1:-1] & even[2:]
        third = np.diff(r, 3)[run]
        parts.append(third)
    return parts


def noise_of_third_differences(third: np.ndarray) -> float:
    """The laser noise, m, from the third differences of readings one period
    apart: they are the noise's (``20 sigma^2``) and hardly the motion's
    (about ``(2 pi f h)^3`` of the amplitude: 2e-3 of it at 63 Hz and 1 kHz)."""
    # the standard deviation of the differences within 5 robust deviations
    # (a step of a command is not noise)
    mad = 1.4826 * float(np.median(np.abs(third - np.median(third))))
    inside = third[np.abs(third - np.median(third)) <= 5.0 * max(mad, 1e-300)]
    return float(np.std(inside)) / math.sqrt(20.0)


def join_states(states: np.ndarray, t: float, times: np.ndarray, sides: np.ndarray,
                values: np.ndarray, standoff: float, noise_std: float,
                rng: np.random.Generator) -> bool:
    """Members' positions and velocities (``states``, columns, changed in
    place) at the twin's time ``t`` from a window's readings (a polynomial
    of :data:`JOIN_DEGREE` through each laser's last :data:`JOIN_READINGS`),
    spread by the laser noise and :data:`JOIN_VELOCITY_SPREAD`. Only when
    both lasers have that many readings in the window (else nothing
    changes: a magnet left at the scene's rest while the other is joined, or
    a fit through two readings, put the members millimetres and metres a
    second off, and the first analysis drove the parameters to their
    bounds). Whether it joined."""
    n = states.shape[1]
    rows = [np.flatnonzero(sides == side)[-JOIN_READINGS:] for side in (0, 1)]
    if min(len(r) for r in rows) < JOIN_READINGS:
        return False
    for side in (0, 1):
        d = (values[rows[side]] - standoff) * SIGN[side]
        tau = times[rows[side]] - t
        c = np.polyfit(tau, d, JOIN_DEGREE)
        states[side] = c[-1] + noise_std * rng.standard_normal(n)
        states[2 + side] = c[-2] + JOIN_VELOCITY_SPREAD * rng.standard_normal(n)
    return True
