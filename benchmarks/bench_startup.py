#!/usr/bin/env python3
"""Start-up cost of the command line, against the floor of any numba program.

Each command runs as a whole process ``--runs`` times (median, min, max of
the wall time), interleaved so load on this shared machine hits all alike:

- ``python -c pass``: the interpreter alone;
- numba floor: import numpy and numba and call one ``cache=True`` function
  whose machine code is already cached (numba's first call loads its CPU
  target, which imports scipy.linalg: every numba program pays this);
- the case-(a) sweep ``mcdea-sim sweep paper_case_a --from 0 --to 120 --rate 1``
  with a warm kernel cache;
- ``mcdea-sim run paper_case_a --duration 1 --set device.gap=G`` with a new
  gap each run (no compile: parameters are data);
- the same with an empty cache directory (the first run on a machine: it
  compiles), timed once per round.

Usage: ``source scripts/env.sh; python benchmarks/bench_startup.py [--runs 5]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FLOOR = """
import numpy as np
from numba import njit
@njit(cache=True)
def f(x):
    return x.sum()
f(np.ones(3))
"""


def timed(cmd: list[str], env: dict) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    py = sys.executable
    cli = [py, "-m", "mcdea_sim.cli"]
    work = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    floor_file = work / "floor.py"
    floor_file.write_text(FLOOR)
    warm = dict(os.environ)
    warm.setdefault("MCDEA_SIM_KERNEL_CACHE", str(work / "cache"))
    sweep = [*cli, "sweep", "paper_case_a", "--from", "0", "--to", "120", "--rate", "1"]
    # warm everything once (compiles into the cache)
    timed([py, str(floor_file)], warm)
    timed(sweep, warm)
    timed([*cli, "run", "paper_case_a", "--duration", "1"], warm)
    results: dict[str, list[float]] = {k: [] for k in
                                       ("python -c pass", "numba floor", "sweep (warm)",
                                        "run, new gap (warm)", "run, new gap (cold cache)")}
    for i in range(args.runs):
        gap = f"{1.30e-3 + 1e-6 * (i + 1):.6g}"
        results["python -c pass"].append(timed([py, "-c", "pass"], warm))
        results["numba floor"].append(timed([py, str(floor_file)], warm))
        results["sweep (warm)"].append(timed(sweep, warm))
        results["run, new gap (warm)"].append(
            timed([*cli, "run", "paper_case_a", "--duration", "1", "--set", f"device.gap={gap}"], warm))
        cold = {**warm, "MCDEA_SIM_KERNEL_CACHE": str(work / f"cold{i}")}
        results["run, new gap (cold cache)"].append(
            timed([*cli, "run", "paper_case_a", "--duration", "1", "--set", f"device.gap={gap}"], cold))
    floor = statistics.median(results["numba floor"])
    print(f"start-up, {args.runs} runs each (s): median [min, max]; ratio to the numba floor")
    for name, times in results.items():
        med = statistics.median(times)
        print(f"  {name:28s} {med:6.2f} [{min(times):.2f}, {max(times):.2f}]  {med / floor:5.2f}x")
    print(f"  load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
