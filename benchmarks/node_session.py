"""A device node process and a probe node of this process on a fresh ROS
domain, shared by the benchmarks (``bench_node.py``, ``bench_viz.py``)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim.interface import COMMAND_QOS

VENV_BIN = Path(sys.executable).parent
#: the subscriber keeps a deep queue so this process's own scheduling does not count as loss
SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                     depth=1000)
#: a reliable subscriber as a user's node makes one: create_subscription(Range, topic, cb, 10)
RELIABLE_SUB_QOS = QoSProfile(depth=10)


class Session:
    """A sim node process plus this process's rclpy node, on a fresh domain."""

    def __init__(self, params: dict, subscribe_lasers: bool = True,
                 sub_qos: QoSProfile = SUB_QOS) -> None:
        domain = random.SystemRandom().randint(1, 100)
        env = os.environ.copy()
        env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        env.setdefault("ROS_LOG_DIR", "/tmp/mcdea_bench_logs")
        #: the environment of the node process (its domain): for other processes beside it
        self.env = env
        os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        cmd = [str(VENV_BIN / "mcdea_sim_node"), "--ros-args"]
        for key, value in params.items():
            cmd += ["-p", f"{key}:={value}"]
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.readings: list[list[tuple[int, float, float]]] = [[], []]   # (stamp, range, arrival)
        if subscribe_lasers:
            for side, name in enumerate(("I", "II")):
                self.node.create_subscription(
                    Range, f"laser_{name}/range",
                    lambda m, side=side: self.readings[side].append(
                        (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.range,
                         time.monotonic())), sub_qos)
        self.clock: list[tuple[int, float]] = []
        self.node.create_subscription(
            Clock, "/clock",
            lambda m: self.clock.append((m.clock.sec * 1_000_000_000 + m.clock.nanosec,
                                         time.monotonic())), 100)
        self.diag: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.cmd = self.node.create_publisher(Float64, "membrane_I/voltage", qos_profile(COMMAND_QOS))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "mcdea_sim_node" in status.name:
                self.diag = {kv.key: kv.value for kv in status.values}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def spin_until(self, predicate, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise RuntimeError("timed out")
            self.executor.spin_once(timeout_sec=0.005)

    def close(self, timeout_s: float = 15.0) -> None:
        """SIGINT to the node, waited for ``timeout_s`` (then killed); the probe shut down."""
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
