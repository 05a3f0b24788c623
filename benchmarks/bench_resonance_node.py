"""Benchmark of the resonance tracker node beside the device node, in real
time over DDS (prints numbers; not a test).

``mcdea_sim_node`` (real time, its defaults) and ``mcdea_resonance_node``
(its defaults: case (a)'s drive from the scene's 63 Hz, 1 mm; ``--start-hz``
moves the start) run as separate processes on a fresh ROS domain; this
process configures and activates the tracker, reads its ``~/state``, its
waveform commands and the laser. ``--busy N`` runs N busy loops beside
everything. Per run, until the tracker locks (at most ``--lock-timeout`` s)
and then for ``--duration`` s:

- lock time: from the start of the drive (its first command's ``start``)
  to the first locked state, s of the device's simulation time;
- lost locks: unlocked states after the first locked one;
- the controller's CPU over the measured window (utime + stime of its
  process, ``/proc/<pid>/stat``, over the wall time), and the device's;
- the final frequency (the states' mean over the last 0.5 s) against the
  same loop offline (:func:`mcdea_sim.studies.control.run_tracker` on the
  same scene for the same simulated time, as ``mcdea-sim control`` runs
  it), and the amplitude (half peak-to-peak of the laser's readings over the
  last 0.5 s, read by this process) against the set-point, live and offline.

Medians over ``--runs`` runs are printed at the end.

Usage::

    source scripts/env.sh
    .venv/bin/python benchmarks/bench_resonance_node.py [--runs 3] [--duration 30] [--busy 0]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Range
from std_msgs.msg import Float64MultiArray

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import interface, scenes
from mcdea_sim.simulator import Samples
from mcdea_sim.studies import control

VENV_BIN = Path(sys.executable).parent
NODE = "/mcdea_resonance_node"
#: the final frequency and amplitude are taken over this last stretch, s
TAIL_S = 0.5
#: the laser subscriber keeps a deep queue so this process's scheduling loses nothing
LASER_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                       depth=1000)
CLOCK_TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time of process ``pid`` so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICK     # utime, stime


class Run:
    """The two node processes on a fresh domain and this process's probe node."""

    def __init__(self) -> None:
        domain = random.SystemRandom().randint(1, 100)
        self.env = os.environ.copy()
        self.env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        self.env.setdefault("ROS_LOG_DIR", "/tmp/mcdea_bench_logs")
        self.procs: dict[str, subprocess.Popen] = {}
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_resonance_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.states: list[dict[str, float]] = []
        self.node.create_subscription(Float64MultiArray, f"{NODE}/state", self._on_state, 100)
        self.starts: list[float] = []
        self.node.create_subscription(
            Float64MultiArray, "/membrane_I/waveform",
            lambda m: self.starts.append(dict(zip(m.layout.dim[0].label.split(","), m.data))
                                         ["start"]), qos_profile(interface.COMMAND_QOS))
        #: (stamp ns, range m) of laser I
        self.readings: list[tuple[int, float]] = []
        self.node.create_subscription(
            Range, "laser_I/range",
            lambda m: self.readings.append((m.header.stamp.sec * 1_000_000_000
                                            + m.header.stamp.nanosec, m.range)), LASER_QOS)
        self.change_state = self.node.create_client(ChangeState, f"{NODE}/change_state")

    def _on_state(self, msg) -> None:
        self.states.append(dict(zip(msg.layout.dim[0].label.split(","), msg.data)))

    def start(self, executable: str, args: list[str]) -> None:
        cmd = [str(VENV_BIN / executable), "--ros-args", *args]
        self.procs[executable] = subprocess.Popen(cmd, env=self.env, stdout=subprocess.DEVNULL,
                                                  stderr=subprocess.DEVNULL)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise SystemExit(f"timed out waiting for {what}")
            self.spin(0.05)

    def transition(self, transition_id: int) -> None:
        self.wait_for(self.change_state.service_is_ready, 60.0, "the node's change_state")
        future = self.change_state.call_async(ChangeState.Request(
            transition=Transition(id=transition_id)))
        self.wait_for(future.done, 60.0, f"transition {transition_id}")
        if not future.result().success:
            raise SystemExit(f"transition {transition_id} failed")

    def close(self) -> None:
        for p in self.procs.values():
            p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def measure(duration: float, lock_timeout: float, overrides: list[str],
            node_params: list[str]) -> dict:
    run = Run()
    try:
        run.start("mcdea_sim_node", [])
        run.start("mcdea_resonance_node",
                  (["-p", "set:=[" + ",".join(overrides) + "]"] if overrides else [])
                  + [a for item in node_params for a in ("-p", item)])
        run.wait_for(lambda: run.readings, 60.0, "the device's readings")
        run.transition(Transition.TRANSITION_CONFIGURE)
        run.transition(Transition.TRANSITION_ACTIVATE)
        run.wait_for(lambda: any(s["locked"] == 1.0 for s in run.states), lock_timeout,
                     "the tracker to lock")
        pid = run.procs["mcdea_resonance_node"].pid
        device_pid = run.procs["mcdea_sim_node"].pid
        cpu0, device0, wall0 = cpu_seconds(pid), cpu_seconds(device_pid), time.monotonic()
        run.spin(duration)
        wall = time.monotonic() - wall0
        cpu, device_cpu = cpu_seconds(pid) - cpu0, cpu_seconds(device_pid) - device0
        states = list(run.states)
        readings = list(run.readings)
    finally:
        run.close()
    drive_start = run.starts[0]
    first = next(k for k, s in enumerate(states) if s["locked"] == 1.0)
    end = states[-1]["time"]
    tail = [s for s in states if s["time"] >= end - TAIL_S]
    standoff = scenes.load("paper_case_a").sensor.standoff   # the device's laser (d = standoff - range)
    stamps = np.array([r[0] for r in readings], dtype=np.int64)
    ranges = np.array([r[1] for r in readings])
    # the readings of the last TAIL_S s, by their stamps
    near = ranges[stamps >= stamps[-1] - round(TAIL_S * 1e9)]
    near = standoff - near[np.isfinite(near)]
    return {"lock_s": states[first]["time"] - drive_start,
            "lost": sum(1 for s in states[first:] if s["locked"] != 1.0),
            "cpu": cpu / wall, "device_cpu": device_cpu / wall,
            "frequency": float(np.mean([s["frequency"] for s in tail])),
            "amplitude": 0.5 * float(np.ptp(near)),
            "setpoint": states[-1]["setpoint"], "simulated": end - drive_start,
            "updates": len(states)}


