"""Static figures (matplotlib, PNG) of frequency responses, beats and the
phase tuning of case (c), from simulated runs.

The functions take arrays (SI units) and return a
:class:`matplotlib.figure.Figure` (no pyplot state, any backend);
``scripts/make_figures.py`` runs the simulations and saves them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from .. import analysis
from . import derived

MM = 1e3
DIRECTION_STYLE = {"forward": {"color": "#1f77b4", "lw": 1.4, "label": "forward sweep (up)"},
                   "backward": {"color": "#ff7f0e", "lw": 1.4, "ls": "--", "label": "backward sweep (down)"}}
SIDE_COLOURS = {"I": "#1f77b4", "II": "#d62728"}
MODE_COLOURS = {"in-phase": "#2ca02c", "antiphase": "#9467bd"}
#: how the harmonic of a peak (response / drive frequency) is written on a figure
HARMONIC_NAMES = {"super": "super (2$\\Omega$)", "primary": "primary ($\\Omega$)",
                  "sub": "sub ($\\Omega$/2)"}


def sweep_curve(t: np.ndarray, x: np.ndarray, drive_hz: np.ndarray, window_s: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """(drive frequency, Hz; amplitude, unit of ``x``) of a sweep: half
    peak-to-peak of ``x`` in windows of ``window_s`` seconds."""
    _, freq, amp = analysis.sweep_envelope(t, x, drive_hz, window_s)
    return freq, amp


def frequency_response_figure(curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
                              peaks: Mapping[str, Sequence[analysis.Peak]],
                              title: str, reference_hz: Sequence[float] = (),
                              reference_label: str = "") -> Figure:
    """Amplitude of ``d_I`` against drive frequency, forward and backward on
    the same axes, with the peaks marked and labelled (harmonic, mode).

    Parameters
    ----------
    curves:
        ``direction -> (drive frequency Hz, amplitude m)``.
    peaks:
        ``direction -> peaks`` (:class:`mcdea_sim.analysis.Peak`).
    reference_hz:
        Frequencies to tick at the top (e.g. the published peaks), Hz.
    """
    fig = Figure(figsize=(9.0, 5.0), layout="constrained")
    ax = fig.add_subplot()
    top = 0.0
    for direction, (freq, amp) in curves.items():
        ax.plot(freq, amp * MM, **DIRECTION_STYLE[direction])
        top = max(top, float(np.nanmax(amp)) * MM)
    forward_hz = [p.drive_hz for p in peaks.get("forward", ())]
    placed: list[tuple[float, float]] = []     # (drive Hz, offset pt) of labels already drawn
    for direction, found in peaks.items():
        colour = DIRECTION_STYLE[direction]["color"]
        marker = "v" if direction == "forward" else "^"
        for k, p in enumerate(found):
            ax.plot(p.drive_hz, p.amplitude_m * MM, marker=marker, color=colour, ms=7, mec="k", mew=0.6,
                    ls="none", label=f"peaks, {direction} ({len(found)})" if k == 0 else None)
            # label every forward peak, and backward peaks where the sweeps disagree (hysteresis)
            if direction == "forward" or min((abs(p.drive_hz - f) for f in forward_hz), default=9e9) > 1.0:
                left = direction == "backward"
                rise = 14 + max((off + 42 for f, off in placed if abs(f - p.drive_hz) < 12.0), default=0)
                placed.append((p.drive_hz, rise - 14))
                ax.annotate(f"{p.drive_hz:.1f} Hz\n{HARMONIC_NAMES.get(p.harmonic, p.harmonic)}\n{p.mode}",
                            (p.drive_hz, p.amplitude_m * MM), xytext=(-34 if left else 0, rise),
                            textcoords="offset points", ha="center", va="bottom", fontsize=8,
                            arrowprops={"arrowstyle": "-", "color": colour, "lw": 0.6} if left or rise > 14
                            else None,
                            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": colour, "lw": 0.6})
    for f in reference_hz:
        ax.axvline(f, color="0.6", lw=0.8, ls=":", zorder=0)
    if reference_hz:
        ax.plot([], [], color="0.6", lw=0.8, ls=":", label=reference_label)
    ax.set_ylim(0, top * 1.45)
    ax.set_xlabel("drive frequency  $\\Omega/2\\pi$  (Hz)   [labels: response at 2$\\Omega$ = super, "
                  "at $\\Omega$ = primary; mode of the two magnets]")
    ax.set_ylabel("amplitude of $d_I$ (half peak-to-peak, mm)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    return fig


def beat_figure(t: np.ndarray, d_i: np.ndarray, d_ii: np.ndarray, drive_hz: tuple[float, float],
                title: str) -> Figure:
    """Beats of case (d): both displacements with their envelopes, and the
    modal coordinates (in phase, antiphase), against time."""
    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    f_beat, _ = analysis.beat(t, d_i)
    span = max(3, round(1.0 / (min(drive_hz) * (t[1] - t[0]))))   # one period of the slower drive
    for ax, name, d in ((axes[0], "I", d_i), (axes[1], "II", d_ii)):
        ax.plot(t, d * MM, color=SIDE_COLOURS[name], lw=0.5, label=f"$d_{{{name}}}$")
        for k, extreme in enumerate((np.argmax, np.argmin)):
            when, value = _per_window(t, d, span, extreme)
            ax.plot(when, value * MM, color="k", lw=1.0,
                    label="envelope (max and min in each drive period)" if k == 0 else None)
        ax.set_ylabel(f"$d_{{{name}}}$ (mm)")
        low, high = np.nanmin(d) * MM, np.nanmax(d) * MM
        ax.set_ylim(low, high + 0.35 * (high - low))
        ax.legend(loc="upper right", fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
    in_phase, antiphase = derived.modal_coordinates(d_i, d_ii)
    axes[2].plot(t, (in_phase - in_phase.mean()) * MM, color=MODE_COLOURS["in-phase"], lw=0.5,
                 label="in phase $(d_I+d_{II})/2$")
    axes[2].plot(t, (antiphase - antiphase.mean()) * MM, color=MODE_COLOURS["antiphase"], lw=0.5,
                 label="antiphase $(d_I-d_{II})/2$")
    low, high = np.nanmin(in_phase - in_phase.mean()) * MM, np.nanmax(in_phase - in_phase.mean()) * MM
    axes[2].set_ylim(low, high + 0.35 * (high - low))
    axes[2].set_ylabel("modal coordinate\nabout its mean (mm)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(loc="upper right", fontsize=8, ncol=2)
    axes[2].grid(alpha=0.3)
    axes[0].set_title(f"{title}\ndrives {drive_hz[0]:g} Hz and {drive_hz[1]:g} Hz, response at twice "
                      f"the drive; the envelope of $d_I$ beats at {f_beat:.3f} Hz")
    return fig


def phase_tuning_figure(curves: Sequence[tuple[float, np.ndarray, np.ndarray, np.ndarray]],
                        title: str, peaks: Sequence[Sequence[analysis.Peak]] = ()) -> Figure:
    """Case (c): sweeps for several relative phases ``theta`` of the two drives.

    ``curves``: ``(theta rad, drive frequency Hz, in-phase amplitude m,
    antiphase amplitude m)`` per sweep; ``peaks``: the classified peaks of
    each sweep, marked on the curve of their mode."""
    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    cmap = _colormap(len(curves))
    groups: dict[tuple[str, str], list[tuple[float, float]]] = {}   # (drive Hz, mm) per kind
    for k, ((theta, freq, amp_in, amp_anti), colour) in enumerate(zip(curves, cmap)):
        label = f"$\\theta$ = {_pi_label(theta)}"
        axes[0].plot(freq, amp_in * MM, color=colour, lw=1.3, label=label)
        axes[1].plot(freq, amp_anti * MM, color=colour, lw=1.3, label=label)
        for p in (peaks[k] if k < len(peaks) else ()):
            row, amp = (0, amp_in) if p.mode == "in-phase" else (1, amp_anti)
            height = float(np.interp(p.drive_hz, freq, amp)) * MM
            axes[row].plot(p.drive_hz, height, marker="o", ms=5, color=colour, mec="k", mew=0.6, ls="none")
            groups.setdefault((p.harmonic, p.mode), []).append((p.drive_hz, height))
    for (harmonic, mode), found in groups.items():
        ax = axes[0 if mode == "in-phase" else 1]
        freqs = [f for f, _ in found]
        span = f"{np.mean(freqs):.1f} Hz" if max(freqs) - min(freqs) < 1.0 else \
            f"{min(freqs):.0f}-{max(freqs):.0f} Hz"
        name = HARMONIC_NAMES.get(harmonic, harmonic)
        ax.annotate(f"{name}\n{mode}, {span}", (float(np.mean(freqs)), max(h for _, h in found)),
                    xytext=(0, 8), textcoords="offset points", ha="center", va="bottom",
                    fontsize=8, color="0.2")
    axes[0].set_ylabel("in-phase amplitude\n$(d_I+d_{II})/2$ (mm)")
    axes[1].set_ylabel("antiphase amplitude\n$(d_I-d_{II})/2$ (mm)")
    axes[1].set_xlabel("drive frequency  $\\Omega/2\\pi$  (Hz), both membranes")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(0, ax.get_ylim()[1] * 1.3)
    axes[0].legend(loc="upper left", fontsize=9, ncol=len(curves))
    axes[0].set_title(title)
    return fig


def _per_window(t: np.ndarray, x: np.ndarray, n: int, pick) -> tuple[np.ndarray, np.ndarray]:
    """Time and value of ``pick`` (argmax or argmin) of ``x`` in consecutive windows of ``n`` samples."""
    count = len(x) // n
    shaped = x[:count * n].reshape(count, n)
    index = pick(shaped, axis=1) + n * np.arange(count)
    return t[index], x[index]


def _colormap(n: int) -> list:
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(0.9 * k / max(1, n - 1)) for k in range(n)]


def _pi_label(theta: float) -> str:
    frac = theta / math.pi
    for num, den in ((0, 1), (1, 4), (1, 2), (3, 4), (1, 1), (5, 4), (3, 2), (7, 4), (2, 1)):
        if abs(frac - num / den) < 1e-9:
            if num == 0:
                return "0"
            head = "" if num == 1 else str(num)
            return f"{head}$\\pi$" if den == 1 else f"{head}$\\pi$/{den}"
    return f"{theta:.2f} rad"
