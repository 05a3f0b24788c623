"""Quantities derived from sample rows for display (numpy only).

Everything here works on plain arrays so the offline recorder, the live
sink and the static figures show the same thing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage
from scipy import signal as sps

from .. import analysis

#: an AC drive smaller than this (V amplitude) is treated as no drive
MIN_DRIVE_AC_V = 1.0


def modal_coordinates(d_i: np.ndarray, d_ii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-phase ``(d_I + d_II)/2`` and antiphase ``(d_I - d_II)/2`` coordinates
    (same unit as the inputs)."""
    d_i = np.asarray(d_i, dtype=float)
    d_ii = np.asarray(d_ii, dtype=float)
    return 0.5 * (d_i + d_ii), 0.5 * (d_i - d_ii)


def envelope(x: np.ndarray, period_samples: int | Sequence[int] = 1) -> np.ndarray:
    """Beat envelope of ``x``: the magnitude of its analytic signal about the
    mean (:func:`mcdea_sim.analysis.beat`), then a centred moving mean over
    each of ``period_samples`` samples in turn (one period of each drive).

    A response with parts at the drive frequency and at twice it (primary
    and superharmonic) has an analytic-signal magnitude that ripples at the
    drive frequency; the mean over one drive period has zeros at the drive
    frequency and all its harmonics, so that ripple goes and the slow beat
    stays (a 2 Hz beat under a 31 Hz drive keeps 99 % of its swing). Two
    drives (case (d), 31 and 32 Hz) get one mean for each. At the ends the
    window is cut short (``mode="nearest"``). NaN samples give a NaN
    envelope."""
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    if finite.sum() < 8:
        return np.full_like(x, np.nan)
    filled = np.where(finite, x, np.nanmean(x))
    env = np.abs(sps.hilbert(filled - filled.mean()))    # as analysis.beat, without its FFT
    periods = [period_samples] if np.isscalar(period_samples) else list(period_samples)
    for size in periods:
        if size > 1:
            env = ndimage.uniform_filter1d(env, size=int(size), mode="nearest")
    return np.where(finite, env, np.nan)


def drive_frequency(t: np.ndarray, phi: np.ndarray) -> float:
    """Drive frequency (Hz) seen in a stretch of commanded voltage ``phi`` (V):
    the dominant spectral line, or 0 when the voltage has no AC part."""
    phi = np.asarray(phi, dtype=float)
    if len(phi) < 16 or not np.isfinite(phi).all():
        return 0.0
    if 0.5 * np.ptp(phi) < MIN_DRIVE_AC_V:
        return 0.0
    f, _ = analysis.dominant_frequency(np.asarray(t, dtype=float), phi, fmin=0.2)
    return f


def drive_side(phi_i: np.ndarray, phi_ii: np.ndarray) -> int | None:
    """The membrane (0 = I, 1 = II) with the larger AC drive, None if neither
    oscillates."""
    spans = [0.5 * np.ptp(p) if len(p) and np.isfinite(p).all() else 0.0 for p in (phi_i, phi_ii)]
    if max(spans) < MIN_DRIVE_AC_V:
        return None
    return int(np.argmax(spans))


def window_spectrum(t: np.ndarray, x: np.ndarray, f_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of ``x`` up to ``f_max`` Hz (Hann window,
    amplitude-corrected, :func:`mcdea_sim.analysis.spectrum`).

    Returns (bin frequencies, Hz; amplitudes, unit of ``x``)."""
    freqs, amp = analysis.spectrum(np.asarray(t, dtype=float), np.asarray(x, dtype=float))
    keep = freqs <= f_max
    return freqs[keep], amp[keep]
