"""Benchmark of the digital twin offline (prints numbers; not a test).

Recordings made here with ``mcdea-sim run --record`` of the shipped paper
case (a) (``paper_case_a``: 1.74 kV + 1.74 kV cos(2 pi 63 t) on membrane I,
its calibrated device), 1 kHz, laser noise ``sensor.noise_std`` = 2 um (the
recording is noise-free; the twin adds the recorded scene's noise, seeded
per run), and ``mcdea-sim twin`` over them (the Python API, same code),
starting 10 % off (gap 10 % high, viscosity 10 % low):

- **accuracy**: gap and viscosity errors after 5 s, and whether the truth
  is within two standard deviations of the estimate;
- **a 15 % viscosity step** at 10 s: time to the first WARN, time until the
  estimate is within 5 % of the new value for good;
- **speed**: simulated seconds per wall second and per CPU second, for
  several update periods (a cost per update plus one per simulated second);
- **a 1 kHz command stream**: the device driven by case (a) sampled every
  millisecond and held (as ``mcdea_drive_node`` drives it in
  ``mode:=samples``), the twin given every command, exact (held from its
  time, as the device reports it) and then as a requested command (a knot
  of the piecewise-linear model), and both lasers' readings: speed, the
  estimates after 5 s and the coverage of their 2-std bands;
- **coverage**: over a set of 8 devices (gap 0.9-1.6 mm, viscosity
  200-900 Pa s, mass within 10 %, noise 0-5 um) under a waveform and a
  stream, the share of the updates whose 2-std band holds the truth;
- with ``--long``: ten minutes of an unchanged device (WARN episodes, the
  largest innovation ratio after the start).

Every measurement is made for each of ``--methods`` (the members'
integration method, the twin's ``method`` setting), the methods interleaved
run by run so that they share the machine's load; each line gives the load
average over its runs. Each number is the median (and the worst) of
``--runs`` runs (seeds 0, 1, ...). Usage::

    .venv/bin/python benchmarks/bench_twin.py [--runs 3] [--methods taylor dop853] [--long]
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

from mcdea_sim import cli, scenes
from mcdea_sim.changes import current_value
from mcdea_sim.sensor import SIGN
from mcdea_sim.signals import Piecewise
from mcdea_sim.studies.twin import Twin, TwinSettings
from mcdea_sim.studies.twin_offline import run

SCENE = "paper_case_a"
KEYS = ["device.gap", "effects.viscosity.eta"]
_truth = scenes.load(SCENE)
GAP, ETA = (current_value(k, _truth.device, _truth.effects) for k in KEYS)
START = {"device.gap": GAP * 1.1, "effects.viscosity.eta": ETA * 0.9}


def record(path: Path, duration: float, changes=None) -> Path:
    args = ["run", SCENE, "--duration", str(duration), "--record", str(path),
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


def load() -> float:
    return os.getloadavg()[0]


def interleaved(runs: int, methods, one):
    """``one(seed, method)`` for every seed and method, methods interleaved;
    per method the list of results and the load averages seen."""
    out = {m: [] for m in methods}
    loads = {m: [] for m in methods}
    for seed in range(runs):
        for method in methods:
            out[method].append(one(seed, method))
            loads[method].append(load())
    return out, {m: statistics.mean(v) for m, v in loads.items()}


def accuracy(path: Path, runs: int, methods, members: int = 32, period: float = 0.02) -> None:
    def one(seed, method):
        r = twin(path, seed, update_period=period, members=members, method=method)
        k = at(r, 5.0)
        err = r.mean[k] / r.truth[k] - 1.0
        covered = np.abs(r.mean[k] - r.truth[k]) <= 2 * r.std[k]
        return (err[0], err[1], bool(covered.all()), r.std[k][0] / GAP, r.std[k][1] / ETA)
    results, loads = interleaved(runs, methods, one)
    for method, rows in results.items():
        gap = [abs(x[0]) for x in rows]
        eta = [abs(x[1]) for x in rows]
        print(f"[{method}] accuracy after 5 s ({members} members, updates every "
              f"{period * 1e3:g} ms, start 10 % off, 2 um noise, {runs} runs, load "
              f"{loads[method]:.1f}): |gap error| median {100 * statistics.median(gap):.3f} %, "
              f"worst {100 * max(gap):.3f} % (goal 1 %); |viscosity error| median "
              f"{100 * statistics.median(eta):.3f} %, worst {100 * max(eta):.3f} % (goal 5 %); "
              f"truth within 2 std in {sum(x[2] for x in rows)} of {runs} runs; 1 std: gap "
              f"{100 * statistics.median(x[3] for x in rows):.3f} %, viscosity "
              f"{100 * statistics.median(x[4] for x in rows):.3f} %", flush=True)


def step(path: Path, runs: int, methods, at_s: float = 10.0, new: float = ETA * 1.15) -> None:
    def one(seed, method):
        r = twin(path, seed, update_period=0.02, method=method)
        after = r.t >= at_s
        first = np.flatnonzero(after & (r.level == 1))
        warn = r.t[first[0]] - at_s if len(first) else float("inf")
        # from when on the estimate stays within 5 % of the new value
        rows = np.flatnonzero(after)
        bad = np.flatnonzero(np.abs(r.mean[rows, 1] / new - 1.0) >= 0.05)
        if not len(bad):
            tracked = r.t[rows[0]] - at_s
        elif bad[-1] + 1 < len(rows):
            tracked = r.t[rows[bad[-1] + 1]] - at_s
        else:
            tracked = float("inf")
        return warn, tracked
    results, loads = interleaved(runs, methods, one)
    for method, rows in results.items():
        warn, tracked = [x[0] for x in rows], [x[1] for x in rows]
        print(f"[{method}] 15 % viscosity step ({ETA:g} -> {new:g} Pa s) at {at_s:g} s ({runs} "
              f"runs, load {loads[method]:.1f}): WARN after median {statistics.median(warn):.2f} "
              f"s, worst {max(warn):.2f} s (goal 2 s); within 5 % for good after median "
              f"{statistics.median(tracked):.2f} s, worst {max(tracked):.2f} s (goal 5 s)",
              flush=True)


def speed(path: Path, runs: int, methods, duration: float, members: int = 32) -> None:
    for period in (0.02, 0.05, 0.1):
        def one(seed, method, period=period):
            r = twin(path, seed, update_period=period, members=members, method=method)
            return duration / r.wall_s, duration / r.cpu_s
        results, loads = interleaved(runs, methods, one)
        for method, rows in results.items():
            wall, cpu = [x[0] for x in rows], [x[1] for x in rows]
            print(f"[{method}] speed, {members} members, updates every {period * 1e3:g} ms "
                  f"(load {loads[method]:.1f}): {statistics.median(wall):.1f}x real time (wall, "
                  f"median of {runs}; worst {min(wall):.1f}x), {statistics.median(cpu):.1f}x per "
                  "CPU second (goal 20x)", flush=True)


def streamed_device(duration: float, rate: float = 1000.0):
    """Case (a) driven by its drive sampled every ``1 / rate`` s and held:
    the commands ``(t, side, volts)`` and the noise-free readings per laser."""
    scene = scenes.load(SCENE, {"sensor.noise_std": 2e-6})
    sim = scene.simulator(1e-3)
    times = np.arange(0.0, duration, 1.0 / rate)
    volts = [scene.drive[side].at(times) for side in (0, 1)]
    for side in (0, 1):
        sim.set_signal(side, Piecewise(times=tuple(times), values=tuple(volts[side]), hold=True))
    samples = sim.advance(duration, exact=True)
    t = samples.data[:, 0]
    readings = [(t, scene.sensor.standoff + SIGN[side] * samples.data[:, 1 + side])
                for side in (0, 1)]
    commands = [(float(tk), side, float(volts[side][k])) for k, tk in enumerate(times)
                for side in (0, 1)]
    return scene, commands, readings


def stream(runs: int, methods, duration: float = 10.0, members: int = 32,
           period: float = 0.05, exact: bool = True) -> None:
    """The twin over the stream, its commands given as the device applied
    them (``exact``: held from their times) or as requested commands
    (piecewise linear); speed, error after 5 s and coverage (the share of
    the updates after 2 s whose band of 2 std holds the truth)."""
    scene, commands, readings = streamed_device(duration)
    start = scenes.with_overrides(scene, START)
    truth = np.array([GAP, ETA])

    def one(seed, method):
        rng = np.random.default_rng(seed + 1)
        noisy = [(t, r + rng.normal(0.0, 2e-6, size=r.shape)) for t, r in readings]
        tw = Twin(start, KEYS, TwinSettings(seed=seed, members=members, update_period=period,
                                            method=method))
        wall0, cpu0 = time.perf_counter(), time.process_time()
        c, k, est5 = 0, 0, None
        covered = []
        while tw.t + period <= duration + 1e-9:
            t_end = tw.t + period
            while c < len(commands) and commands[c][0] <= t_end:
                tw.add_command(*commands[c], exact=exact)
                c += 1
            for side, (t, r) in enumerate(noisy):
                lo, hi = np.searchsorted(t, [tw.t, t_end], side="right")
                tw.add_readings(t[lo:hi], side, r[lo:hi])
            u = tw.update(t_end)
            k += 1
            if est5 is None and u.t >= 5.0 - 1e-9:
                est5 = u.mean / truth - 1.0
            if u.t > 2.0:
                covered.append(np.abs(u.mean - truth) <= 2.0 * u.std)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        steps = tw.ensemble.lanes[0].integrator.steps / duration
        return duration / wall, duration / cpu, est5, steps, np.mean(covered, axis=0)
    results, loads = interleaved(runs, methods, one)
    for method, rows in results.items():
        err = np.array([np.abs(x[2]) for x in rows])
        cover = np.array([x[4] for x in rows])
        print(f"[{method}] 1 kHz command stream ({'exact' if exact else 'requested'} commands), "
              f"{members} members, updates every "
              f"{period * 1e3:g} ms (load {loads[method]:.1f}): "
              f"{statistics.median(x[0] for x in rows):.1f}x real time (wall), "
              f"{statistics.median(x[1] for x in rows):.1f}x per CPU second, "
              f"{statistics.median(x[3] for x in rows):.0f} steps per simulated second a member; "
              f"after 5 s |gap error| worst {100 * err[:, 0].max():.3f} %, |viscosity error| "
              f"worst {100 * err[:, 1].max():.3f} %; truth within 2 std after 2 s on "
              f"{100 * cover[:, 0].min():.0f} % (gap) and {100 * cover[:, 1].min():.0f} % "
              "(viscosity) of the updates (worst run)", flush=True)


def coverage(methods, duration: float = 10.0) -> None:
    """Whether the error bars are honest: over the device set of
    :mod:`mcdea_sim.studies.twin.coverage` (8 devices, a waveform and a
    stream each), the share of the settled updates whose 2-std band holds
    the truth, with the reported std and with the ensemble's spread alone."""
    from mcdea_sim.studies.twin.coverage import DEVICES, DRIVES, coverage_run
    for method in methods:
        worst = np.ones(2)
        for device in DEVICES:
            for drive in DRIVES:
                r = coverage_run(device, drive, duration,
                                 settings=TwinSettings(method=method))
                c, spread = r.coverage(), r.coverage(r.spread)
                worst = np.minimum(worst, c)
                print(f"[{method}] {device.describe()}, {drive}: truth within 2 std on "
                      f"{100 * c[0]:.0f} % (gap) and {100 * c[1]:.0f} % (viscosity) of the "
                      f"updates after {r.settle:g} s (spread alone: {100 * spread[0]:.0f} %, "
                      f"{100 * spread[1]:.0f} %); final error {100 * r.final_error[0]:+.3f} %, "
                      f"{100 * r.final_error[1]:+.3f} %; OK on {100 * r.ok_share:.0f} %",
                      flush=True)
        print(f"[{method}] coverage over the set: worst {100 * worst[0]:.0f} % (gap), "
              f"{100 * worst[1]:.0f} % (viscosity) (goal: 90 %)", flush=True)


