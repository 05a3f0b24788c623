"""Fixtures of the ROS tests: nodes as separate processes (the venv's console
scripts), a test-side rclpy node in its own context, and isolation: a random
ROS_DOMAIN_ID per test plus localhost-only discovery."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim.interface import COMMAND_QOS, READING_SUBSCRIPTION_QOS

VENV_BIN = Path(sys.executable).parent
#: node start includes compiling the model (several seconds on a busy machine)
FIRST_READING_TIMEOUT = 90.0
STOP_TIMEOUT = 15.0


def _ros_arg(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ",".join(f'"{v}"' if isinstance(v, str) else str(v) for v in value) + "]"
    return str(value)


class NodeProcesses:
    """Nodes started as processes; stopped with SIGINT at the end of the test."""

    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.procs: list[tuple[str, subprocess.Popen, Path]] = []

    def start(self, executable: str, params: dict | None = None, namespace: str | None = None,
              extra_args: list[str] | None = None) -> subprocess.Popen:
        cmd = [str(VENV_BIN / executable), "--ros-args"]
        for key, value in (params or {}).items():
            cmd += ["-p", f"{key}:={_ros_arg(value)}"]
        if namespace:
            cmd += ["-r", f"__ns:={namespace}"]
        cmd += extra_args or []
        log = self.logdir / f"{executable}_{len(self.procs)}.log"
        handle = open(log, "w")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, env=os.environ.copy())
        self.procs.append((executable, proc, log))
        return proc

    def logs(self) -> str:
        return "\n".join(f"--- {name} (pid {p.pid}, rc {p.poll()}):\n{log.read_text()[-3000:]}"
                         for name, p, log in self.procs)

    def stop(self, proc: subprocess.Popen) -> int:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self) -> list[int]:
        return [self.stop(p) for _, p, _ in self.procs]


class Readings(list):
    """``(stamp_ns, range_m, frame_id)`` tuples; ``last`` is the last message."""
    last: Range | None = None

    def arrays(self):
        import numpy as np
        stamps = np.array([r[0] for r in self], dtype=np.int64)
        values = np.array([r[1] for r in self], dtype=float)
        return stamps, values


class Probe:
    """The test's own ROS node (a separate DDS participant in the test process)."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diagnostics: dict[str, dict[str, str]] = {}
        #: header stamps of the /diagnostics messages, ns
        self.diag_stamps: list[int] = []
        #: every status received, in order (values as diagnostics holds them, plus
        #: "_name" and "_received", the monotonic time of arrival)
        self.diag_history: list[dict[str, str]] = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diag_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            values["_level"] = int.from_bytes(status.level, "little") if isinstance(status.level, bytes) \
                else int(status.level)
            values["_message"] = status.message
            self.diagnostics[status.name] = values
            self.diag_history.append({**values, "_name": status.name,
                                      "_received": time.monotonic()})

    def ranges(self, topic: str) -> Readings:
        """Readings ``(stamp_ns, range_m, frame_id)`` appended as they arrive."""
        out = Readings()

        def cb(msg: Range) -> None:
            out.last = msg
            out.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                        float(msg.range), msg.header.frame_id))
        self.node.create_subscription(Range, topic, cb, qos_profile(READING_SUBSCRIPTION_QOS))
        return out

    def clock(self) -> list[int]:
        out: list[int] = []
        self.node.create_subscription(
            Clock, "/clock", lambda m: out.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec), 100)
        return out

    def voltage_publisher(self, topic: str):
        return self.node.create_publisher(Float64, topic, qos_profile(COMMAND_QOS))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate, timeout: float, what: str = "condition", procs=None) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                logs = procs.logs() if procs is not None else ""
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}\n{logs}")
            self.executor.spin_once(timeout_sec=0.02)

    def call(self, srv_type, name: str, request, timeout: float = 30.0, procs=None):
        """Call service ``name`` and wait for the response (discovery included)."""
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout, f"service {name}", procs)
            future = client.call_async(request)
            self.spin_until(future.done, timeout, f"the answer of {name}", procs)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: dict, procs=None,
                       atomically: bool = False) -> list:
        """Set parameters of ``node_name`` through its parameter service, as
        ``ros2 param set`` does (one by one; ``atomically``: all or none, one
        result); the ``SetParametersResult`` of each."""
        from rcl_interfaces.srv import SetParameters, SetParametersAtomically
        from rclpy.parameter import Parameter
        srv = SetParametersAtomically if atomically else SetParameters
        name = "set_parameters_atomically" if atomically else "set_parameters"
        request = srv.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        response = self.call(srv, f"{node_name}/{name}", request, procs=procs)
        return [response.result] if atomically else list(response.results)

    def diag_of(self, node_name: str) -> dict[str, str] | None:
        for name, values in self.diagnostics.items():
            if name.startswith(node_name + ":"):
                return values
        return None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros_domain(monkeypatch, tmp_path) -> int:
    domain = random.SystemRandom().randint(1, 100)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    logdir = tmp_path / "ros_log"
    logdir.mkdir()
    monkeypatch.setenv("ROS_LOG_DIR", str(logdir))
    return domain


@pytest.fixture
def nodes(ros_domain, tmp_path):
    procs = NodeProcesses(tmp_path)
    yield procs
    procs.stop_all()


@pytest.fixture
def probe(ros_domain):
    p = Probe(ros_domain)
    yield p
    p.close()


#: real-time tests over DDS whose timing a busy shared machine can spoil
#: (a late tick, a stalled process): rerun up to twice; a broken node fails
#: every run, and a rerun shows as R in the summary (pytest-rerunfailures)
REALTIME_RERUNS = pytest.mark.flaky(reruns=2, reruns_delay=2)
