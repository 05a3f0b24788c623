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
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64, Float64MultiArray

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim.interface import (
    APPLIED_STATE_QOS,
    COMMAND_QOS,
    DEVICE_APPLIED,
    READING_SUBSCRIPTION_QOS,
    Qos,
)
from mcdea_sim.waveforms import APPLIED_STATE_FIELDS

VENV_BIN = Path(sys.executable).parent
#: node start includes compiling the model (several seconds on a busy machine)
FIRST_READING_TIMEOUT = 90.0
#: a node's shutdown closes its recordings (beside two busy loops, seconds of CPU)
STOP_TIMEOUT = 60.0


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

    def stop(self, proc: subprocess.Popen, timeout: float = STOP_TIMEOUT) -> int:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout)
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


#: a question that changes nothing is asked again after this long without an answer, s
QUERY_EVERY = 5.0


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

    def ranges(self, topic: str, reliable: bool = False) -> Readings:
        """Readings ``(stamp_ns, range_m, frame_id)`` appended as they arrive
        (best effort, as REP 2003 has a sensor consumer subscribe; ``reliable``:
        reliable and keep-all, so a device publishing reliable with a deep
        history (``reading_depth``) loses none: the lockstep tests)."""
        out = Readings()

        def cb(msg: Range) -> None:
            out.last = msg
            out.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                        float(msg.range), msg.header.frame_id))
        qos = (Qos(reliability="reliable", history="keep_all", depth=0) if reliable
               else READING_SUBSCRIPTION_QOS)
        self.node.create_subscription(Range, topic, cb, qos_profile(qos))
        return out

    def applied_states(self, topic: str) -> list[tuple[int, float]]:
        """``(stamp_ns, volts)`` of each applied state on ``topic`` (a
        ``membrane_*/applied_state``), as it arrives: the stamp is when the
        device applied it, on its readings' time base."""
        out: list[tuple[int, float]] = []
        volts = APPLIED_STATE_FIELDS.index("volts")
        self.node.create_subscription(
            JointState, topic, lambda m: out.append(
                (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, float(m.position[volts]))),
            qos_profile(APPLIED_STATE_QOS))
        return out

    def wait_applied(self, states: list[tuple[int, float]], volts: float, procs=None,
                     timeout: float = 60.0) -> int:
        """The stamp (ns) of the first applied state of ``volts`` in
        ``states`` (:meth:`applied_states`), waiting for it."""
        def found():
            return next((stamp for stamp, v in states if v == volts), None)
        self.spin_until(lambda: found() is not None, timeout, f"{volts:g} V applied", procs)
        return found()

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

    def query(self, srv_type, name: str, request, timeout: float = 30.0, procs=None):
        """Ask service ``name`` a question that changes nothing (a get_state)
        until it answers. A server that has not yet matched a new client's
        reply reader drops its answer ("failed to send response"; seen on a
        loaded machine right after a node started): the question is asked
        again every :data:`QUERY_EVERY` s, within ``timeout`` in all. Only for
        requests whose repetition changes nothing."""
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout, f"service {name}", procs)
            end = time.monotonic() + timeout
            while True:
                future = client.call_async(request)
                asked = time.monotonic()
                while not future.done() and time.monotonic() - asked < QUERY_EVERY:
                    self.executor.spin_once(timeout_sec=0.01)
                if future.done():
                    return future.result()
                client.remove_pending_request(future)
                if time.monotonic() > end:
                    raise AssertionError(f"timed out after {timeout:g} s waiting for the answer "
                                         f"of {name}")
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


#: a device in lockstep: simulated time only moves when the test says so;
#: reliable readings with a history deep enough that a step loses none
LOCKSTEP_PARAMS = {"clock_mode": "sim_time", "reading_depth": 10000, "diagnostics_period": 0.05,
                   "command_timeout": 0.0}


