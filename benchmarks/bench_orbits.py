"""Periodic-orbit benchmark: a 200-point continuation of peak 4 of case (a)
with Floquet multipliers at every point (goal: under 1 s).

Measured in one run, medians of ``--runs``:

1. ``orbits.compute`` on paper_case_a from 70 Hz upwards, 200 points
   (fixed steps of 0.04 of the 70-100 Hz range, scaled; through both
   folds of peak 4 to about 100 Hz), each with its multipliers, the folds
   located; the kernel is compiled before timing (one warm-up run).
2. Baseline, the same process: what brute force gives for the same 200
   frequencies: a 4 s fixed-frequency run of the scene's own integrator
   at each (the settle time the continuation uses once, at its start),
   stable orbits only, no multipliers, nothing between the folds.

Run: ``.venv/bin/python benchmarks/bench_orbits.py [--runs 3]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

from mcdea_sim.studies import orbits

POINTS = 200
SETTLE_S = 4.0
#: the range and the fixed step (scaled: 1 is the range) that take 200 points
#: through peak 4 and both its folds
RANGE_HZ = (70.0, 100.0)
STEP = 0.037


def continuation(space) -> tuple[float, orbits.BifurcationDiagram, int]:
    options = orbits.ContinuationOptions(ds=STEP, ds_max=STEP, max_points=POINTS, switch=False)
    before = orbits.TRAJECTORIES[0]
    t0 = time.perf_counter()
    result = orbits.compute(space, "drive.freq", *RANGE_HZ, options)
    return time.perf_counter() - t0, result, orbits.TRAJECTORIES[0] - before


def brute_force(space, freqs) -> float:
    t0 = time.perf_counter()
    for f in freqs:
        scene = space.scene_at({"drive.freq": f})
        sim = scene.simulator(sample_period=0.0)
        sim.advance(SETTLE_S, exact=True)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    space = orbits.ParameterSpace("paper_case_a")
    continuation(space)                      # compile and warm up
    times, brute = [], []
    for _ in range(args.runs):
        wall, result, trajectories = continuation(space)
        times.append(wall)
        freqs = [p.param for p in result.branches[0].points]
        brute.append(brute_force(space, freqs))
    branch = result.branches[0]
    folds = [f"{b.param:.4f}" for b in result.bifurcations if b.kind == "fold"]
    median, base = statistics.median(times), statistics.median(brute)
    print(f"continuation of peak 4, paper_case_a: {len(branch.points)} points "
          f"({branch.points[0].param:.2f} .. {branch.points[-1].param:.2f} Hz, folds at "
          f"{', '.join(folds)} Hz), multipliers at every point")
    print(f"  wall: median {median:.3f} s of {args.runs} runs "
          f"({', '.join(f'{t:.3f}' for t in times)}); goal < 1 s")
    print(f"  per point: {1e3 * median / len(branch.points):.2f} ms, "
          f"{trajectories / len(branch.points):.0f} one-period trajectories "
          f"({1e6 * median / trajectories:.1f} us each)")
    print(f"  baseline, {len(branch.points)} brute-force runs of {SETTLE_S:g} s: median {base:.3f} s "
          f"(runs {', '.join(f'{t:.3f}' for t in brute)}); continuation / baseline = {median / base:.2f}")


if __name__ == "__main__":
    main()