def long_run(path: Path, method: str) -> None:
    r = twin(path, 0, update_period=0.02, method=method)
    warns = sum(1 for _, level, _ in r.transitions if level >= 1)
    late = r.t > 2.0
    print(f"[{method}] 10 minutes unchanged (load {load():.1f}): {warns} WARN episodes (goal 0), "
          f"largest innovation ratio {r.ratio[late].max():.3f} (WARN above 1 for "
          f"{r.settings.warn_after:g} s), final gap error {100 * (r.mean[-1, 0] / GAP - 1):+.3f} "
          f"%, viscosity {100 * (r.mean[-1, 1] / ETA - 1):+.3f} %; "
          f"{r.duration_s / r.wall_s:.1f}x real time", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--methods", nargs="+", default=["taylor", "dop853"],
                        help="the members' integration methods to compare (the twin's method "
                             "setting: auto, taylor, dop853, scene)")
    parser.add_argument("--only", nargs="+",
                        default=["accuracy", "step", "speed", "stream", "coverage"],
                        choices=("accuracy", "step", "speed", "stream", "coverage"))
    parser.add_argument("--long", action="store_true", help="also ten minutes unchanged")
    args = parser.parse_args()
    print(f"load average {load():.1f} on {os.cpu_count()} cores; truth {SCENE}: gap "
          f"{GAP * 1e3:g} mm, viscosity {ETA:g} Pa s; start gap {START['device.gap'] * 1e3:g} mm, "
          f"viscosity {START['effects.viscosity.eta']:g} Pa s", flush=True)
    methods = args.methods
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        began = time.perf_counter()
        plain = record(tmp / "plain.mcap", 10.0)
        stepped = record(tmp / "step.mcap", 20.0,
                         [{"at": 10.0, "set": {"effects.viscosity.eta": ETA * 1.15}}])
        print(f"recordings made in {time.perf_counter() - began:.1f} s", flush=True)
        for method in methods:   # compile and warm each method's kernels first
            twin(plain, 0, update_period=0.1, members=4, method=method)
        if "accuracy" in args.only:
            accuracy(plain, args.runs, methods)
            accuracy(plain, args.runs, methods, members=16, period=0.1)
        if "step" in args.only:
            step(stepped, args.runs, methods)
        if "speed" in args.only:
            speed(plain, args.runs, methods, 10.0)
            speed(plain, args.runs, methods, 10.0, members=16)
        if "stream" in args.only:
            for exact in (True, False):
                stream(args.runs, methods, exact=exact)
        if "coverage" in args.only:
            coverage(methods)
        if args.long:
            long = record(tmp / "long.mcap", 600.0)
            for method in methods:
                long_run(long, method)


if __name__ == "__main__":
    main()
