"""Benchmark of the device node over real DDS (prints numbers; not a test).

Runs ``mcdea_sim_node`` as a separate process and measures from this
process (another DDS participant):

- realtime, two lasers at 1 kHz: delivered fraction of the readings (unique
  stamps received / samples due over the window, per laser), late-tick
  fraction (from the node's /diagnostics counters over the window) and
  command-to-reading latency (wall time from publishing a 0 <-> 3 kV step to
  receiving the first reading that moved);
- free run as fast as possible at 1 kHz output: real-time factor from
  /clock over wall time, with and without a subscriber on the lasers, and
  as baseline the core alone (``Simulator.advance`` in this process, same
  scene and step, no ROS) measured in the same run.

Each number is the median of ``--runs`` runs. Usage::

    source scripts/env.sh
    .venv/bin/python benchmarks/bench_node.py [--runs 3] [--duration 10]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import numpy as np
from node_session import Session
from std_msgs.msg import Float64

MS = 1_000_000
STEP_VOLTS = 3000.0
SETTLE = 1.2        # s between steps (the step response decays in about 0.5 s)


#: the baseline of late ticks: a bare 1 kHz time.sleep loop in its own
#: process, with the node's definition (woke more than one period late)
SLEEP_LOOP = """
import sys, time
period, n, late = 1e-3, int(float(sys.argv[1]) * 1000), 0
wake = time.monotonic()
for _ in range(n):
    wake += period
    delay = wake - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    if time.monotonic() - wake > period:
        late += 1
    if time.monotonic() - wake > 2 * period:
        wake = time.monotonic()
print(late / n)
"""


def sleep_loop_baseline(duration: float) -> float:
    out = subprocess.run([sys.executable, "-c", SLEEP_LOOP, str(duration)], capture_output=True,
                         text=True, check=True)
    return float(out.stdout)


def realtime_run(duration: float) -> dict:
    s = Session({"clock_mode": "realtime", "command_timeout": 0.0, "diagnostics_period": 0.5})
    try:
        s.spin_until(lambda: s.readings[0] and s.readings[1] and s.diag, 120.0)
        s.spin_for(1.0)
        diag0 = dict(s.diag)
        start = [len(r) for r in s.readings]
        latencies = []
        volts = 0.0
        t_end = time.monotonic() + duration
        while time.monotonic() < t_end:
            s.spin_for(SETTLE)
            before = s.readings[0][-1][1]
            n0 = len(s.readings[0])
            volts = STEP_VOLTS - volts
            sent = time.monotonic()
            s.cmd.publish(Float64(data=volts))

            def moved(n0=n0, before=before):
                return any(abs(r[1] - before) > 5e-8 for r in s.readings[0][n0:])
            s.spin_until(moved, 5.0)
            first = next(r for r in s.readings[0][n0:] if abs(r[1] - before) > 5e-8)
            latencies.append(first[2] - sent)
        s.spin_for(0.6)
        diag1 = dict(s.diag)
        delivered = []
        for side in (0, 1):
            stamps = np.unique([r[0] for r in s.readings[side][start[side]:]])
            due = (stamps[-1] - stamps[0]) // MS + 1
            delivered.append(len(stamps) / due)
        ticks = int(diag1["ticks"]) - int(diag0["ticks"])
        late = int(diag1["late_ticks"]) - int(diag0["late_ticks"])
        return {"delivered": min(delivered), "late_fraction": late / ticks,
                "latency_median_ms": 1e3 * statistics.median(latencies),
                "latency_max_ms": 1e3 * max(latencies), "slips": int(diag1["slips"]),
                "ticks": ticks}
    finally:
        s.close()


def free_run(duration: float, subscribe: bool) -> float:
    s = Session({"clock_mode": "free_run"}, subscribe_lasers=subscribe)
    try:
        s.spin_until(lambda: len(s.clock) > 10, 120.0)
        s.spin_for(0.5)
        c0, w0 = s.clock[-1]
        s.spin_for(duration)
        c1, w1 = s.clock[-1]
        return (c1 - c0) * 1e-9 / (w1 - w0)
    finally:
        s.close()


def core_baseline(duration: float) -> float:
    """Real-time factor of the core alone: the node's default scene, 1 kHz samples."""
    from mcdea_sim import scenes
    scene = scenes.load("paper_case_a", overrides={"drive.I": {"kind": "constant", "value": 0.0}})
    sim = scene.simulator(sample_period=1e-3)
    sim.advance(0.01)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < duration:
        sim.advance(sim.t + 0.01)
    return sim.t / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="s per realtime run")
    args = parser.parse_args()
    rt, sleep_late = [], []
    for _ in range(args.runs):
        sleep_late.append(sleep_loop_baseline(5.0))
        rt.append(realtime_run(args.duration))
    fr_sub, fr, base = [], [], []
    for _ in range(args.runs):    # interleaved: the machine's load changes by the minute
        base.append(core_baseline(2.0))
        fr.append(free_run(4.0, False))
        fr_sub.append(free_run(4.0, True))

    def med(key):
        return statistics.median(r[key] for r in rt)

    def each(key):
        return ", ".join(f"{r[key]:.5f}" for r in rt)
    print(f"runs: {args.runs}, realtime window {args.duration:g} s each; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print("realtime, 2 lasers at 1 kHz, subscriber in another process:")
    print(f"  delivered fraction      {med('delivered'):.5f}   (loss {100 * (1 - med('delivered')):.3f} %; "
          f"runs: {each('delivered')})")
    print(f"  late-tick fraction      {med('late_fraction'):.5f}   (runs: "
          f"{each('late_fraction')}; slips: {[r['slips'] for r in rt]})")
    print(f"  baseline: bare 1 kHz sleep loop, late fraction {statistics.median(sleep_late):.5f} "
          f"(runs: {', '.join(f'{x:.5f}' for x in sleep_late)})")
    print(f"  command->reading        median {med('latency_median_ms'):.2f} ms, worst "
          f"{max(r['latency_max_ms'] for r in rt):.2f} ms (0 <-> {STEP_VOLTS:g} V steps)")
    print("free run, 1 kHz output:")
    print(f"  real-time factor        {statistics.median(fr):.1f}x without subscribers, "
          f"{statistics.median(fr_sub):.1f}x with a subscriber on both lasers")
    print(f"  baseline: core alone    {statistics.median(base):.1f}x (node/core = "
          f"{statistics.median(fr) / statistics.median(base):.3f})")


if __name__ == "__main__":
    main()
