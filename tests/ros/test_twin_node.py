"""The twin node over real DDS: the device node (with a scheduled change of
its viscosity), the drive node and the twin node each in its own process;
the test reads the twin's estimates, predictions and /diagnostics as any
subscriber would. Bad input: a wrong namespace, NaN readings, a parameter
that is not a field."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from sensor_msgs.msg import Range
from std_msgs.msg import Float64, Float64MultiArray

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import scenes
from mcdea_sim.interface import READING_QOS, READING_SUBSCRIPTION_QOS

from .conftest import FIRST_READING_TIMEOUT, VENV_BIN

pytestmark = pytest.mark.ros

#: the device: the shipped case (a) scene's viscosity and gap, the viscosity then stepped by 15 %
_CASE_A = scenes.load("paper_case_a")
ETA = next(e.params.eta for e in _CASE_A.effects if e.name == "viscosity")
GAP = _CASE_A.device.gap
NEW_ETA = round(1.15 * ETA, 6)
#: device sim time of the viscosity step (the device starts when it is ready)
CHANGE_AT = 20.0


class Estimates(list):
    """``(receipt monotonic s, {field: value})`` of every estimates message."""

    def __init__(self, probe, topic: str) -> None:
        super().__init__()
        probe.node.create_subscription(Float64MultiArray, topic, self._on, 50)

    def _on(self, msg) -> None:
        fields = msg.layout.dim[0].label.split(",")
        self.append((time.monotonic(), dict(zip(fields, msg.data))))

    def last(self) -> dict:
        return self[-1][1]


def twin_status(probe) -> dict | None:
    return probe.diag_of("/twin/mcdea_twin_node")


#: the commands the test sends: a new voltage on each membrane every STEP_S
#: (the magnets ring down after each: the damping shows; the rest
#: positions show the gap). A 1 kHz stream from the drive node needs CPU a
#: loaded shared machine does not give it: it came at about 100 Hz there.
STEPS_I = (2000.0, 600.0, 1800.0, 0.0, 2500.0, 1200.0)
STEPS_II = (0.0, 1500.0, 0.0, 800.0, 0.0, 2000.0)
STEP_S = 0.4


def test_the_twin_follows_a_device_whose_viscosity_steps(nodes, probe):
    """The device's viscosity steps 15 % at its sim time 20 s: the twin,
    which knows nothing of it, tracks the device before the step (status
    OK, estimates at the device's values), says WARN naming the viscosity
    within a few seconds of it, and then estimates the new value."""
    estimates = Estimates(probe, "/twin/estimates")
    predicted = []
    probe.node.create_subscription(Range, "/twin/predicted/laser_I/range",
                                   lambda m: predicted.append(m), qos_profile(READING_SUBSCRIPTION_QOS))
    laser = probe.ranges("laser_I/range")
    commands = [probe.voltage_publisher(f"membrane_{s}/voltage") for s in ("I", "II")]
    # the twin first (it compiles), then the device: the twin sees it from its start
    nodes.start("mcdea_twin_node", {"status_period": 2.0}, namespace="/twin")
    probe.spin_until(lambda: twin_status(probe) is not None, FIRST_READING_TIMEOUT,
                     "the twin's diagnostics", nodes)
    nodes.start("mcdea_sim_node", {
        "noise_std": 2e-6, "status_period": 5.0, "command_timeout": 0.0,
        "set": f'"changes=[{{at: {CHANGE_AT}, set: {{effects.viscosity.eta: {NEW_ETA}}}}}]"'})
    probe.spin_until(lambda: len(laser) > 0, FIRST_READING_TIMEOUT, "first reading", nodes)
    device_start = time.monotonic()
    msg = Float64()
    step = [0, time.monotonic() + 2.0]   # the twin joins the device at rest first

    def drive() -> None:
        if time.monotonic() >= step[1]:
            for pub, values in zip(commands, (STEPS_I, STEPS_II)):
                msg.data = values[step[0] % len(values)]
                pub.publish(msg)
            step[0] += 1
            step[1] += STEP_S

    def spin(seconds: float, until=None, what: str = "") -> None:
        end = time.monotonic() + seconds
        while until is None or not until():
            now = time.monotonic()
            if now >= end:
                if until is not None:
                    raise AssertionError(f"timed out waiting for {what}\n{nodes.logs()}")
                return
            drive()
            probe.executor.spin_once(timeout_sec=min(0.01, end - now))

    spin(FIRST_READING_TIMEOUT, lambda: len(estimates) > 0, "twin estimates")
    # before the step: matching (OK in most of the last 10 s: a loaded machine
    # can delay readings into a short WARN), at the device's values
    spin(max(0.0, device_start + CHANGE_AT - 10.5 - time.monotonic()))
    levels = []

    def health_before() -> None:
        s = twin_status(probe)
        if s is not None:
            levels.append(s["_level"])

    while time.monotonic() < device_start + CHANGE_AT - 0.5:
        spin(0.5)
        health_before()
    status = twin_status(probe)
    assert status is not None, nodes.logs()
    e = estimates.last()
    assert abs(e["device.gap"] / GAP - 1) < 0.02, (e, nodes.logs())
    assert abs(e["effects.viscosity.eta"] / ETA - 1) < 0.05, (e, nodes.logs())
    assert levels.count(0) >= 0.8 * len(levels) and 2 not in levels, (levels, nodes.logs())
    assert int(status["readings_used"]) > 0 and int(status["commands"]) > 0
    # after it: a WARN naming the viscosity, then the new value
    warned = []

    def saw_warning() -> bool:
        s = twin_status(probe)
        if s and s["_level"] == 1 and "effects.viscosity.eta moved" in s["_message"]:
            warned.append((time.monotonic(), s["_message"]))
        return bool(warned)

    spin(20.0, saw_warning, "the twin's WARN after the step")
    assert warned[0][0] - (device_start + CHANGE_AT) < 10.0, warned
    spin(max(0.0, device_start + CHANGE_AT + 15.0 - time.monotonic()))
    e = estimates.last()
    assert abs(e["effects.viscosity.eta"] / NEW_ETA - 1) < 0.05, (e, nodes.logs())
    assert abs(e["device.gap"] / GAP - 1) < 0.02, (e, nodes.logs())
    # the predicted readings are the device's readings, with a variance
    assert predicted and predicted[-1].variance > 0
    assert abs(predicted[-1].range - laser[-1][1]) < 0.5e-3
    assert np.isfinite([v for _, f in estimates for v in f.values()]).all()
    status = twin_status(probe)
    for key in ("lag_ms", "update_ms", "cpu", "readings_late", "readings_missing",
                "readings_out_of_order", "readings_nan"):
        assert key in status


def test_a_wrong_namespace_is_a_warning_not_a_crash(nodes, probe):
    proc = nodes.start("mcdea_twin_node", {"device_namespace": "/nowhere",
                                           "silence_after": 0.5}, namespace="/twin")

    def warned() -> bool:
        s = twin_status(probe)
        return bool(s and s["_level"] == 1 and "waiting for readings" in s["_message"])

    probe.spin_until(warned, FIRST_READING_TIMEOUT, "WARN waiting for readings", nodes)
    assert "/nowhere/laser_I/range" in twin_status(probe)["_message"]
    assert proc.poll() is None


def test_nan_readings_are_counted_and_say_so(nodes, probe):
    """A device that sends only NaN (REP 117: not valid): counted, WARN."""
    pubs = [probe.node.create_publisher(Range, f"/nan/laser_{s}/range", qos_profile(READING_QOS))
            for s in ("I", "II")]
    nodes.start("mcdea_twin_node", {"device_namespace": "/nan", "silence_after": 0.5},
                namespace="/twin")
    msg = Range()
    msg.range = float("nan")
    sent = [0]

    def publish_and_check() -> bool:
        now = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        for pub in pubs:
            pub.publish(msg)
        sent[0] += 1
        s = twin_status(probe)
        return bool(s and int(s.get("readings_nan", "0")) > 50 and s["_level"] == 1
                    and "no usable readings" in s["_message"])

    end = time.monotonic() + FIRST_READING_TIMEOUT
    while not publish_and_check():
        assert time.monotonic() < end, f"no WARN for NaN readings\n{nodes.logs()}"
        probe.spin_for(0.005)


def test_a_parameter_that_is_not_a_field_stops_the_node_in_one_line(ros_domain):
    result = subprocess.run([str(VENV_BIN / "mcdea_twin_node"), "--ros-args", "-p",
                             "params:=device.gapp"], capture_output=True, text=True, timeout=120,
                            check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "params:.device.gapp" in lines[0] and "allowed" in lines[0], result.stderr
