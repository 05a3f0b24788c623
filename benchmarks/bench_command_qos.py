"""Command QoS: time from the last command of a flood to its effect.

For each setting of the node's ``command_reliability`` / ``command_depth``
the node runs in realtime (its own process) and this process publishes a
flood of commands on ``membrane_I/voltage`` as fast as Python publishes
(100 and 200 V alternating, with the package's publisher QoS: reliable,
keep last 10), the last one 3000 V. The effect is the first laser reading,
received here, whose displacement moved by more than ``MOVED_M`` from rest
(the 3 kV step moves magnet I by about 0.2 mm; 200 V by under 1 um): the
wall time from the last publish to that reading is the latency. Also: how
many of the flood's commands the node received. Settings interleaved run
by run; medians and worst of ``--runs``.

    source scripts/env.sh && .venv/bin/python benchmarks/bench_command_qos.py [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from std_msgs.msg import Float64

sys.path.insert(0, str(Path(__file__).parent))
from node_session import Session

SETTINGS = [("reliable", 10), ("reliable", 1000), ("best_effort", 10), ("best_effort", 1000)]
FLOOD = 5000
LAST_VOLTS = 3000.0
#: displacement that counts as the step's effect, m
MOVED_M = 2e-5
#: a command that has not acted after this long counts as this (s)
GIVE_UP_S = 30.0


def one_run(reliability: str, depth: int) -> dict:
    session = Session({"command_reliability": reliability, "command_depth": depth,
                       "command_timeout": 0.0, "diagnostics_period": 0.1})
    try:
        session.spin_until(lambda: len(session.readings[0]) > 200, 90.0)
        session.spin_until(lambda: session.cmd.get_subscription_count() > 0, 30.0)
        session.spin_for(0.5)
        rest = statistics.median(r[1] for r in session.readings[0][-200:])
        msg = Float64()
        for k in range(FLOOD - 1):
            msg.data = 100.0 if k % 2 else 200.0
            session.cmd.publish(msg)
        msg.data = LAST_VOLTS
        session.cmd.publish(msg)
        sent = time.monotonic()
        mark = len(session.readings[0])
        moved = None
        end = sent + GIVE_UP_S
        while moved is None and time.monotonic() < end:
            session.executor.spin_once(timeout_sec=0.005)
            for stamp, value, arrival in session.readings[0][mark:]:
                if abs(value - rest) > MOVED_M:
                    moved = arrival
                    break
            mark = len(session.readings[0])
        session.spin_for(1.0)
        received = int(session.diag.get("commands_received", "-1"))
        return {"latency_s": (moved - sent) if moved is not None else GIVE_UP_S,
                "acted": moved is not None, "received": received}
    finally:
        session.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    results: dict[tuple[str, int], list[dict]] = {s: [] for s in SETTINGS}
    for run in range(args.runs):
        for setting in SETTINGS:
            r = one_run(*setting)
            results[setting].append(r)
            print(f"run {run + 1} {setting[0]:11s} depth {setting[1]:5d}: "
                  f"{r['latency_s'] * 1e3:9.1f} ms, {r['received']} of {FLOOD} received"
                  + ("" if r["acted"] else " (not acted on)"), flush=True)
    print(f"\n{'reliability':12s} {'depth':>5s} {'median ms':>10s} {'worst ms':>9s} "
          f"{'received (median)':>18s} {'never acted':>12s}")
    for (reliability, depth), rows in results.items():
        latencies = [r["latency_s"] * 1e3 for r in rows]
        print(f"{reliability:12s} {depth:5d} {statistics.median(latencies):10.1f} "
              f"{max(latencies):9.1f} {statistics.median(r['received'] for r in rows):18.0f} "
              f"{sum(not r['acted'] for r in rows):12d}")


if __name__ == "__main__":
    main()
