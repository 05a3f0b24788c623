"""Benchmark of the twin node beside the device node, in real time over DDS
(prints numbers; not a test).

``mcdea_sim_node`` (realtime, both lasers at 1 kHz, 2 um noise) and
``mcdea_twin_node`` run as separate processes on this machine; this
process drives the device (``--drive steps``: a new voltage on each
membrane every 0.4 s; ``--drive waveform``: ``mcdea_drive_node`` with its
defaults, case (a) as a waveform command; ``--drive stream``: the drive
node's ``mode:=samples``, case (a) at 1 kHz) and reads both nodes'
/diagnostics and the twin's estimates. ``--device KEY=VALUE`` changes the
device (``-p set:=...``), so the twin, on the shipped scene, starts off
(``--off``: the device's gap and viscosity 10 % from the shipped ones, the
twin's start). ``--busy N`` runs N busy loops beside everything. After
``--warmup`` s it measures for ``--duration`` s:

- the twin: updates per second (estimates messages), the lag of its
  estimates behind the ROS clock (median and largest, the node's
  ``lag_ms``), the time one update takes (``update_ms``), its CPU (cores),
  catch-ups (windows lengthened because it fell behind ``max_lag``), and
  the readings it received against those the device published;
- the device: its late ticks over the window, and the same without the twin
  (a run of the device alone, in the same benchmark) as the baseline;
- with ``--off``, from the twin's first estimate: the time until the gap is
  within 1 % and the viscosity within 5 % of the device's for good, the
  share of the updates after that with health OK, and whether an estimate
  reached its bound (a factor 3 from its start).

Usage::

    source scripts/env.sh
    .venv/bin/python benchmarks/bench_twin_node.py [--members 32 64] [--duration 30] \
        [--drive stream] [--methods taylor dop853]
"""

from __future__ import annotations

import argparse
import itertools
import os
import random
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64, Float64MultiArray

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim.interface import COMMAND_QOS

VENV_BIN = Path(sys.executable).parent
STEPS = ((2000.0, 600.0, 1800.0, 0.0, 2500.0, 1200.0), (0.0, 1500.0, 0.0, 800.0, 0.0, 2000.0))
STEP_S = 0.4


