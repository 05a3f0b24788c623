"""Benchmark of the digital twin offline (prints numbers; not a test).

Recordings made here with ``mcdea-sim run --record`` of paper case (a)
(1.74 kV + 1.74 kV cos(2 pi 63 t) on membrane I), 1 kHz, laser noise
``sensor.noise_std`` = 2 um (the recording is noise-free; the twin adds
the recorded scene's noise, seeded per run), and ``mcdea-sim twin`` over
them (the Python API, same code) with 32 members, starting 10 % off
(gap 1.485 mm, viscosity 495 Pa s; the truth 1.35 mm, 550 Pa s):

- **accuracy**: gap and viscosity errors after 5 s, and whether the truth
  is within two standard deviations of the estimate;
- **a 15 % viscosity step** (550 -> 632.5 Pa s at 10 s): time to the first
  WARN, time until the estimate is within 5 % of the new value for good;
- **speed**: simulated seconds per wall second and per CPU second, for
  several update periods (a cost per update plus one per simulated second);
- with ``--long``: ten minutes of an unchanged device (WARN episodes, the
  largest innovation ratio after the start).

Each number is the median (and the worst) of ``--runs`` runs (seeds 0, 1,
...). Usage::

    .venv/bin/python benchmarks/bench_twin.py [--runs 3] [--long]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mcdea_sim import cli
from mcdea_sim.twin import TwinSettings
from mcdea_sim.twin_offline import run

GAP, ETA = 1.35e-3, 550.0
START = {"device.gap": GAP * 1.1, "effects.viscosity.eta": ETA * 0.9}
KEYS = ["device.gap", "effects.viscosity.eta"]


def record(path: Path, duration: float, changes=None) -> Path:
    args = ["run", "paper_case_a", "--duration", str(duration), "--record", str(path),
            "--set", "sensor.noise_std=2e-6"]
    if changes:
        args += ["--set", f"changes={json.dumps(changes)}"]
    with open(os.devnull, "w") as devnull:
        stdout, sys.stdout = sys.stdout, devnull
        try:
            assert cli.main(args) == 0
        finally:
            sys.stdout = stdout
    return path


def twin(path: Path, seed: int, **settings):
    return run(path, KEYS, TwinSettings(seed=seed, **settings), overrides=dict(START))


def at(result, t: float) -> int:
    return int(np.searchsorted(result.t, t - 1e-9))


def accuracy(path: Path, runs: int, members: int = 32, period: float = 0.02) -> None:
    rows = []
    for seed in range(runs):
        r = twin(path, seed, update_period=period, members=members)
        k = at(r, 5.0)
        err = r.mean[k] / r.truth[k] - 1.0
        covered = np.abs(r.mean[k] - r.truth[k]) <= 2 * r.std[k]
        rows.append((err[0], err[1], bool(covered.all()), r.std[k][0] / GAP, r.std[k][1] / ETA))
    gap = [abs(x[0]) for x in rows]
    eta = [abs(x[1]) for x in rows]
    print(f"accuracy after 5 s ({members} members, updates every {period * 1e3:g} ms, start 10 % "
          f"off, 2 um noise, {runs} runs): |gap error| median "
          f"{100 * statistics.median(gap):.3f} %, worst {100 * max(gap):.3f} % (goal 1 %); "
          f"|viscosity error| median {100 * statistics.median(eta):.3f} %, worst "
          f"{100 * max(eta):.3f} % (goal 5 %); truth within 2 std in {sum(x[2] for x in rows)} "
          f"of {runs} runs; 1 std: gap {100 * statistics.median(x[3] for x in rows):.3f} %, "
          f"viscosity {100 * statistics.median(x[4] for x in rows):.3f} %")


def step(path: Path, runs: int, at_s: float = 10.0, new: float = ETA * 1.15) -> None:
    warn, tracked = [], []
    for seed in range(runs):
        r = twin(path, seed, update_period=0.02)
        after = r.t >= at_s
        first = np.flatnonzero(after & (r.level == 1))
        warn.append(r.t[first[0]] - at_s if len(first) else float("inf"))
        # from when on the estimate stays within 5 % of the new value
        rows = np.flatnonzero(after)
        bad = np.flatnonzero(np.abs(r.mean[rows, 1] / new - 1.0) >= 0.05)
        if not len(bad):
            tracked.append(r.t[rows[0]] - at_s)
        elif bad[-1] + 1 < len(rows):
            tracked.append(r.t[rows[bad[-1] + 1]] - at_s)
        else:
            tracked.append(float("inf"))
    print(f"15 % viscosity step at {at_s:g} s ({runs} runs): WARN after median "
          f"{statistics.median(warn):.2f} s, worst {max(warn):.2f} s (goal 2 s); within 5 % "
          f"for good after median {statistics.median(tracked):.2f} s, worst {max(tracked):.2f} s "
          "(goal 5 s)")


def speed(path: Path, runs: int, duration: float, members: int = 32) -> None:
    for period in (0.02, 0.05, 0.1):
        wall, cpu = [], []
        for seed in range(runs):
            r = twin(path, seed, update_period=period, members=members)
            wall.append(duration / r.wall_s)
            cpu.append(duration / r.cpu_s)
        print(f"speed, {members} members, updates every {period * 1e3:g} ms: "
              f"{statistics.median(wall):.1f}x real time (wall, median of {runs}; worst "
              f"{min(wall):.1f}x), {statistics.median(cpu):.1f}x per CPU second (goal 20x)")


def long_run(path: Path) -> None:
    r = twin(path, 0, update_period=0.02)
    warns = sum(1 for _, level, _ in r.transitions if level >= 1)
    late = r.t > 2.0
    print(f"10 minutes unchanged: {warns} WARN episodes (goal 0), largest innovation ratio "
          f"{r.ratio[late].max():.3f} (WARN above 1 for {r.settings.warn_after:g} s), final gap "
          f"error {100 * (r.mean[-1, 0] / GAP - 1):+.3f} %, viscosity "
          f"{100 * (r.mean[-1, 1] / ETA - 1):+.3f} %; {r.duration_s / r.wall_s:.1f}x real time")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--long", action="store_true", help="also ten minutes unchanged")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        began = time.perf_counter()
        plain = record(tmp / "plain.mcap", 10.0)
        stepped = record(tmp / "step.mcap", 20.0,
                         [{"at": 10.0, "set": {"effects.viscosity.eta": ETA * 1.15}}])
        print(f"recordings made in {time.perf_counter() - began:.1f} s")
        accuracy(plain, args.runs)
        accuracy(plain, args.runs, members=16, period=0.1)
        step(stepped, args.runs)
        speed(plain, args.runs, 10.0)
        speed(plain, args.runs, 10.0, members=16)
        if args.long:
            long_run(record(tmp / "long.mcap", 600.0))


if __name__ == "__main__":
    main()
