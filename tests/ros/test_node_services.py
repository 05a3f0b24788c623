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


def test_pause_step_resume_and_reset(nodes, probe, lockstep):
    """~/pause stops the readings; ~/step while paused publishes step_ticks
    (set live) readings on the sample grid right after the last one; after
    ~/pause false the stamps are on ROS time again, the pause a gap in them;
    ~/reset brings the magnets to rest at 0 V at once (the docs/model.md
    equilibrium) and counts it; ~/step while running is refused.
    In lockstep (sim_time: the test is the clock), so every count and stamp
    is exact on any machine, however loaded."""
    origin = lockstep.ORIGIN_NS
    applied = applied_voltages(probe)
    laser_I = lockstep.readings[0]
    lockstep.start()                 # paused at t = 0
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    assert lockstep.command(0, 3000.0)[3] == 3000.0
    t = lockstep.step(1500)          # the step response rings down (1.5 s)
    assert len(laser_I) == lockstep.published
    stamps = laser_I.arrays()[0]
    assert np.all((stamps - origin) % MS == 0) and np.all(np.diff(stamps) == MS)
    assert d_from_range_I(laser_I.arrays()[1][-20:]) == pytest.approx(d_3kv, abs=2e-6)

    # paused, the clock goes on 2 s: simulation time does not; the device saw
    # that clock once a /diagnostics is stamped on it
    n_paused, last_stamp = len(laser_I), laser_I[-1][0]
    before = lockstep.diagnostics()
    pause_clock = origin + round(t * 1e9) + 2_000 * MS
    lockstep.publish_clock(pause_clock)
    lockstep.wait(lambda: probe.diag_stamps and probe.diag_stamps[-1] >= pause_clock,
                  "the device on the paused clock")
    diag = probe.diag_of(NODE)
    assert diag["state"] == "paused" and diag["_level"] == 0, diag
    assert diag["sim_time"] == before["sim_time"] and t - float(diag["sim_time"]) < 1e-3, diag
    assert int(diag["samples_published"]) == lockstep.published == n_paused

    # step_ticks set live: exactly that many readings, on the grid right after the last one
    t_stepped = lockstep.step(60)
    stepped = laser_I.arrays()[0][n_paused:]
    assert len(stepped) == 60, len(stepped)
    np.testing.assert_array_equal(stepped, last_stamp + MS * np.arange(1, 61))
    assert t_stepped == pytest.approx(t + 0.060, abs=1e-9)

    # resume: the time paused is skipped, the stamps are on ROS time (/clock) again
    answer = probe.call(SetBool, f"{NODE}/pause", SetBool.Request(data=False), procs=nodes)
    assert answer.success, answer.message
    step = probe.call(Trigger, f"{NODE}/step", Trigger.Request(), procs=nodes)
    assert not step.success and "not paused" in step.message
    n_resumed = len(laser_I)
    run_to = pause_clock + 200 * MS
    lockstep.publish_clock(run_to)
    lockstep.wait(lambda: laser_I[-1][0] >= run_to - MS, "the readings up to the clock")
    stamps = laser_I.arrays()[0][n_resumed:]
    # the diagnostics of after those readings (a status stamped on the new
    # clock may still be of before the loop got to it: wait for the count)
    lockstep.published += len(stamps)
    lockstep.wait(lambda: int(probe.diag_of(NODE)["samples_published"]) >= lockstep.published,
                  "diagnostics of the readings up to the clock")
    diag = probe.diag_of(NODE)
    # the time paused (the clock's 2 s less the 60 ms stepped) is skipped:
    # a gap in the stamps of exactly that, then the grid of /clock time again
    # up to the clock (the sample at it waits for the integrator step past it)
    paused_ns = pause_clock - origin - round(t_stepped * 1e9)
    assert diag["paused_time"] == f"{paused_ns * 1e-9:.6f}", diag
    assert stamps[0] - stepped[-1] == paused_ns + MS
    np.testing.assert_array_equal(stamps, pause_clock + MS * np.arange(len(stamps)))
    assert run_to - MS <= stamps[-1] <= run_to
    assert diag["state"] == "running" and diag["slips"] == "0" and diag["_level"] == 0, diag
    assert int(diag["samples_published"]) == lockstep.published == len(laser_I)

    # reset (paused again): at rest at 0 V at once, every reading from the next one on
    answer = probe.call(SetBool, f"{NODE}/pause", SetBool.Request(data=True), procs=nodes)
    assert answer.success, answer.message
    answer = probe.call(Trigger, f"{NODE}/reset", Trigger.Request(), procs=nodes)
    assert answer.success, answer.message
    n_reset = len(laser_I)
    lockstep.step(100)
    stamps, values = laser_I.arrays()
    assert len(stamps) - n_reset == 100
    np.testing.assert_array_equal(np.diff(stamps[n_resumed:]), MS)
    np.testing.assert_allclose(d_from_range_I(values[n_reset:]), d_rest, atol=2e-8)  # no transient
    assert abs(d_rest - d_3kv) > 1e-4
    diag = lockstep.diagnostics()
    assert diag["reset_requests"] == "1" and float(diag["voltage_I"]) == 0.0, diag
    assert diag["step_requests"] == str(lockstep.steps) == "3", diag
    assert int(diag["samples_published"]) == lockstep.published == len(laser_I)
    probe.spin_until(lambda: len(applied) >= 3, 30.0, "the voltage the reset applied", nodes)
    assert applied == [0.0, 3000.0, 0.0], applied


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
    # (the ';'-joined string is the array of its items)
    assert list(got.values[1].string_array_value) == ["device.gap=1.2e-3"]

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
