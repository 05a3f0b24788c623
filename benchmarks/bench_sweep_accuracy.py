"""Accuracy in a user's terms: where the default integrator puts a sweep's
peaks and jumps, against a tight-tolerance reference (prints numbers; not
a test).

For each shipped paper scene (cases (a)-(d)) the sweep of the README, 0 to
120 Hz at 1 Hz/s forward and back, is run with the scene's integrator (the
default) and with ``dop853`` at rtol 1e-12, atol 1e-14 (the reference).
From each run:

- the **peaks**: :func:`mcdea_sim.analysis.find_peaks`, as ``mcdea-sim
  sweep`` reports them (drive frequency of each envelope maximum, refined);
- the **jumps**: where the response's amplitude, per drive period, changes
  by more than a factor 1.6 between the 5 periods before and the 5 after a
  period's end (a fold's jump up or down), at the drive frequency there;
  jumps within 1 Hz of each other are one event (the first: a stretch of
  beats is where it begins).

Each peak and jump of the reference is matched with the nearest of the
default run (within 1 Hz), and the difference of their frequencies is
printed, with the largest over the scene and whether it is within 0.01 Hz.
The command also prints the integration time of both runs.

Usage::

    .venv/bin/python benchmarks/bench_sweep_accuracy.py [--scenes paper_case_a ...] [--rate 1]
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np

from mcdea_sim import scenes
from mcdea_sim.studies import experiments

SCENES = ("paper_case_a", "paper_case_b", "paper_case_c", "paper_case_d")
REFERENCE = {"integrator.method": "dop853", "integrator.rtol": 1e-12, "integrator.atol": 1e-14}
#: a jump: the amplitude over the 5 periods after a period's end this many
#: times that of the 5 before, or less than its inverse
JUMP_RATIO = 1.6
AROUND = 5
#: jumps closer than this to the previous one are one event (a stretch of
#: beats modulates the amplitude by more than the ratio every few periods):
#: the event's first jump is its frequency, Hz
CLUSTER_HZ = 1.0
#: the first this many Hz of a sweep are its start transient, not jumps
SETTLE_HZ = 1.0
#: the goal, Hz
GOAL_HZ = 0.01


def cycle_envelope(t, x, phase):
    """Half peak-to-peak of ``x`` over each drive period (the chirp's phase
    crossing multiples of 2 pi) and the time at each period's end."""
    turns = np.floor(phase / (2 * math.pi)).astype(np.int64)
    edges = np.flatnonzero(np.diff(turns)) + 1
    amp = np.array([0.5 * (np.ptp(x[a:b])) for a, b in itertools.pairwise(edges)])
    return t[edges[1:]], amp


def crossing(ends, amp, k: int) -> float:
    """The time at which the per-period amplitude crosses the geometric mean
    of its levels before and after the period ``k`` (linear between the
    periods' ends: finer than a period, so a shift of the jump shows)."""
    lo, hi = max(0, k - AROUND), min(len(amp), k + AROUND + 1)
    before, after = amp[lo:k + 1].mean(), amp[k + 1:hi].mean()
    mid = math.sqrt(max(before, 1e-300) * max(after, 1e-300))
    side = np.sign(amp[lo:hi] - mid)
    for i in range(1, len(side)):
        if side[i] != side[i - 1]:
            a, b = amp[lo + i - 1] - mid, amp[lo + i] - mid
            w = a / (a - b)
            return float(ends[lo + i - 1] + w * (ends[lo + i] - ends[lo + i - 1]))
    return float(ends[k])


