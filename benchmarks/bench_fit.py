#!/usr/bin/env python3
"""What one evaluation of ``mcdea-sim fit`` costs: the lanes of an ensemble
advanced command by command (``Ensemble.advance(t, exact=True)``, then each
lane's ``set_command``: what :func:`mcdea_sim.studies.fit.simulate_lanes` does)
against the same lanes run one by one (``Simulator.set_command(...,
at_time=t)``, as replay does), measured in the same run, interleaved.

Cases: 5 step commands over 1 s (tests/fit_data.py) and a command stream
(a 63 Hz sine of 1.74 kV around 1.74 kV sent at 1 kHz, 1000 commands over
1 s: a controller's rate), each with 1 + 2 lanes (a two-parameter fit) and
1 + 4 lanes. Prints medians of ``--runs`` runs and the ratio.

Usage: ``source scripts/env.sh; python benchmarks/bench_fit.py [--runs 5]``
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fit_data as fd

from mcdea_sim import scenes
from mcdea_sim.studies import fit


def stream_commands(rate: float = 1000.0, duration: float = 1.0):
    times = np.arange(1, int(rate * duration)) / rate
    return [(float(t), 0, 1740.0 + 1740.0 * math.sin(2 * math.pi * 63.0 * t)) for t in times]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    base = fd.commanded_scene()
    period, duration = 1e-3, 1.0
    print(f"{'case':22s} {'lanes':>5s} {'ensemble s':>11s} {'1 thread s':>11s} "
          f"{'one by one s':>13s} {'ratio':>6s} {'ratio 1 thread':>6s}")
    for name, commands in (("5 steps", sorted(fd.STEP_COMMANDS)),
                           ("1 kHz command stream", stream_commands())):
        for n_lanes in (3, 5):
            lanes = [scenes.with_overrides(base, {"device.gap": 1.35e-3 * (1 + 1e-5 * k)})
                     for k in range(n_lanes)]
            data = fit.Measurements(Path("bench"), base, period, 0.0, "rest",
                                    [(np.array([duration]), np.zeros(1))] * 2, commands,
                                    "foreign", "", {}, {})
            fit.simulate_lanes(data, lanes, together=True)     # compile and load once
            together, single, alone = [], [], []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                a = fit.simulate_lanes(data, lanes, together=True)
                together.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                fit.simulate_lanes(data, lanes, together=True, threads=1)
                single.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                b = fit.simulate_lanes(data, lanes, together=False)
                alone.append(time.perf_counter() - t0)
            n = len(b[0]) - 2
            assert all(np.array_equal(x.data[:n], y.data[:n]) for x, y in zip(a, b)), "lanes differ"
            mt, ms, ma = (statistics.median(x) for x in (together, single, alone))
            print(f"{name:22s} {n_lanes:5d} {mt:11.4f} {ms:11.4f} {ma:13.4f} {ma / mt:6.2f} "
                  f"{ma / ms:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
