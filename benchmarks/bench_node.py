"""Benchmark of the device node over real DDS (prints numbers; not a test).

Runs ``mcdea_sim_node`` as a separate process and measures from this
process (another DDS participant):

- realtime, two lasers at 1 kHz: delivered fraction of the readings (unique
  stamps received / samples due over the window, per laser), late-tick
  fraction (from the node's /diagnostics counters over the window) and
  command-to-reading latency (wall time from publishing a 0 <-> 3 kV step to
  receiving the first reading that moved);
- free run as fast as possible at 1 kHz output: real-time factor from
  /clock over wall time and the node's CPU time per simulated second (from
  /proc: what each reading costs, less dependent on the machine's load
  than the factor), with and without a subscriber on the lasers, and as
  baseline the core alone (``Simulator.advance`` in this process, same
  scene and step, no ROS) measured in the same run.

Both for each reading QoS: the node's default (reliable, system default
depth, REP 2003) read by a best-effort subscriber (sensor data QoS, as a
driver's consumers subscribe) and by a reliable one (depth 10, a plain
``create_subscription(Range, topic, cb, 10)``), and the node's
``reading_reliability:=best_effort`` (depth 100) read best effort.

- the drive: ``mcdea_drive_node`` beside the device on case (a), in
  ``mode:=samples`` (a 1 kHz stream) and ``mode:=waveforms`` (function
  generator settings): the drive node's CPU (share of a core), and how
  exactly the device applied the drive (the spread of the times the
  stream's samples took effect, from the device's applied states; a
  waveform's start against the start it named);
- ``realtime_priority``: late ticks and slips of the device's loop with
  and without SCHED_FIFO (``--only priority``; with ``--busy 2`` the case
  it is for);
- command-to-effect latency of a waveform setting (wall time from
  publishing a 0 <-> 3 kV dc setting to the first reading that moved),
  beside the samples' (above).

``--busy N`` runs N busy loops (``while True: pass``) beside everything:
the loaded figures. Each number is the median of ``--runs`` runs. Usage::

    source scripts/env.sh
    .venv/bin/python benchmarks/bench_node.py [--runs 3] [--duration 10] [--busy 2]
    .venv/bin/python benchmarks/bench_node.py --only drive [--busy 2]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import statistics
import subprocess
import sys
import time

import numpy as np
from node_session import RELIABLE_SUB_QOS, SUB_QOS, VENV_BIN, Session
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import interface
from mcdea_sim.waveforms import APPLIED_STATE_FIELDS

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


#: (label, node parameters, subscriber QoS) of the rows
RELIABLE_NODE = {}
BEST_EFFORT_NODE = {"reading_reliability": "best_effort", "reading_depth": 100}
SETTINGS = [
    ("reliable node (default), best-effort subscriber", RELIABLE_NODE, SUB_QOS),
    ("reliable node (default), reliable subscriber (depth 10)", RELIABLE_NODE, RELIABLE_SUB_QOS),
    ("best-effort node (depth 100), best-effort subscriber", BEST_EFFORT_NODE, SUB_QOS),
]


def realtime_run(duration: float, node_params: dict, sub_qos) -> dict:
    s = Session({"clock_mode": "realtime", "command_timeout": 0.0, "diagnostics_period": 0.5,
                 **node_params}, sub_qos=sub_qos)
    try:
        s.spin_until(lambda: s.readings[0] and s.readings[1] and s.diag, 120.0)
        s.spin_for(1.0)
        diag0 = dict(s.diag)
        cpu0, wall0 = cpu_seconds(s.proc.pid), time.monotonic()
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
        cpu_share = (cpu_seconds(s.proc.pid) - cpu0) / (time.monotonic() - wall0)
        delivered = []
        for side in (0, 1):
            stamps = np.unique([r[0] for r in s.readings[side][start[side]:]])
            due = (stamps[-1] - stamps[0]) // MS + 1
            delivered.append(len(stamps) / due)
        ticks = int(diag1["ticks"]) - int(diag0["ticks"])
        late = int(diag1["late_ticks"]) - int(diag0["late_ticks"])
        return {"delivered": min(delivered), "late_fraction": late / ticks, "cpu": cpu_share,
                "scheduling": diag1.get("scheduling", "?"),
                "latency_median_ms": 1e3 * statistics.median(latencies),
                "latency_max_ms": 1e3 * max(latencies), "slips": int(diag1["slips"]),
                "ticks": ticks}
    finally:
        s.close()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far, s."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def free_run(duration: float, subscribe: bool, node_params: dict, sub_qos=SUB_QOS) -> dict:
    """Real-time factor from /clock, and the node's CPU time per simulated
    second (1000 readings on each laser): less sensitive to the machine's
    load than the factor, which is what CPU the node gets."""
    s = Session({"clock_mode": "free_run", **node_params}, subscribe_lasers=subscribe,
                sub_qos=sub_qos)
    try:
        s.spin_until(lambda: len(s.clock) > 10, 120.0)
        s.spin_for(0.5)
        c0, w0 = s.clock[-1]
        cpu0 = cpu_seconds(s.proc.pid)
        s.spin_for(duration)
        c1, w1 = s.clock[-1]
        cpu1 = cpu_seconds(s.proc.pid)
        simulated = (c1 - c0) * 1e-9
        return {"rtf": simulated / (w1 - w0), "cpu_ms_per_s": 1e3 * (cpu1 - cpu0) / simulated}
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


def waveform_message(labels: str, values) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=labels, size=len(values), stride=len(values))]
    msg.data = [float(v) for v in values]
    return msg


def drive_run(mode: str, duration: float) -> dict:
    """The device (realtime, defaults) and the drive node (``mode``) on case
    (a): the drive node's CPU share over ``duration`` s, and from the
    device's applied states how the drive was applied (samples: the spread
    of their effect times; waveforms: late starts)."""
    s = Session({"clock_mode": "realtime", "diagnostics_period": 0.5})
    states = []
    s.node.create_subscription(JointState, interface.APPLIED_STATES[0].name,
                               lambda m: states.append(tuple(m.position)),
                               qos_profile(interface.APPLIED_STATE_QOS))
    drive = subprocess.Popen([str(VENV_BIN / "mcdea_drive_node"), "--ros-args", "-p",
                              f"mode:={mode}"], env=s.env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        s.spin_until(lambda: s.readings[0] and s.diag, 120.0)
        s.spin_until(lambda: any(st[0] == 1.0 for st in states) or len(states) > 10, 120.0)
        s.spin_for(1.0)
        n0 = len(states)
        cpu0, wall0 = cpu_seconds(drive.pid), time.monotonic()
        s.spin_for(duration)
        cpu = (cpu_seconds(drive.pid) - cpu0) / (time.monotonic() - wall0)
        times = np.array([st[APPLIED_STATE_FIELDS.index("time")] for st in states[n0:]])
        gaps = np.diff(times) * 1e3 if len(times) > 2 else np.array([math.nan])
        return {"cpu": cpu, "changes": len(times), "gap_p10_ms": float(np.percentile(gaps, 10)),
                "gap_p90_ms": float(np.percentile(gaps, 90)), "gap_max_ms": float(np.max(gaps)),
                "late": int(s.diag.get("waveforms_late", 0)),
                "late_ticks": int(s.diag.get("late_ticks", 0)), "ticks": int(s.diag.get("ticks", 1))}
    finally:
        drive.send_signal(signal.SIGINT)
        drive.wait(15)
        s.close()


def waveform_latency(steps: int) -> dict:
    """Wall time from publishing a waveform setting (dc 0 <-> 3 kV, no
    start: at the tick where it arrives) to the first reading that moved."""
    s = Session({"clock_mode": "realtime", "command_timeout": 0.0})
    pub = s.node.create_publisher(Float64MultiArray, interface.WAVEFORMS[0].name,
                                  qos_profile(interface.COMMAND_QOS))
    try:
        s.spin_until(lambda: s.readings[0], 120.0)
        s.spin_for(1.0)
        latencies, volts = [], 0.0
        for _ in range(steps):
            s.spin_for(SETTLE)
            before, n0 = s.readings[0][-1][1], len(s.readings[0])
            volts = STEP_VOLTS - volts
            sent = time.monotonic()
            pub.publish(waveform_message("dc,amplitude,frequency", [volts, 0.0, 0.0]))

            def moved(n0=n0, before=before):
                return any(abs(r[1] - before) > 5e-8 for r in s.readings[0][n0:])
            s.spin_until(moved, 5.0)
            first = next(r for r in s.readings[0][n0:] if abs(r[1] - before) > 5e-8)
            latencies.append(first[2] - sent)
        return {"median_ms": 1e3 * statistics.median(latencies), "max_ms": 1e3 * max(latencies)}
    finally:
        s.close()


def cpus(rows) -> str:
    return ", ".join(f"{100 * r['cpu']:.2f}" for r in rows)


def lates(rows) -> str:
    return ", ".join(f"{100 * r['late_fraction']:.2f}" for r in rows)


def priority_report(runs: int, duration: float) -> None:
    """Late ticks and slips with and without ``realtime_priority`` (runs interleaved)."""
    rows = {"realtime_priority 0 (default)": {}, "realtime_priority 50": {"realtime_priority": 50}}
    got = {label: [] for label in rows}
    for _ in range(runs):
        for label, params in rows.items():
            got[label].append(realtime_run(duration, params, SUB_QOS))
    print("realtime, the loop's scheduling (medians; runs in brackets):")
    for label, rr in got.items():
        late = statistics.median(r["late_fraction"] for r in rr)
        print(f"  {label:32s} late ticks {100 * late:6.2f}%  slips {[r['slips'] for r in rr]}  "
              f"cmd->reading {statistics.median(r['latency_median_ms'] for r in rr):.2f} ms  "
              f"({rr[0]['scheduling']})  [late {lates(rr)}]")


def drive_report(runs: int, duration: float) -> None:
    rows = {mode: [drive_run(mode, duration) for _ in range(runs)] for mode in ("samples", "waveforms")}
    lat = [waveform_latency(6) for _ in range(runs)]
    print("the drive node beside the device, case (a) (medians; runs in brackets):")
    print(f"  {'mode':10s} {'drive CPU':>10s} {'changes/s':>10s} {'effect gaps p10-p90':>21s} "
          f"{'max':>8s} {'late ticks':>11s} late starts")
    for mode, rr in rows.items():
        med = lambda k, rr=rr: statistics.median(r[k] for r in rr)
        late_ticks = statistics.median(r["late_ticks"] / max(r["ticks"], 1) for r in rr)
        print(f"  {mode:10s} {100 * med('cpu'):9.2f}% {med('changes') / duration:10.1f} "
              f"{med('gap_p10_ms'):8.2f}-{med('gap_p90_ms'):.2f} ms {med('gap_max_ms'):7.2f} ms "
              f"{100 * late_ticks:10.2f}% {[r['late'] for r in rr]}  [CPU {cpus(rr)}]")
    print(f"  waveform setting -> first reading that moved: "
          f"{statistics.median(r['median_ms'] for r in lat):.2f} ms median, worst "
          f"{max(r['max_ms'] for r in lat):.1f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="s per realtime run")
    parser.add_argument("--busy", type=int, default=0,
                        help="busy loops beside everything (the loaded figures)")
    parser.add_argument("--only", choices=("drive", "priority"),
                        help="only the drive and waveform figures, or only realtime_priority's")
    args = parser.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        print(f"busy loops beside: {args.busy}; cores: {os.cpu_count()}; load average "
              f"{os.getloadavg()[0]:.2f}")
        if args.only == "drive":
            drive_report(args.runs, args.duration)
            return
        if args.only == "priority":
            priority_report(args.runs, args.duration)
            return
        report(args)
        drive_report(args.runs, args.duration)
    finally:
        for proc in busy:
            proc.kill()


def report(args) -> None:
    loads = [os.getloadavg()[0]]
    rt = {label: [] for label, _, _ in SETTINGS}
    sleep_late = []
    for _ in range(args.runs):    # interleaved: the machine's load changes by the minute
        sleep_late.append(sleep_loop_baseline(5.0))
        for label, params, qos in SETTINGS:
            rt[label].append(realtime_run(args.duration, params, qos))
    loads.append(os.getloadavg()[0])
    free_rows = [("reliable node (default), no subscriber", RELIABLE_NODE, False, SUB_QOS),
                 ("reliable node, depth 100, no subscriber", {"reading_depth": 100}, False,
                  SUB_QOS),
                 ("best-effort node (depth 100), no subscriber", BEST_EFFORT_NODE, False, SUB_QOS),
                 *((label, params, True, qos) for label, params, qos in SETTINGS)]
    fr = {label: [] for label, *_ in free_rows}
    base = []
    for _ in range(args.runs):
        base.append(core_baseline(2.0))
        for label, params, subscribe, qos in free_rows:
            fr[label].append(free_run(4.0, subscribe, params, qos))
    loads.append(os.getloadavg()[0])

    print(f"runs: {args.runs}, realtime window {args.duration:g} s each; load average "
          f"{', '.join(f'{x:.2f}' for x in loads)} (start, middle, end) on {os.cpu_count()} cores")
    print("realtime, 2 lasers at 1 kHz, subscriber in another process (medians; runs in brackets):")
    print(f"  {'reading QoS':56s} {'delivered':>10s} {'late ticks':>11s} {'node CPU':>9s} "
          f"{'cmd->reading':>13s} {'worst':>8s} slips")
    for label, runs in rt.items():
        def med(key, runs=runs):
            return statistics.median(r[key] for r in runs)
        print(f"  {label:56s} {100 * med('delivered'):9.3f}% {100 * med('late_fraction'):10.2f}% "
              f"{100 * med('cpu'):8.1f}% {med('latency_median_ms'):10.2f} ms "
              f"{max(r['latency_max_ms'] for r in runs):5.1f} ms {[r['slips'] for r in runs]}")
        delivered = ", ".join(f"{100 * r['delivered']:.3f}" for r in runs)
        late = ", ".join(f"{100 * r['late_fraction']:.2f}" for r in runs)
        print(f"  {'':56s} [delivered {delivered}; late {late}]")
    print(f"  baseline: bare 1 kHz sleep loop, late fraction "
          f"{100 * statistics.median(sleep_late):.2f}% "
          f"(runs: {', '.join(f'{100 * x:.2f}' for x in sleep_late)})")
    print("free run, 1 kHz output, real-time factor (medians; runs in brackets):")
    core = statistics.median(base)
    print(f"  {'':56s} {'factor':>8s}  {'node CPU per simulated s':>26s}")
    for label, runs in fr.items():
        rtf = statistics.median(r["rtf"] for r in runs)
        cpu = statistics.median(r["cpu_ms_per_s"] for r in runs)
        each = ", ".join(f"{r['rtf']:.1f}x {r['cpu_ms_per_s']:.0f} ms" for r in runs)
        print(f"  {label:56s} {rtf:7.1f}x  {cpu:10.1f} ms (2000 readings)  [{each}]")
    print(f"  baseline: core alone {core:.1f}x, {1e3 / core:.1f} ms CPU per simulated s "
          f"(reliable node, no subscriber / core = "
          f"{statistics.median(r['rtf'] for r in fr[free_rows[0][0]]) / core:.3f})")


if __name__ == "__main__":
    main()