class Lockstep:
    """A device node run in lockstep with the test, so what it publishes is
    the same on any machine, however loaded: ``clock_mode:=sim_time``, started
    by the test's first ``/clock`` (:attr:`ORIGIN_NS`: the stamps are
    ``ORIGIN_NS + t``), then paused; from there only :meth:`step` advances it
    (``~/step``, ``step_ticks`` publish periods), and each step waits (with a
    generous cap) until every reading it published has arrived. A command
    (:meth:`command`) is sent while the device stands still and waited for on
    the device's ``applied_command``, so it takes effect at a known
    simulation time. Nothing here waits a fixed time."""

    ORIGIN_NS = 5_000_000_000
    TIMEOUT = 30.0

    def __init__(self, probe: Probe, nodes: NodeProcesses, namespace: str = "") -> None:
        self.probe, self.nodes = probe, nodes
        self.ns = namespace.rstrip("/") + "/" if namespace else ""
        self.node = f"{namespace.rstrip('/')}/mcdea_sim_node"
        self.clock_pub = probe.node.create_publisher(Clock, "/clock", 10)
        self.readings = [probe.ranges(f"{self.ns}laser_{s}/range", reliable=True) for s in ("I", "II")]
        #: the device's applied commands: ``(side, stamp_s, received, applied, accepted)``
        self.applied: list[tuple[float, ...]] = []
        probe.node.create_subscription(Float64MultiArray, self.ns + DEVICE_APPLIED.name,
                                       lambda m: self.applied.append(tuple(m.data)),
                                       qos_profile(DEVICE_APPLIED.qos))
        self.commands = [probe.voltage_publisher(f"{self.ns}membrane_{s}/voltage") for s in ("I", "II")]
        self.step_ticks = 1
        #: readings per laser the device published (as its answers say)
        self.published = 0
        #: ~/step calls answered
        self.steps = 0
        self.proc: subprocess.Popen | None = None
        self._step_client = None
        #: where the simulation ended at the last step, s (its answer's ``t``)
        self.ended = 0.0

    def publish_clock(self, ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(ns), 1_000_000_000)
        self.clock_pub.publish(msg)

    def wait(self, predicate, what: str) -> None:
        self.probe.spin_until(predicate, self.TIMEOUT, what, self.nodes)

    def start(self, params: dict | None = None, executable: str = "mcdea_sim_node",
              extra_args: list[str] | None = None) -> subprocess.Popen:
        """Start the device, give it its origin, pause it."""
        from std_srvs.srv import SetBool
        ns = self.ns.rstrip("/") or None
        self.proc = self.nodes.start(executable, {**LOCKSTEP_PARAMS, **(params or {})}, ns, extra_args)
        subs = [sub for sub in self.probe.node.subscriptions
                if sub.topic_name.endswith("/range") and sub.topic_name.startswith("/" + self.ns)]
        self.probe.spin_until(
            lambda: self.clock_pub.get_subscription_count() > 0
            and all(p.get_subscription_count() > 0 for p in self.commands)
            and all(s.get_publisher_count() > 0 for s in subs),
            FIRST_READING_TIMEOUT, "the device's endpoints", self.nodes)

        def started() -> bool:   # the device takes the first /clock it sees as its origin
            self.publish_clock(self.ORIGIN_NS)
            diag = self.probe.diag_of(self.node)
            return bool(diag) and diag["_message"] != "waiting for /clock"
        self.probe.spin_until(started, FIRST_READING_TIMEOUT, "the device to take the clock", self.nodes)
        answer = self.probe.call(SetBool, f"{self.node}/pause", SetBool.Request(data=True),
                                 procs=self.nodes)
        assert answer.success and "at t = 0.000000 s" in answer.message, answer.message
        # what it published before the pause (at most the sample at t = 0)
        self.wait(lambda: (self.probe.diag_of(self.node) or {}).get("state") == "paused", "paused")
        self.published = int(self.probe.diag_of(self.node)["samples_published"])
        return self.proc

    def step(self, ticks: int) -> float:
        """Advance ``ticks`` publish periods; wait for all their readings; the
        simulation time asked for, s (as the answer says; :attr:`ended`: where
        the simulation ended, at or just before it)."""
        from std_srvs.srv import Trigger
        if ticks != self.step_ticks:
            result = self.probe.set_parameters(self.node, {"step_ticks": ticks}, procs=self.nodes)
            assert result[0].successful, result[0].reason
            self.step_ticks = ticks
        if self._step_client is None:   # one client for every step (a new one is discovered anew)
            self._step_client = self.probe.node.create_client(Trigger, f"{self.node}/step")
            self.wait(self._step_client.service_is_ready, "the ~/step service")
        future = self._step_client.call_async(Trigger.Request())
        self.wait(future.done, f"the answer of ~/step {self.steps + 1}")
        answer = future.result()
        assert answer.success, answer.message
        words = answer.message.split()
        self.published += int(words[words.index("readings") - 1].rstrip(":"))
        self.steps += 1
        self.wait(lambda: all(len(r) >= self.published for r in self.readings),
                  f"the {self.published} readings published")
        self.ended = float(words[words.index("t") + 2])
        return float(words[words.index("(asked") + 3])

    def command(self, side: int, volts: float) -> tuple[float, ...]:
        """Send ``volts`` to membrane ``side``, wait until the device applied
        (or refused) it; its ``applied_command`` entry."""
        n = len(self.applied)
        self.commands[side].publish(Float64(data=float(volts)))
        self.wait(lambda: len(self.applied) > n, f"the command {volts!r} V on side {side} applied")
        assert len(self.applied) == n + 1, self.applied[n:]
        return self.applied[n]

    def diagnostics(self) -> dict[str, str]:
        """The device's /diagnostics status from after the last step (it counts them)."""
        self.wait(lambda: (self.probe.diag_of(self.node) or {}).get("step_requests") == str(self.steps),
                  f"diagnostics after step {self.steps}")
        return self.probe.diag_of(self.node)

    def arrays(self, side: int):
        """Stamps (ns) and ranges (m) of laser ``side``, all checked on the grid and in order."""
        return self.readings[side].arrays()


@pytest.fixture
def lockstep(nodes, probe) -> Lockstep:
    return Lockstep(probe, nodes)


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
