"""Analysis of simulated responses: sweep envelopes, resonance peaks and
their harmonic and mode, spectra, beats, Poincare sections."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# scipy.signal is not imported: it costs 0.8 s at start-up, most of the
# 1 s a sweep command may take (README, start-up); the two functions used
# from it are written here and tested against it (tests/test_analysis.py).

#: harmonic name by ratio of response frequency to drive frequency
HARMONICS = {0.5: "sub", 1.0: "primary", 2.0: "super"}


@dataclasses.dataclass(frozen=True)
class Peak:
    drive_hz: float       # drive frequency at the peak, Hz
    amplitude_m: float    # half peak-to-peak of d_I, m
    response_hz: float    # dominant response frequency, Hz
    harmonic: str         # super, primary or sub
    mode: str             # in-phase or antiphase

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def sweep_envelope(t: np.ndarray, x: np.ndarray, drive_hz: np.ndarray, window_s: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Amplitude (half peak-to-peak, after removing the window mean) of ``x``
    in consecutive windows of ``window_s`` seconds.

    Returns (window centre time, drive frequency there, amplitude).
    """
    dt = t[1] - t[0]
    n = max(4, round(window_s / dt))
    count = len(t) // n
    shaped = x[:count * n].reshape(count, n)
    amp = 0.5 * (shaped.max(axis=1) - shaped.min(axis=1))
    centre = t[:count * n].reshape(count, n).mean(axis=1)
    freq = drive_hz[:count * n].reshape(count, n).mean(axis=1)
    return centre, freq, amp


