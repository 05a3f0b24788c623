"""The compiled functions of the ground floor: the drive signals' values
(see :mod:`mcdea_sim.signals`) and the membrane's stretch (see
:mod:`mcdea_sim.device`), which the generated right-hand side calls.

They are here, not in those modules, so that what needs no compiled code
(``mcdea-sim --help``, ``scenes``, reading a scene) does not import numba:
:mod:`mcdea_sim.signals` and :mod:`mcdea_sim.device` hand them out by name
(``from mcdea_sim.signals import signal_value`` imports this module).
"""

from __future__ import annotations

import math

from numba import njit

from .signal_layout import (
    CHIRP,
    CONSTANT,
    COSINE,
    RAMP,
    STEP,
    TWO_PI,
    U_KIND,
    U_PARAMS,
    U_SIDE,
    WAVEFORM,
)


@njit(cache=True, error_model="numpy")
def membrane_stretch(d: float, L: float, Lsq: float, lp: float) -> tuple[float, float]:
    """Slant length ``r = sqrt(d^2 + L^2)``, m, and radial stretch
    ``l1 = lp r / L`` of a membrane whose magnet sits at ``d``, m (annulus
    width ``L``, m, its square ``Lsq``, prestretch ``lp``). The one place
    this is written: the generated right-hand side calls it (see
    ``Model``), and so do the diagnostics (``Gent.limit_margins``)."""
    r = math.sqrt(d * d + Lsq)
    return r, lp * r / L



@njit(cache=True, error_model="numpy")
def chirp_phase(tau: float, f0: float, f1: float, duration: float) -> float:
    """Phase (rad) of a linear chirp tau seconds after its start."""
    if tau <= 0.0:
        return TWO_PI * f0 * tau
    if tau <= duration:
        return TWO_PI * (f0 * tau + 0.5 * (f1 - f0) / duration * tau * tau)
    return TWO_PI * (0.5 * (f0 + f1) * duration + f1 * (tau - duration))


@njit(cache=True, error_model="numpy", inline="always")
def signal_value(t: float, u, side: int) -> float:
    """Commanded voltage of ``side`` at time ``t`` (compiled).

    The two kinds on the hot path (held commands and DC plus AC) are
    evaluated inline; the others in :func:`_other_signal_value`.
    """
    base = side * U_SIDE
    kind = u[base + U_KIND]
    p = base + U_PARAMS
    if kind == CONSTANT:
        return u[p]
    if kind == COSINE:
        return u[p] + u[p + 1] * math.cos(TWO_PI * u[p + 2] * t + u[p + 3])
    if kind == WAVEFORM:
        return waveform_value(t, u, p)
    return _other_signal_value(t, u, side)


@njit(cache=True, error_model="numpy")
def waveform_phase(tau: float, f0: float, rate: float, sweep_end: float) -> float:
    """Phase (rad, without the segment's start phase) of a waveform segment
    ``tau`` seconds after its start: the frequency goes from ``f0`` at
    ``rate`` Hz/s until ``sweep_end`` s, then holds."""
    if tau <= 0.0:
        return TWO_PI * f0 * tau
    if tau <= sweep_end:
        return TWO_PI * (f0 + 0.5 * rate * tau) * tau
    return TWO_PI * ((f0 + 0.5 * rate * sweep_end) * sweep_end
                     + (f0 + rate * sweep_end) * (tau - sweep_end))


@njit(cache=True, error_model="numpy")
def waveform_weight(tau: float, ramp: float) -> float:
    """How far a waveform segment's dc and amplitude have moved from their
    previous values to their new ones ``tau`` s after its start (0 to 1)."""
    if tau >= ramp:
        return 1.0
    if tau <= 0.0:
        return 0.0
    return tau / ramp


@njit(cache=True, error_model="numpy", inline="always")
def waveform_value(t: float, u, p: int) -> float:
    """A waveform segment's voltage at ``t`` (parameters from ``u[p]``, the
    order of :meth:`Waveform.encode`)."""
    tau = t - u[p + 6]
    w = waveform_weight(tau, u[p + 7])
    dc = u[p + 4] + (u[p] - u[p + 4]) * w
    ac = u[p + 5] + (u[p + 1] - u[p + 5]) * w
    return dc + ac * math.cos(u[p + 3] + waveform_phase(tau, u[p + 2], u[p + 8], u[p + 9]))


@njit(cache=True, error_model="numpy")
def _other_signal_value(t: float, u, side: int) -> float:
    base = side * U_SIDE
    kind = int(u[base + U_KIND])
    p = base + U_PARAMS
    if kind == CHIRP:
        phase = chirp_phase(t - u[p + 4], u[p + 2], u[p + 3], u[p + 5])
        return u[p] + u[p + 1] * math.cos(phase + u[p + 6])
    if kind == STEP:
        return u[p + 1] if t >= u[p + 2] else u[p]
    if kind == RAMP:
        t0 = u[p + 2]
        t1 = u[p + 3]
        if t <= t0:
            return u[p]
        if t >= t1:
            return u[p + 1]
        return u[p] + (u[p + 1] - u[p]) * (t - t0) / (t1 - t0)
    # PIECEWISE: n times then n values stored in u from index u[p + 2]
    n = int(u[p])
    times = int(u[p + 2])
    values = times + n
    if t <= u[times]:
        return u[values]
    if t >= u[times + n - 1]:
        return u[values + n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if u[times + mid] <= t:
            lo = mid
        else:
            hi = mid
    if u[p + 1] == 0.0:
        return u[values + lo]
    w = (t - u[times + lo]) / (u[times + hi] - u[times + lo])
    return u[values + lo] + w * (u[values + hi] - u[values + lo])