def jumps(t, x, drive_hz, phase) -> list[float]:
    """Drive frequencies of the jumps of the amplitude (see the module docstring)."""
    ends, amp = cycle_envelope(t, x, phase)
    if len(amp) < 2 * AROUND + 2:
        return []
    kernel = np.ones(AROUND) / AROUND
    before = np.convolve(amp, kernel, mode="valid")[:-AROUND]   # periods i-5..i-1
    after = np.convolve(amp, kernel, mode="valid")[AROUND:]     # periods i..i+4
    ratio = np.log(np.maximum(after, 1e-300) / np.maximum(before, 1e-300))
    at = ends[AROUND - 1:AROUND - 1 + len(ratio)]
    strong = np.abs(ratio) > math.log(JUMP_RATIO)
    strong &= np.abs(np.interp(at, t, drive_hz) - drive_hz[0]) > SETTLE_HZ   # not the start
    out = []
    i = 0
    while i < len(ratio):   # one jump per run of strong ratios: its extreme
        if not strong[i]:
            i += 1
            continue
        j = i
        while j < len(ratio) and strong[j]:
            j += 1
        k = i + int(np.argmax(np.abs(ratio[i:j])))
        f = float(np.interp(crossing(ends, amp, k + AROUND - 1), t, drive_hz))
        if not out or abs(f - out[-1][1]) > CLUSTER_HZ:
            out.append((f, f))
        else:   # the same event (a beating stretch): its first jump, the last seen
            out[-1] = (out[-1][0], f)
        i = j
    return [first for first, _ in out]


def features(scene, f_from, f_to, rate):
    """(peaks Hz, jumps Hz, integration s) of one sweep of d_I."""
    sim, duration, chirp = experiments.sweep_setup(scene, f_from, f_to, rate)
    began = time.process_time()
    samples = experiments.run_with_progress(sim, duration)
    cpu = time.process_time() - began
    drive_hz = chirp.frequency(samples.t)
    peaks = [p.drive_hz for p in experiments.sweep_peaks(samples, chirp, rate)]
    d = samples.column("d_I")
    phase = chirp._phase(samples.t)
    return peaks, jumps(samples.t, d, drive_hz, phase), cpu


def compare(reference: list[float], default: list[float]) -> list[tuple[float, float | None]]:
    """Each reference frequency and the difference of the nearest default one
    (None: none within 1 Hz)."""
    out = []
    for f in reference:
        near = min(default, key=lambda g: abs(g - f)) if default else None
        out.append((f, None if near is None or abs(near - f) > 1.0 else near - f))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--rate", type=float, default=1.0)
    args = parser.parse_args()
    worst_all = 0.0
    for name in args.scenes:
        base = scenes.load(name)
        tight = scenes.with_overrides(base, REFERENCE)
        for f_from, f_to in ((0.0, 120.0), (120.0, 0.0)):
            direction = "forward" if f_to > f_from else "backward"
            ref_peaks, ref_jumps, ref_cpu = features(tight, f_from, f_to, args.rate)
            def_peaks, def_jumps, def_cpu = features(base, f_from, f_to, args.rate)
            rows = [("peak", f, d) for f, d in compare(ref_peaks, def_peaks)]
            rows += [("jump", f, d) for f, d in compare(ref_jumps, def_jumps)]
            diffs = [abs(d) for _, _, d in rows if d is not None]
            missed = sum(d is None for _, _, d in rows)
            extra = (len(def_peaks) - len(ref_peaks)) + (len(def_jumps) - len(ref_jumps))
            worst = max(diffs, default=0.0)
            worst_all = max(worst_all, worst if not missed else math.inf)
            detail = ", ".join(f"{kind} {f:.3f} Hz {'missed' if d is None else f'{d:+.1e}'}"
                               for kind, f, d in rows)
            print(f"{name} {direction} ({base.integrator.method} rtol {base.integrator.rtol:g}, "
                  f"{def_cpu:.2f} s CPU; reference {ref_cpu:.2f} s): {len(ref_peaks)} peaks, "
                  f"{len(ref_jumps)} jumps; largest difference {worst:.1e} Hz "
                  f"({'within' if worst <= GOAL_HZ and not missed else 'NOT within'} "
                  f"{GOAL_HZ:g} Hz){f'; {missed} missed' if missed else ''}"
                  f"{f'; {extra:+d} features in the default run' if extra else ''}: {detail}",
                  flush=True)
    print(f"every scene: largest difference {worst_all:.1e} Hz (goal {GOAL_HZ:g} Hz)")


if __name__ == "__main__":
    main()