class Run:
    """Node processes on a fresh domain and this process's probe node."""

    def __init__(self) -> None:
        domain = random.SystemRandom().randint(1, 100)
        self.env = os.environ.copy()
        self.env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.env.setdefault("ROS_LOG_DIR", "/tmp/mcdea_bench_logs")
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.procs: list[subprocess.Popen] = []
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_twin_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diag: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.estimates = 0
        #: (stamp s, level, gap, gap std, eta, eta std) of every estimates message
        self.rows: list[tuple[float, ...]] = []
        self.node.create_subscription(Float64MultiArray, "/twin/estimates", self._on_estimate, 50)
        self.pubs = [self.node.create_publisher(Float64, f"membrane_{s}/voltage",
                                                qos_profile(COMMAND_QOS)) for s in ("I", "II")]
        self.step, self.next_step = 0, time.monotonic()

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            self.diag[s.name] = {kv.key: kv.value for kv in s.values} | {"message": s.message}

    def _on_estimate(self, msg) -> None:
        self.estimates += 1
        fields = msg.layout.dim[0].label.split(",") if msg.layout.dim else []
        if "device.gap" in fields and "effects.viscosity.eta" in fields:
            d = dict(zip(fields, msg.data))
            self.rows.append((d["stamp_s"], d["level"], d["device.gap"], d["device.gap_std"],
                              d["effects.viscosity.eta"], d["effects.viscosity.eta_std"]))

    def start(self, executable: str, args: list[str]) -> None:
        cmd = [str(VENV_BIN / executable), "--ros-args", *args]
        self.procs.append(subprocess.Popen(cmd, env=self.env, stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL))

    def of(self, prefix: str) -> dict[str, str] | None:
        return next((v for k, v in self.diag.items() if k.startswith(prefix)), None)

    def spin(self, seconds: float, steps: bool) -> None:
        end = time.monotonic() + seconds
        msg = Float64()
        while time.monotonic() < end:
            if steps and time.monotonic() >= self.next_step:
                for pub, values in zip(self.pubs, STEPS):
                    msg.data = values[self.step % len(values)]
                    pub.publish(msg)
                self.step += 1
                self.next_step += STEP_S
            self.executor.spin_once(timeout_sec=0.01)

    def wait_for(self, predicate, timeout: float, steps: bool) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise SystemExit("timed out waiting for the nodes")
            self.spin(0.1, steps)

    def close(self) -> None:
        for p in self.procs:
            p.send_signal(signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def convergence(rows, truth: tuple[float, float], start: tuple[float, float]) -> dict:
    """From the estimates: the time (s after the first) from which the gap
    is within 1 % and the viscosity within 5 % of ``truth`` for good, the
    share of the updates after it with health OK, the truth within 2 std,
    and whether an estimate reached its bound (a factor 3 from ``start``)."""
    if not rows:
        return {"converged_s": None}
    t0 = rows[0][0]
    good = [abs(r[2] / truth[0] - 1) < 0.01 and abs(r[4] / truth[1] - 1) < 0.05 for r in rows]
    k = len(rows)
    while k > 0 and good[k - 1]:
        k -= 1
    after = rows[k:]
    at_bound = any(r[2] >= 2.99 * start[0] or r[2] <= start[0] / 2.99 or r[4] >= 2.99 * start[1]
                   or r[4] <= start[1] / 2.99 for r in rows)
    return {"converged_s": rows[k][0] - t0 if after else None,
            "ok_share": sum(r[1] == 0 for r in after) / len(after) if after else 0.0,
            "covered": (sum(abs(r[2] - truth[0]) <= 2 * r[3] for r in after) / len(after),
                        sum(abs(r[4] - truth[1]) <= 2 * r[5] for r in after) / len(after))
            if after else (0.0, 0.0), "at_bound": at_bound,
            "final": (rows[-1][2] / truth[0] - 1, rows[-1][4] / truth[1] - 1)}


def measure(members: int | None, drive: str, warmup: float, duration: float,
            niceness: int = 0, method: str = "auto", extra: tuple[str, ...] = (),
            device: tuple[str, ...] = ()) -> dict:
    run = Run()
    steps = drive == "steps"
    try:
        run.start("mcdea_sim_node", ["-p", "noise_std:=2e-6", "-p", "command_timeout:=0.0",
                                     *(["-p", "set:=" + ";".join(device)] if device else [])])
        if not steps:
            run.start("mcdea_drive_node", ["-p", "mode:=samples"] if drive == "stream" else [])
        if members:
            run.start("mcdea_twin_node", ["-r", "__ns:=/twin", "-p", f"members:={members}",
                                          "-p", f"niceness:={niceness}", "-p",
                                          f"method:={method}",
                                          *(a for item in extra for a in ("-p", item))])
        run.wait_for(lambda: run.of("/mcdea_sim_node") is not None
                     and (not members or run.of("/twin/") is not None), 120.0, steps)
        run.spin(warmup, steps)
        device0 = dict(run.of("/mcdea_sim_node"))
        twin0 = dict(run.of("/twin/") or {})
        estimates0, wall0 = run.estimates, time.monotonic()
        lags, update_ms, cpu = [], [], []
        end = wall0 + duration
        while time.monotonic() < end:
            run.spin(1.0, steps)
            twin = run.of("/twin/")
            if members and twin and twin.get("lag_ms"):
                lags.append(float(twin["lag_ms"]))
                update_ms.append(float(twin["update_ms"]))
                cpu.append(float(twin["cpu"]))
        wall = time.monotonic() - wall0
        device1 = run.of("/mcdea_sim_node")
        ticks = int(device1["ticks"]) - int(device0["ticks"])
        out = {"late_ticks": (int(device1["late_ticks"]) - int(device0["late_ticks"])) / max(ticks, 1),
               "published": int(device1["samples_published"]) - int(device0["samples_published"])}
        if members:
            twin1 = run.of("/twin/")
            out |= {"updates_per_s": (run.estimates - estimates0) / wall,
                    "lag_ms": statistics.median(lags), "max_lag_ms": float(twin1["max_lag_ms"]),
                    "update_ms": statistics.median(update_ms), "cpu": statistics.median(cpu),
                    "catchups": int(twin1["catchups"]) - int(twin0.get("catchups", 0)),
                    "received": int(twin1["readings_received_I"])
                    - int(twin0.get("readings_received_I", 0)),
                    "level": twin1.get("health"), "message": twin1.get("message", ""),
                    "gap": float(twin1["device.gap"]),
                    "eta": float(twin1["effects.viscosity.eta"]), "rows": list(run.rows)}
        return out
    finally:
        run.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="+", default=[32])
    parser.add_argument("--niceness", type=int, nargs="+", default=[0, 10],
                        help="the twin node's niceness parameter (0: as the device)")
    parser.add_argument("--drive", choices=("steps", "waveform", "stream"), default="steps")
    parser.add_argument("--device", action="append", default=[], metavar="KEY=VALUE",
                        help="a changed field of the device (its -p set:=...)")
    parser.add_argument("--off", action="store_true",
                        help="the device's gap 10 %% above and viscosity 10 %% below the "
                             "shipped scene's (the twin's start); reports convergence")
    parser.add_argument("--runs", type=int, default=1, help="runs of each twin configuration")
    parser.add_argument("--busy", type=int, default=0, help="busy loops beside everything")
    parser.add_argument("--verbose", type=int, default=0, metavar="N",
                        help="with --off: print the first N estimates of each run")
    parser.add_argument("--methods", nargs="+", default=["auto"],
                        help="the members' integration methods (the twin's method setting)")
    parser.add_argument("--twin-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="another parameter of the twin node (repeatable)")
    parser.add_argument("--warmup", type=float, default=10.0)
    parser.add_argument("--duration", type=float, default=30.0)
    args = parser.parse_args()
    from mcdea_sim import scenes
    shipped = scenes.load("paper_case_a")
    start = (shipped.device.gap, next(e.params.eta for e in shipped.effects
                                       if e.name == "viscosity"))
    truth = start
    device = list(args.device)
    if args.off:
        truth = (round(start[0] * 1.1, 9), round(start[1] * 0.9, 6))
        device += [f"device.gap={truth[0]}", f"effects.viscosity.eta={truth[1]}"]
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        run_all(args, tuple(device), truth, start)
    finally:
        for proc in busy:
            proc.kill()


def run_all(args, device: tuple[str, ...], truth, start) -> None:
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; drive: {args.drive}; "
          f"busy loops {args.busy}; device {', '.join(device) or 'the shipped scene'}", flush=True)
    alone = measure(None, args.drive, args.warmup, args.duration, device=device)
    print(f"device alone: late ticks {100 * alone['late_ticks']:.2f} %", flush=True)
    for members, niceness, method, _ in itertools.product(args.members, args.niceness,
                                                          args.methods, range(args.runs)):
        r = measure(members, args.drive, args.warmup, args.duration, niceness, method,
                    tuple(args.twin_param), device)
        print(f"twin with {members} members ({method}, niceness +{niceness}, load average "
              f"{os.getloadavg()[0]:.1f}) beside the device: "
              f"{r['updates_per_s']:.1f} updates/s, "
              f"lag median {r['lag_ms']:.0f} ms (largest {r['max_lag_ms']:.0f} ms), update "
              f"{r['update_ms']:.1f} ms, CPU {r['cpu']:.2f} core, {r['catchups']} catch-ups, "
              f"readings received {r['received']} of {r['published']} published (laser I), "
              f"device late ticks {100 * r['late_ticks']:.2f} % (alone "
              f"{100 * alone['late_ticks']:.2f} %); health {r['level']}, gap "
              f"{r['gap'] * 1e3:.4f} mm, viscosity {r['eta']:.1f} Pa s ({r['message']})", flush=True)
        if args.off:
            c = convergence(r["rows"], truth, start)
            if c["converged_s"] is None:
                print("  not converged (gap within 1 %, viscosity within 5 %, for good)", flush=True)
            else:
                print(f"  converged {c['converged_s']:.1f} s after the first estimate (goal 10 s); "
                      f"after it health OK on {100 * c['ok_share']:.0f} % of the updates (goal "
                      f"90 %), the truth within 2 std on {100 * c['covered'][0]:.0f} % (gap) and "
                      f"{100 * c['covered'][1]:.0f} % (viscosity); final error "
                      f"{100 * c['final'][0]:+.3f} %, {100 * c['final'][1]:+.3f} %; an estimate "
                      f"at its bound: {'yes' if c['at_bound'] else 'no'}", flush=True)
            if args.verbose:
                t0 = r["rows"][0][0] if r["rows"] else 0.0
                for row in r["rows"][:args.verbose]:
                    print(f"    t {row[0] - t0:7.3f} s  level {row[1]:.0f}  gap {row[2] * 1e3:.4f} "
                          f"+- {row[3] * 1e3:.4f} mm  viscosity {row[4]:.1f} +- {row[5]:.1f} Pa s")


if __name__ == "__main__":
    main()
