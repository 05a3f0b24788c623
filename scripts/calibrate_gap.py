#!/usr/bin/env python3
"""Calibrate the flat-state magnet centre distance g (not published).

Runs the paper's case-(a) forward sweep (0 -> 120 Hz at 1 Hz/s, 1.74 kV DC +
1.74 kV AC on membrane I) for a range of g, finds the four resonance peaks
and picks the g that minimises the largest relative error against the paper's
modelled peaks (31, 41.8, 62.3, 87 Hz): a coarse scan, then a golden-section
refinement. The criterion is the largest relative error of the four peaks
(minimax), the quantity the acceptance test checks; the RMS relative error is
printed beside it. Prints the table and the result. See docs/calibration.md.

Usage: .venv/bin/python scripts/calibrate_gap.py [--coarse N] [--json]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from mcdea_sim import experiments, scenes

PAPER_MODEL_PEAKS_HZ = (31.0, 41.8, 62.3, 87.0)
KINDS = (("super", "in-phase"), ("super", "antiphase"), ("primary", "in-phase"),
         ("primary", "antiphase"))


def peaks_for_gap(gap: float) -> list[float] | None:
    scene = scenes.load("paper_case_a", {"device.gap": gap})
    result = experiments.sweep(scene, 0.0, 120.0, 1.0)
    found = []
    for harmonic, mode in KINDS:
        match = [p for p in result.peaks if p.harmonic == harmonic and p.mode == mode]
        if not match:
            return None
        found.append(max(match, key=lambda p: p.amplitude_m).drive_hz)
    return found


def relative_errors(peaks: list[float]) -> list[float]:
    return [(p - ref) / ref for p, ref in zip(peaks, PAPER_MODEL_PEAKS_HZ)]


def cost(peaks: list[float] | None) -> float:
    """Largest relative peak error (inf when a peak is missing)."""
    if peaks is None:
        return math.inf
    return float(np.max(np.abs(relative_errors(peaks))))


def rms(peaks: list[float] | None) -> float:
    if peaks is None:
        return math.inf
    return float(np.sqrt(np.mean(np.square(relative_errors(peaks)))))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coarse", type=int, default=6, help="points of the coarse scan")
    parser.add_argument("--low", type=float, default=0.8e-3, help="smallest g, m")
    parser.add_argument("--high", type=float, default=1.8e-3, help="largest g, m")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []

    def evaluate(gap):
        peaks = peaks_for_gap(gap)
        rows.append({"gap_m": gap, "peaks_hz": peaks, "max_rel_error": cost(peaks),
                     "rms_rel_error": rms(peaks)})
        if not args.json:
            text = "missing peaks" if peaks is None else "  ".join(f"{p:6.2f}" for p in peaks)
            print(f"g = {gap * 1e3:.4f} mm: {text}  max rel. error {cost(peaks):.4f}  "
                  f"rms {rms(peaks):.4f}", flush=True)
        return cost(peaks)

    grid = np.linspace(args.low, args.high, args.coarse)
    costs = [evaluate(g) for g in grid]
    i = int(np.argmin(costs))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    ratio = (math.sqrt(5) - 1) / 2
    a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    fa, fb = evaluate(a), evaluate(b)
    for _ in range(6):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - ratio * (hi - lo)
            fa = evaluate(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + ratio * (hi - lo)
            fb = evaluate(b)
    best = min(rows, key=lambda r: r["max_rel_error"])
    if args.json:
        print(json.dumps({"best": best, "rows": rows}, indent=2))
    else:
        print(f"best g = {best['gap_m'] * 1e3:.4f} mm, peaks {best['peaks_hz']}, "
              f"largest relative error {best['max_rel_error']:.4f}, rms {best['rms_rel_error']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