def offline(simulated: float, overrides: list[str]) -> dict:
    """The same scene and tracker run offline for ``simulated`` s (the live
    run's drive time): final frequency and amplitude as measured live."""
    scene = scenes.load("paper_case_a", dict(scenes.parse_override(o) for o in overrides))
    tracker = control.tracker_for_scene(scene, control.TrackerParams())
    states, kept = control.run_tracker(scene.simulator(), tracker, simulated, keep_samples=True)
    samples = Samples.concat(kept)
    end = states[-1].time
    d = samples.column("d_I")[samples.t >= samples.t[-1] - TAIL_S]
    return {"frequency": float(np.mean([s.frequency for s in states if s.time >= end - TAIL_S])),
            "amplitude": 0.5 * float(np.ptp(d)), "lock_s": tracker.lock_time}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=30.0,
                        help="wall seconds measured after the lock")
    parser.add_argument("--lock-timeout", type=float, default=30.0)
    parser.add_argument("--start-hz", type=float, default=None,
                        help="the tracker's start frequency (default: the scene's)")
    parser.add_argument("--busy", type=int, default=0, help="busy loops beside everything")
    parser.add_argument("--node-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="another parameter of the resonance node (repeatable)")
    args = parser.parse_args()
    overrides = [f"drive.freq={args.start_hz}"] if args.start_hz is not None else []
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; busy loops "
              f"{args.busy}; tracker from {args.start_hz or 'the scene'} Hz; node parameters "
              f"{' '.join(args.node_param) or 'the defaults'}", flush=True)
        rows = []
        for k in range(args.runs):
            live = measure(args.duration, args.lock_timeout, overrides, args.node_param)
            ref = offline(live["simulated"], overrides)
            row = {"lock_s": live["lock_s"], "lost": live["lost"], "cpu": live["cpu"],
                   "device_cpu": live["device_cpu"],
                   "df_hz": live["frequency"] - ref["frequency"],
                   "amp_err": live["amplitude"] / live["setpoint"] - 1.0,
                   "offline_amp_err": ref["amplitude"] / live["setpoint"] - 1.0,
                   "offline_lock_s": ref["lock_s"]}
            rows.append(row)
            print(f"run {k + 1}: lock {row['lock_s']:.2f} s (offline {row['offline_lock_s']:.2f} s), "
                  f"{row['lost']} lost locks in {live['updates']} updates over "
                  f"{live['simulated']:.0f} s, controller CPU {row['cpu']:.3f} core (device "
                  f"{row['device_cpu']:.2f}), final frequency {live['frequency']:.3f} Hz "
                  f"(offline {ref['frequency']:.3f}: {row['df_hz'] * 1e3:+.1f} mHz), amplitude "
                  f"{100 * row['amp_err']:+.2f} % from the set-point (offline "
                  f"{100 * row['offline_amp_err']:+.2f} %); load average "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
        med = {key: statistics.median(r[key] for r in rows) for key in rows[0]}
        print(f"median of {len(rows)}: lock {med['lock_s']:.2f} s, lost locks {med['lost']:g}, "
              f"controller CPU {med['cpu']:.3f} core, frequency {med['df_hz'] * 1e3:+.1f} mHz from "
              f"offline, amplitude {100 * med['amp_err']:+.2f} % from the set-point (offline "
              f"{100 * med['offline_amp_err']:+.2f} %)", flush=True)
    finally:
        for proc in busy:
            proc.kill()


if __name__ == "__main__":
    main()
