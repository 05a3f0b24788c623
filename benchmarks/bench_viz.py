"""Live Rerun logging benchmark: does it make the device node late?

Runs ``mcdea_sim_node`` (realtime clock, paper_case_a with its own drive,
readings at 1 kHz, internal samples at 10 kHz) as a separate process in
three configurations, interleaved run by run:

- ``baseline``: no live view;
- ``rrd``: ``rerun_path`` (the live sink writes a .rrd);
- ``serve``: ``rerun_url:=serve:PORT`` (the live sink hosts a gRPC server
  on 127.0.0.1; no viewer connected, so everything is buffered in memory).

From ``/diagnostics`` over a window of ``--duration`` s after start-up it
takes the late-tick fraction (the node's own counter), slips, the largest
backlog and the sink's counters (rows logged, dropped, busy time of its
thread). Prints the median over ``--runs`` runs and the ratio of late
ticks against the baseline measured in the same run.

``--loop`` measures instead the Simulator in a paced real-time loop in this
process (1 kHz ticks, 10 kHz samples), with and without the sink.

    source scripts/env.sh
    .venv/bin/python benchmarks/bench_viz.py [--runs 3] [--duration 10] [--loop]
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

NODE_PARAMS = {"clock_mode": "realtime", "scene": "paper_case_a", "use_scene_drive": "true",
               "sensor_rate": "1000.0", "internal_rate": "10000.0", "command_timeout": "0.0",
               "diagnostics_period": "0.5"}
START_TIMEOUT = 180.0


def node_run(extra: dict, duration: float) -> dict:
    from node_session import Session
    session = Session({**NODE_PARAMS, **extra}, subscribe_lasers=False)
    try:
        end = time.monotonic() + START_TIMEOUT
        while not session.diag.get("ticks") or int(session.diag["ticks"]) < 100:
            if time.monotonic() > end or session.proc.poll() is not None:
                raise RuntimeError(f"node did not start ({extra})")
            session.spin_for(0.05)
        session.spin_for(1.0)
        d0 = dict(session.diag)
        session.spin_for(duration)
        d1 = dict(session.diag)
    finally:
        session.close(timeout_s=30.0)   # the live sink flushes its recording first
    ticks = int(d1["ticks"]) - int(d0["ticks"])
    out = {"late_fraction": (int(d1["late_ticks"]) - int(d0["late_ticks"])) / max(ticks, 1),
           "slips": int(d1["slips"]) - int(d0["slips"]), "max_backlog_ms": float(d1["max_backlog_ms"]),
           "ticks": ticks}
    if "rerun_rows_logged" in d1:
        out["rows_logged_per_s"] = (int(d1["rerun_rows_logged"]) - int(d0["rerun_rows_logged"])) / duration
        out["dropped_rows"] = int(d1["rerun_dropped_rows"]) - int(d0["rerun_dropped_rows"])
        out["sink_busy_fraction"] = (float(d1["rerun_busy_s"]) - float(d0["rerun_busy_s"])) / duration
    return out


def loop_run(with_sink: bool, duration: float, tmp: Path, k: int) -> dict:
    """The core paced to the wall clock: 1 kHz ticks, 10 kHz samples; a tick
    is late when it runs more than one period after its scheduled time."""
    from mcdea_sim import scenes
    from mcdea_sim.viz.live import RerunLiveSink
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1e-4)
    sim.advance(0.002)
    sink = RerunLiveSink(tmp / f"loop{k}.rrd") if with_sink else None
    if sink is not None:
        sink.wait_ready()
        time.sleep(1.0)     # the worker's start-up (imports) is not part of the steady state
    period, late, ticks = 1e-3, 0, 0
    wall0 = time.monotonic()
    sim0 = sim.t
    wake = wall0
    while time.monotonic() - wall0 < duration:
        wake += period
        delay = wake - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        ticks += 1
        if time.monotonic() - wake > period:
            late += 1
        samples = sim.advance(sim0 + time.monotonic() - wall0)
        if sink is not None:
            sink(samples)
    out = {"late_fraction": late / ticks, "ticks": ticks}
    if sink is not None:
        sink.close()
        stats = sink.stats()
        out.update(dropped_rows=stats["dropped_rows"], sink_busy_fraction=stats["busy_s"] / duration,
                   rows_logged_per_s=stats["rows_logged"] / duration)
    return out


def summarise(results: dict[str, list[dict]]) -> None:
    base = statistics.median(r["late_fraction"] for r in results["baseline"])
    print(f"{'configuration':<10} {'late ticks':>11} {'vs baseline':>12} {'slips':>6} {'backlog ms':>11} "
          f"{'rows/s logged':>14} {'dropped':>8} {'sink busy':>10}")
    for name, runs in results.items():
        def med(key, runs=runs):
            values = [r[key] for r in runs if key in r]
            return statistics.median(values) if values else float("nan")
        late = med("late_fraction")
        ratio = late / base if base > 0 else float("nan")
        print(f"{name:<10} {100 * late:10.3f}% {ratio:11.2f}x {med('slips'):6.0f} {med('max_backlog_ms'):11.2f} "
              f"{med('rows_logged_per_s'):14.0f} {med('dropped_rows'):8.0f} {100 * med('sink_busy_fraction'):9.1f}%")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="measured window per run, s")
    parser.add_argument("--loop", action="store_true", help="in-process paced Simulator loop, no node")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if args.loop:
            results = {"baseline": [], "rrd": []}
            for k in range(args.runs):
                for name, rows in results.items():
                    rows.append(loop_run(name == "rrd", args.duration, tmp, k))
                    print(f"run {k + 1} {name}: {rows[-1]}", flush=True)
        else:
            configs = {"baseline": {}, "rrd": {"rerun_path": str(tmp / "live.rrd")},
                       "serve": {"rerun_url": f"serve:{random.SystemRandom().randint(20000, 60000)}"}}
            results = {name: [] for name in configs}
            for k in range(args.runs):
                for name, extra in configs.items():
                    if "rerun_path" in extra:
                        extra = {"rerun_path": str(tmp / f"live{k}.rrd")}
                    results[name].append(node_run(extra, args.duration))
                    print(f"run {k + 1} {name}: {results[name][-1]}", flush=True)
        what = "in-process paced loop" if args.loop else "mcdea_sim_node (process, realtime)"
        print(f"\n{what}: medians of {args.runs} runs of {args.duration:g} s, 1 kHz ticks, 10 kHz samples")
        summarise(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
