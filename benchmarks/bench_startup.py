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
  compiles), timed once per round;
- each command of ``COMMANDS`` (``--help``, ``scenes``, an argument error,
  ``equilibrium paper_case_a``, the case-(a) sweep), warm (the cache filled
  by an earlier run) and cold (an empty cache directory of its own each
  round: a command that compiles nothing costs the same both ways).

``--only commands`` times the commands alone.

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


#: the commands timed cold and warm: label -> arguments of ``mcdea-sim``
COMMANDS = {
    "--help": ["--help"],
    "scenes": ["scenes"],
    "argument error": ["run", "paper_case_a", "--duration", "x"],
    "equilibrium paper_case_a": ["equilibrium", "paper_case_a"],
    "sweep paper_case_a": ["sweep", "paper_case_a", "--from", "0", "--to", "120", "--rate", "1"],
}


def timed_any(cmd: list[str], env: dict) -> float:
    """Wall time of ``cmd``, whatever its exit code (an argument error is 2)."""
    start = time.perf_counter()
    subprocess.run(cmd, check=False, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def commands(cli: list[str], work: Path, warm: dict, runs: int) -> dict[str, list[float]]:
    """Each command of COMMANDS warm and cold, ``runs`` rounds interleaved."""
    for argv in COMMANDS.values():
        timed_any([*cli, *argv], warm)          # fills the warm cache
    results: dict[str, list[float]] = {}
    for i in range(runs):
        for label, argv in COMMANDS.items():
            results.setdefault(f"{label} (warm)", []).append(timed_any([*cli, *argv], warm))
            cold = {**warm, "MCDEA_SIM_KERNEL_CACHE": str(work / f"cold_{label.split()[0]}{i}")}
            results.setdefault(f"{label} (cold)", []).append(timed_any([*cli, *argv], cold))
    return results


def report(title: str, results: dict[str, list[float]], floor: float | None) -> None:
    print(title)
    for name, times in results.items():
        med = statistics.median(times)
        ratio = f"  {med / floor:5.2f}x" if floor else ""
        print(f"  {name:34s} {med:6.2f} [{min(times):.2f}, {max(times):.2f}]{ratio}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--only", choices=("commands",), help="time the commands alone")
    args = parser.parse_args()
    py = sys.executable
    cli = [py, "-m", "mcdea_sim.cli"]
    work = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    floor_file = work / "floor.py"
    floor_file.write_text(FLOOR)
    warm = dict(os.environ)
    warm.setdefault("MCDEA_SIM_KERNEL_CACHE", str(work / "cache"))
    sweep = [*cli, "sweep", "paper_case_a", "--from", "0", "--to", "120", "--rate", "1"]
    if args.only == "commands":
        report(f"start-up of each command, {args.runs} runs each (s): median [min, max]",
               commands(cli, work, warm, args.runs), None)
        print(f"  load average {os.getloadavg()[0]:.2f}")
        return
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
    results |= commands(cli, work, warm, args.runs)
    report(f"start-up, {args.runs} runs each (s): median [min, max]; ratio to the numba floor",
           results, floor)
    print(f"  load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
