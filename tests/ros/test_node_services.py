"""The device node as a citizen of a ROS graph, over real DDS with the node
in its own process: a plain reliable subscriber (a user's rclpy node in a
third process) gets the readings, the applied voltage follows limits and
timeouts, the services (~/pause, ~/step, ~/reset) and the live parameters
work and refuse what they cannot do. References: the static equilibrium
solved from docs/model.md (tests/ros/reference.py), the documented range
mapping, the bag read back by the lockstep replay."""

from __future__ import annotations

import json
import math
import os
import subprocess
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT, VENV_BIN
from .reference import static_equilibrium
from .test_sim_node import d_from_range_I, wait_readings

pytestmark = pytest.mark.ros

SCENE = scenes.load("paper_case_a")
MS = 1_000_000
NODE = "/mcdea_sim_node"

#: a user's node, as the ROS 2 tutorials write one: default QoS, depth 10
USER_NODE = """
import json, sys, time
import rclpy
from sensor_msgs.msg import Range
rclpy.init()
node = rclpy.create_node("user_listener")
got = []
node.create_subscription(Range, "laser_I/range", got.append, 10)
end = time.monotonic() + float(sys.argv[1])
while len(got) < 300 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
info = node.get_publishers_info_by_topic("laser_I/range")
last = got[-1] if got else None
print(json.dumps({"received": len(got),
                  "publisher_reliability": [int(i.qos_profile.reliability) for i in info],
                  "frame_id": last.header.frame_id if last else None,
                  "variance": last.variance if last else None,
                  "range": last.range if last else None}), flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def applied_voltages(probe, side: str = "I") -> list[float]:
    """The applied voltage of a membrane as it changes; transient local, so
    the current value arrives at once."""
    out: list[float] = []
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_subscription(Float64, f"membrane_{side}/applied_voltage",
                                   lambda m: out.append(m.data), qos)
    return out


def test_a_plain_subscriber_gets_readings_and_the_applied_voltage_follows_the_device(
        nodes, probe, tmp_path):
    """A user's node in its own process, subscribing as the tutorials do
    (reliable, depth 10), receives readings with the documented frame and
    the variance of the sensor's noise and resolution (noise_std^2 +
    resolution^2 / 12). The applied voltage is what the device holds: 0 V
    at start, a clamped command's limit, unchanged by a refused command,
    safe_voltage after the command timeout."""
    noise, resolution = 2e-7, 1e-7
    applied = applied_voltages(probe)
    cmd = probe.voltage_publisher("membrane_I/voltage")
    nodes.start("mcdea_sim_node", {"noise_std": noise, "resolution": resolution,
                                   "command_timeout": 1.0, "diagnostics_period": 0.2})
    user = subprocess.run([str(VENV_BIN / "python"), "-c", USER_NODE, str(FIRST_READING_TIMEOUT)],
                          capture_output=True, text=True, timeout=FIRST_READING_TIMEOUT + 30,
                          env=os.environ.copy(), cwd=tmp_path, check=False)
    assert user.returncode == 0, user.stderr + nodes.logs()
    heard = json.loads(user.stdout.strip().splitlines()[-1])
    assert heard["received"] >= 300, heard
    assert heard["publisher_reliability"] == [int(ReliabilityPolicy.RELIABLE)], heard
    assert heard["frame_id"] == "laser_I"
    expected = noise ** 2 + resolution ** 2 / 12.0
    assert heard["variance"] == pytest.approx(expected, rel=1e-6)   # float32
    assert 0.02 < heard["range"] < 0.04

    probe.spin_until(lambda: applied == [0.0], 30.0, "the held 0 V at once (transient local)", nodes)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    cmd.publish(Float64(data=6000.0))      # clamped to v_max
    probe.spin_until(lambda: len(applied) >= 2, 10.0, "the clamped voltage", nodes)
    cmd.publish(Float64(data=math.nan))    # refused: the held voltage stays
    probe.spin_until(lambda: (probe.diag_of(NODE) or {}).get("commands_rejected") == "1", 10.0,
                     "the refused command", nodes)
    probe.spin_until(lambda: len(applied) >= 3, 10.0, "the command timeout", nodes)
    assert applied == [0.0, 5000.0, 0.0], applied
    probe.spin_until(lambda: probe.diag_of(NODE)["command_timeouts"] == "1", 5.0,
                     "the timeout counted", nodes)


def test_pause_step_resume_and_reset(nodes, probe):
    """~/pause stops the readings; ~/step while paused publishes step_ticks
    (set live) readings on the sample grid right after the last one; after
    ~/pause false the stamps are on ROS time again, the pause a gap in them;
    ~/reset brings the magnets to rest at 0 V at once (the docs/model.md
    equilibrium) and counts it; ~/step while running is refused."""
    laser_I = probe.ranges("laser_I/range")
    applied = applied_voltages(probe)
    cmd = probe.voltage_publisher("membrane_I/voltage")
    nodes.start("mcdea_sim_node", {"command_timeout": 0.0, "diagnostics_period": 0.2})
    wait_readings(probe, nodes, laser_I, 200)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    cmd.publish(Float64(data=3000.0))
    probe.spin_for(1.5)
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    assert d_from_range_I(laser_I.arrays()[1][-20:]) == pytest.approx(d_3kv, abs=2e-6)

    step = probe.call(Trigger, f"{NODE}/step", Trigger.Request(), procs=nodes)
    assert not step.success and "not paused" in step.message

    paused_at = time.monotonic()
    answer = probe.call(SetBool, f"{NODE}/pause", SetBool.Request(data=True), procs=nodes)
    assert answer.success, answer.message
    probe.spin_for(0.3)              # what was on its way
    n_paused = len(laser_I)
    probe.spin_for(1.0)
    assert len(laser_I) == n_paused, "no readings while paused"
    probe.spin_until(lambda: probe.diag_of(NODE)["state"] == "paused", 5.0, "paused", nodes)
    assert probe.diag_of(NODE)["_level"] == 0
    last_stamp = laser_I[-1][0]

    # (a step publishes at once: fewer than the probe's queue depth of 100)
    result = probe.set_parameters(NODE, {"step_ticks": 60}, procs=nodes)
    assert result[0].successful, result[0].reason
    step = probe.call(Trigger, f"{NODE}/step", Trigger.Request(), procs=nodes)
    assert step.success, step.message
    probe.spin_until(lambda: len(laser_I) >= n_paused + 59, 10.0, "the stepped readings", nodes)
    probe.spin_for(0.3)
    stepped = np.array([r[0] for r in laser_I[n_paused:]])
    # 60 periods: the sample at the end waits for the integrator step past
    # it, and one due at the pause may come with the first step
    assert 59 <= len(stepped) <= 61, len(stepped)
    np.testing.assert_array_equal(stepped, last_stamp + MS * np.arange(1, len(stepped) + 1))

    answer = probe.call(SetBool, f"{NODE}/pause", SetBool.Request(data=False), procs=nodes)
    assert answer.success, answer.message
    paused_for = time.monotonic() - paused_at
    n_resumed = len(laser_I)
    probe.spin_until(lambda: len(laser_I) >= n_resumed + 500, 10.0, "readings again", nodes)
    stamps = np.array([r[0] for r in laser_I[n_resumed:]])
    gap = (stamps[0] - stepped[-1]) * 1e-9
    assert paused_for - 0.06 - 0.5 < gap < paused_for + 0.5, (gap, paused_for)
    assert np.all(np.diff(stamps) % MS == 0) and np.all(np.diff(stamps) > 0)   # (best effort)
    # on ROS time again (not behind by the pause); a loaded probe drains late
    assert time.time_ns() - laser_I[-1][0] < 0.5e9
    assert float(probe.diag_of(NODE)["paused_time"]) == pytest.approx(gap, abs=0.1)
    assert probe.diag_of(NODE)["slips"] == "0"

    answer = probe.call(Trigger, f"{NODE}/reset", Trigger.Request(), procs=nodes)
    assert answer.success, answer.message
    answered_ns = time.time_ns()    # the reset came before its answer; stamps are ROS time
    n_reset = len(laser_I)
    probe.spin_until(lambda: len(laser_I) >= n_reset + 300, 10.0, "readings after the reset", nodes)
    stamps, values = laser_I.arrays()
    after = d_from_range_I(values[stamps > answered_ns])
    assert len(after) > 100
    np.testing.assert_allclose(after, d_rest, atol=2e-8)   # exactly at rest: no transient
    probe.spin_until(lambda: probe.diag_of(NODE)["reset_requests"] == "1", 5.0, "the count", nodes)
    assert float(probe.diag_of(NODE)["voltage_I"]) == 0.0
    assert applied[-1] == 0.0 and 3000.0 in applied


#: time for a step to ring down below 0.2 um, s: the calibrated paper scene
#: is less damped (offline, a 0 -> 3 kV step leaves 0.6 um after 1.5 s, 0.1 um
#: after 2 s; the previous values 0.1 um after 1.5 s)
SETTLE_S = 3.0


def test_live_parameters_checked_as_at_start_up(nodes, probe):
    """A new device value through ``set`` moves the readings to the
    docs/model.md equilibrium of that value; a lower v_max clamps the held
    voltage now; what cannot change is refused with its reason, and a
    refused batch changes nothing."""
    from rcl_interfaces.srv import GetParameters
    laser_I = probe.ranges("laser_I/range")
    applied = applied_voltages(probe)
    cmd = probe.voltage_publisher("membrane_I/voltage")
    nodes.start("mcdea_sim_node", {"command_timeout": 0.0})
    wait_readings(probe, nodes, laser_I, 200)

    result = probe.set_parameters(NODE, {"set": "device.gap=1.2e-3"}, procs=nodes)
    assert result[0].successful, result[0].reason
    probe.spin_for(SETTLE_S)
    changed = scenes.with_overrides(SCENE, {"device.gap": 1.2e-3})
    d_changed = static_equilibrium(changed, 0.0, 0.0)[0]
    assert abs(d_changed - static_equilibrium(SCENE, 0.0, 0.0)[0]) > 1e-5
    assert d_from_range_I(laser_I.arrays()[1][-50:]) == pytest.approx(d_changed, abs=2e-7)

    refusals = {
        "set": ("effects.contact={}", "restart the node"),
        "clock_mode": ("free_run", "read-only"),
        "status_period": (0.1, "at least 0.5"),
        "v_min": (6000.0, "above v_min"),
        "sensor_rate": (500.0, "read-only"),
    }
    for name, (value, why) in refusals.items():
        result = probe.set_parameters(NODE, {name: value}, procs=nodes)[0]
        assert not result.successful and why in result.reason, (name, result.reason)
    # one batch, one bad value: nothing of it is applied
    result = probe.set_parameters(NODE, {"command_timeout": 5.0, "status_period": 0.01},
                                  procs=nodes, atomically=True)
    assert not result[0].successful
    got = probe.call(GetParameters, f"{NODE}/get_parameters",
                     GetParameters.Request(names=["command_timeout", "set"]), procs=nodes)
    assert [v.double_value for v in got.values][:1] == [0.0]
    assert got.values[1].string_value == "device.gap=1.2e-3"

    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    cmd.publish(Float64(data=3000.0))
    probe.spin_until(lambda: applied and applied[-1] == 3000.0, 10.0, "3 kV held", nodes)
    result = probe.set_parameters(NODE, {"v_max": 2000.0}, procs=nodes)
    assert result[0].successful, result[0].reason
    probe.spin_until(lambda: applied[-1] == 2000.0, 10.0, "the held voltage clamped", nodes)
    probe.spin_for(SETTLE_S)
    d_2kv = static_equilibrium(changed, 2000.0, 0.0)[0]
    assert d_from_range_I(laser_I.arrays()[1][-50:]) == pytest.approx(d_2kv, abs=2e-7)


def test_while_recording_pause_step_and_limits_replay_bit_for_bit(nodes, probe, tmp_path):
    """record_overwrite replaces an old bag; a pause, a step, a live limit
    that clamps the held voltage and a new noise_std leave a recording the
    lockstep replay reproduces bit for bit; a reset and a new device value
    are refused while recording (the recording could not hold them)."""
    from mcdea_sim.recording import compare, read
    bag = tmp_path / "run"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("old bag\n")
    (bag / "run_0.mcap").write_bytes(b"old recording")
    laser_I = probe.ranges("laser_I/range")
    cmd = probe.voltage_publisher("membrane_I/voltage")
    sim = nodes.start("mcdea_sim_node", {"record_path": str(bag), "record_overwrite": True,
                                         "command_timeout": 0.0, "step_ticks": 100})
    wait_readings(probe, nodes, laser_I, 200)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    cmd.publish(Float64(data=2500.0))
    probe.spin_for(0.4)
    assert probe.call(SetBool, f"{NODE}/pause", SetBool.Request(data=True), procs=nodes).success
    cmd.publish(Float64(data=1200.0))    # held while paused: takes effect when time moves
    probe.spin_for(0.3)
    for _ in range(3):
        assert probe.call(Trigger, f"{NODE}/step", Trigger.Request(), procs=nodes).success
    assert probe.call(SetBool, f"{NODE}/pause", SetBool.Request(data=False), procs=nodes).success
    probe.spin_for(0.3)
    for values in ({"v_max": 1000.0}, {"noise_std": 1e-7}):
        result = probe.set_parameters(NODE, values, procs=nodes)[0]
        assert result.successful, result.reason
    result = probe.set_parameters(NODE, {"set": "device.gap=1.2e-3"}, procs=nodes)[0]
    assert not result.successful and "recording" in result.reason
    reset = probe.call(Trigger, f"{NODE}/reset", Trigger.Request(), procs=nodes)
    assert not reset.success and "recording" in reset.message
    probe.spin_for(0.4)
    assert nodes.stop(sim) == 0, nodes.logs()
    recording = read(bag)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    outcome = compare(recording)
    assert outcome.identical, outcome.as_dict()
    # the commands: 2500 V, 1200 V (while paused), the live clamp to 1000 V
    assert outcome.commands_applied == 3, outcome.as_dict()