def dominant_frequency(t: np.ndarray, x: np.ndarray, fmin: float = 1.0) -> tuple[float, complex]:
    """Frequency (Hz) of the largest spectral line of ``x`` above ``fmin``
    (Hann window, parabolic interpolation) and its complex amplitude."""
    x = x - x.mean()
    n = len(x)
    dt = t[1] - t[0]
    spec = np.fft.rfft(x * np.hanning(n))
    freqs = np.fft.rfftfreq(n, dt)
    mag = np.abs(spec)
    mag[freqs < fmin] = 0.0
    i = int(np.argmax(mag))
    if 0 < i < len(mag) - 1:
        a, b, c = np.log(mag[i - 1] + 1e-300), np.log(mag[i] + 1e-300), np.log(mag[i + 1] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
    else:
        shift = 0.0
    return float((i + shift) * (freqs[1] - freqs[0])), complex(spec[i])


def spectrum(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of ``x`` (Hann window, amplitude-corrected)."""
    x = x - x.mean()
    n = len(x)
    window = np.hanning(n)
    spec = np.fft.rfft(x * window)
    return np.fft.rfftfreq(n, t[1] - t[0]), 2.0 * np.abs(spec) / window.sum()


def classify(t: np.ndarray, d_i: np.ndarray, d_ii: np.ndarray, drive_hz: float) -> tuple[float, str, str]:
    """(response frequency, harmonic, mode) of a stretch of response.

    The harmonic is the ratio of the dominant response frequency of ``d_I`` to
    the drive frequency, rounded to 1/2, 1 or 2; the mode compares the phase
    of both magnets at that frequency: within 90 degrees is in phase.
    """
    f_resp, _ = dominant_frequency(t, d_i, fmin=0.25 * drive_hz)
    ratio = f_resp / drive_hz if drive_hz > 0 else 0.0
    nearest = min(HARMONICS, key=lambda r: abs(math.log(max(ratio, 1e-9) / r)))
    harmonic = HARMONICS[nearest]
    # phase of both signals at the response frequency (single-bin DFT)
    w = np.hanning(len(t))
    basis = np.exp(-2j * math.pi * f_resp * t) * w
    a = np.sum((d_i - d_i.mean()) * basis)
    b = np.sum((d_ii - d_ii.mean()) * basis)
    mode = "in-phase" if (a * np.conj(b)).real > 0 else "antiphase"
    return f_resp, harmonic, mode


def find_peaks(t: np.ndarray, d_i: np.ndarray, d_ii: np.ndarray, drive_hz: np.ndarray,
               window_s: float = 0.5, prominence: float = 0.02,
               classify_window_s: float = 2.0) -> list[Peak]:
    """Resonance peaks of a sweep.

    Parameters
    ----------
    t, d_i, d_ii:
        Uniformly sampled response, s and m.
    drive_hz:
        Instantaneous drive frequency at each sample, Hz.
    window_s:
        Envelope window, s.
    prominence:
        Smallest peak prominence as a fraction of the largest amplitude.
    classify_window_s:
        Length of the stretch around each peak used to classify it, s.
    """
    centre, freq, amp = sweep_envelope(t, d_i, drive_hz, window_s)
    if len(amp) < 3:
        return []
    idx = prominent_peaks(amp, prominence * amp.max())
    peaks = []
    dt = t[1] - t[0]
    half = round(0.5 * classify_window_s / dt)
    for i in idx:
        j = int(np.searchsorted(t, centre[i]))
        lo, hi = max(0, j - half), min(len(t), j + half)
        f_resp, harmonic, mode = classify(t[lo:hi], d_i[lo:hi], d_ii[lo:hi], float(freq[i]))
        drive, height = _refine(freq, amp, i)
        peaks.append(Peak(drive, height, f_resp, harmonic, mode))
    return peaks


def prominent_peaks(x: np.ndarray, min_prominence: float) -> np.ndarray:
    """Indices of the local maxima of ``x`` whose prominence is at least
    ``min_prominence`` (as ``scipy.signal.find_peaks(x, prominence=...)``:
    a flat top counts once, at its middle; the prominence is the height
    above the higher of the two lowest points between the peak and the
    nearest higher sample, or the end, on each side)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    peaks = []
    i = 1
    while i < n - 1:
        if x[i - 1] < x[i]:
            ahead = i + 1
            while ahead < n - 1 and x[ahead] == x[i]:
                ahead += 1
            if x[ahead] < x[i]:
                peaks.append((i + ahead - 1) // 2)
                i = ahead
        i += 1
    keep = []
    for p in peaks:
        left_min = x[p]
        j = p
        while j >= 0 and x[j] <= x[p]:
            left_min = min(left_min, x[j])
            j -= 1
        right_min = x[p]
        j = p
        while j < n and x[j] <= x[p]:
            right_min = min(right_min, x[j])
            j += 1
        if x[p] - max(left_min, right_min) >= min_prominence:
            keep.append(p)
    return np.array(keep, dtype=int)


def analytic_signal(x: np.ndarray) -> np.ndarray:
    """The analytic signal of real ``x`` (``scipy.signal.hilbert``): the
    negative frequencies of its FFT removed, the positive ones doubled."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    spectrum = np.fft.fft(x)
    weight = np.zeros(n)
    weight[0] = 1.0
    if n % 2 == 0:
        weight[n // 2] = 1.0
        weight[1:n // 2] = 2.0
    else:
        weight[1:(n + 1) // 2] = 2.0
    return np.fft.ifft(spectrum * weight)


def _refine(x: np.ndarray, y: np.ndarray, i: int) -> tuple[float, float]:
    """Vertex of the parabola through the envelope points around index ``i``."""
    if 0 < i < len(y) - 1:
        denom = y[i - 1] - 2 * y[i] + y[i + 1]
        if denom < 0:
            shift = 0.5 * (y[i - 1] - y[i + 1]) / denom
            step = 0.5 * (x[i + 1] - x[i - 1])
            height = y[i] - 0.25 * (y[i - 1] - y[i + 1]) * shift
            return float(x[i] + shift * step), float(height)
    return float(x[i]), float(y[i])


def beat(t: np.ndarray, x: np.ndarray) -> tuple[float, np.ndarray]:
    """Beat frequency (Hz) and envelope of ``x``: the envelope is the
    magnitude of the analytic signal; its dominant frequency is the beat."""
    env = np.abs(analytic_signal(x - x.mean()))
    f_beat, _ = dominant_frequency(t, env, fmin=0.05)
    return f_beat, env


def strobe_times(t: np.ndarray, drive_hz: float | None = None, skip_s: float = 0.0,
                 phi: np.ndarray | None = None, level: float | None = None) -> np.ndarray:
    """Times (s) once per drive period, all at the same drive phase, from
    ``skip_s`` seconds after ``t[0]`` to the end of ``t``.

    Either by the clock, at the multiples of the period ``1 / drive_hz``
    (drive phase 0 of a signal ``cos(2 pi f t)``), or, given the drive's
    voltage ``phi`` (V) at the times ``t``, where it crosses ``level`` (V,
    default its mean: the DC part) upwards, linearly interpolated between
    samples (a drive of unknown frequency or phase, e.g. a recording).
    """
    t = np.asarray(t, dtype=float)
    if phi is None:
        if drive_hz is None:
            raise ValueError("strobe_times: give drive_hz or the drive's voltage phi")
        period = 1.0 / drive_hz
        return np.arange(math.ceil((t[0] + skip_s) / period) * period, t[-1], period)
    if len(t) < 2:
        return np.zeros(0)
    phi = np.asarray(phi, dtype=float)
    phi = phi - (float(np.mean(phi)) if level is None else level)
    up = np.flatnonzero((phi[:-1] < 0.0) & (phi[1:] >= 0.0))
    w = -phi[up] / (phi[up + 1] - phi[up])
    times = t[up] + w * (t[up + 1] - t[up])
    return times[times >= t[0] + skip_s]


def poincare(t: np.ndarray, x: np.ndarray, v: np.ndarray, drive_hz: float | None = None,
             skip_s: float = 0.0, phi: np.ndarray | None = None, level: float | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Poincare section of ``(x, v)`` sampled at times ``t``: the state once
    per drive period, at :func:`strobe_times` (by the clock at ``drive_hz``
    or by the drive's voltage ``phi`` crossing ``level``), linearly
    interpolated, after ``skip_s`` seconds of transient. One cluster of
    points: periodic; two: period two.

    Returns (strobe times [k], s; points [k, 2] of ``(x, v)``, their units).
    """
    times = strobe_times(t, drive_hz, skip_s, phi, level)
    return times, np.column_stack([np.interp(times, t, x), np.interp(times, t, v)])


def period_multiple(t: np.ndarray, x: np.ndarray, v: np.ndarray, drive_hz: float,
                    skip_s: float = 0.0, rel_tol: float = 0.02, limit: int | None = None) -> int:
    """How many drive periods the response takes to repeat (1: periodic, 2:
    period doubling, large: not periodic), from its Poincare points clustered
    at ``rel_tol`` of the trajectory's range in x and v; with ``limit``, any
    count above it is ``limit + 1``."""
    _, points = poincare(t, x, v, drive_hz, skip_s)
    keep = t >= t[0] + skip_s
    scale = np.array([np.ptp(x[keep]), np.ptp(v[keep])])
    return count_clusters(points, scale, rel_tol, limit)


def count_clusters(points: np.ndarray, scale: np.ndarray, rel_tol: float = 0.02,
                   limit: int | None = None) -> int:
    """Number of distinct points in a Poincare set: greedy clustering with a
    radius of ``rel_tol`` times ``scale`` (one value per coordinate, in its
    unit). One: periodic at the drive period; two: period doubling; many:
    quasi-periodic or chaotic. With ``limit``, counting stops at ``limit + 1``."""
    if len(points) == 0:
        return 0
    scale = np.where(np.asarray(scale, dtype=float) > 0, scale, 1.0)
    # plain floats: a numpy call per pair of points cost a millisecond a point
    # of a campaign
    centres: list[list[float]] = []
    for p in (np.asarray(points, dtype=float) / scale).tolist():
        if not any(max(abs(a - b) for a, b in zip(p, c)) < rel_tol for c in centres):
            centres.append(p)
            if limit is not None and len(centres) > limit:
                break
    return len(centres)
