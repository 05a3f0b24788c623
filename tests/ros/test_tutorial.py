"""The tutorial's controller (docs/tutorial-controller.md), run as the page
gives it (its file, with the page's ``use_sim_time:=true``), against the
device node over DDS, in lockstep: the device on sim_time, paused, advanced
by ~/step one controller period (20 ms) at a time; the controller's clock is
the test's (``/clock`` remapped), published once the step's readings are all
here and the controller has taken the last of them (relayed to it, one per
tick), and the test waits until the device has applied the command of that
tick. So each command takes effect where the device stands, and an offline
run of the same simulator with the page's control law here gives every
command and every reading exactly, on any machine. The behaviour: the magnet
settles where the controller asks, on a voltage the device's own
equilibrium agrees with."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.srv import ListParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Range

from mcdea_ros.sim_node import STEP_CHUNK
from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT, STOP_TIMEOUT
from .reference import Offline, assert_float32_equal, device_scene

pytestmark = pytest.mark.ros

PAGE = Path(__file__).resolve().parents[2] / "docs" / "tutorial-controller.md"
MARK = "<!-- tutorial: hold_position.py -->"
MS = 1_000_000
#: device time run, s (the page: it settles within about a second)
RUN_S = 6.0


def tutorial_node() -> str:
    match = re.search(re.escape(MARK) + r"\s*\n```python\n(.*?)\n```", PAGE.read_text(), re.DOTALL)
    assert match, f"{PAGE} has no block after {MARK}"
    return match.group(1)


def constant(name: str, source: str) -> float:
    return float(re.search(rf"^{name} = ([0-9.e+-]+)", source, re.MULTILINE).group(1))


def tutorial_reference(source: str, ticks: int, period_ticks: int):
    """The loop offline, as the lockstep runs it: per tick the device steps
    ``period_ticks`` samples (its target accumulates, ``max(asked, t) + n
    period``, advanced in the node's chunks), the controller takes the last
    reading (float32, as published) and commands by the page's law, applied
    where the simulator stands. (offline run, commands ``(t_applied, volts)``)."""
    standoff, target, gain = (constant(n, source) for n in ("STANDOFF", "TARGET", "GAIN"))
    period, v_max = constant("PERIOD", source), constant("V_MAX", source)
    scene = device_scene()
    offline = Offline(scene)
    asked, volts, commands = 0.0, 0.0, []
    for _ in range(ticks):
        asked = max(asked, offline.sim.t) + period_ticks * 1e-3
        while offline.sim.t < asked:
            before = offline.sim.t
            offline.advance(min(asked, before + STEP_CHUNK))
            if offline.sim.t <= before:
                break
        _, d_I, _ = offline.displacements()
        reading = float(np.float32(scene.sensor.standoff - d_I[-1]))   # documented: standoff - d_I
        error = target - (standoff - reading)
        volts = min(max(volts + gain * error * period, 0.0), v_max)
        commands.append((offline.command(0, volts), volts))
    return offline, commands


def test_the_tutorial_controller_holds_the_magnet(nodes, probe, lockstep, tmp_path):
    source = tutorial_node()
    target, period = constant("TARGET", source), constant("PERIOD", source)
    period_ticks = round(period / 1e-3)
    script = tmp_path / "hold_position.py"
    script.write_text(source)
    clock = probe.node.create_publisher(Clock, "/controller_clock", 10)
    # the controller's readings: the device's, relayed, the last of each step
    # (rclpy's default QoS, as the page subscribes)
    relay = probe.node.create_publisher(Range, "/tutorial_relay/laser_I/range", 10)
    log = open(tmp_path / "tutorial.log", "w")  # noqa: SIM115 - closed below
    controller = subprocess.Popen(
        [sys.executable, str(script), "--ros-args", "-p", "use_sim_time:=true",
         "-r", "/clock:=/controller_clock", "-r", "laser_I/range:=tutorial_relay/laser_I/range"],
        stdout=log, stderr=subprocess.STDOUT)
    try:
        probe.spin_until(lambda: probe.node.count_publishers("/membrane_I/voltage") >= 2
                         and clock.get_subscription_count() >= 1
                         and relay.get_subscription_count() >= 1,
                         FIRST_READING_TIMEOUT, "the controller's endpoints", nodes)
        params = probe.node.create_client(ListParameters, "/hold_position/list_parameters")
        probe.spin_until(params.service_is_ready, FIRST_READING_TIMEOUT, "the controller's services",
                         nodes)
        lockstep.start()
        # the device's command subscription must match the controller's
        # publisher before the first tick, or that command is lost (volatile);
        # no event here tells that pair matched, so discovery gets this margin
        # (as in test_controller); it is not what the test asserts on
        probe.spin_for(2.0)
        ticks = round(RUN_S / period)
        now = lockstep.ORIGIN_NS
        for k in range(ticks):
            lockstep.step(period_ticks)
            now += period_ticks * MS
            n = len(lockstep.applied)
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(now, 1_000_000_000)
            # the step's last reading, taken by the controller before its tick:
            # rclpy runs a due timer before a waiting reading, so the tick must
            # not find one waiting; the controller answers a parameter request
            # only after taking what came before it
            relay.publish(lockstep.readings[0].last)
            future = params.call_async(ListParameters.Request())
            lockstep.wait(future.done, f"tick {k}: the controller's answer")
            clock.publish(msg)   # the controller's tick
            lockstep.wait(lambda n=n: len(lockstep.applied) > n, f"the command of tick {k}")
            assert len(lockstep.applied) == n + 1, lockstep.applied[n:]
        assert controller.poll() is None, (tmp_path / "tutorial.log").read_text()
    finally:
        controller.send_signal(2)
        controller.wait(STOP_TIMEOUT)
        log.close()

    # exact: every command and reading as the offline loop gives them
    offline, commands = tutorial_reference(source, ticks, period_ticks)
    got = np.array([(a[1] - lockstep.ORIGIN_NS * 1e-9, a[3]) for a in lockstep.applied])
    assert {a[0] for a in lockstep.applied} == {0.0} and all(a[4] for a in lockstep.applied)
    want = np.array(commands)
    assert got.shape == want.shape, (got.shape, want.shape)
    np.testing.assert_allclose(got[:, 0], want[:, 0], rtol=0, atol=2e-9)   # float s of the stamp
    np.testing.assert_allclose(got[:, 1], want[:, 1], rtol=1e-12, atol=0)
    t_ref, d_ref, d2_ref = offline.displacements()
    stamps, ranges = lockstep.arrays(0)
    np.testing.assert_array_equal(stamps, lockstep.ORIGIN_NS + np.rint(t_ref * 1e9).astype(np.int64))
    standoff = device_scene().sensor.standoff
    assert_float32_equal(ranges, standoff - d_ref)
    assert_float32_equal(lockstep.arrays(1)[1], standoff + d2_ref)

    # the behaviour: settled on the target, no drift over the last 2 s, within 5 um of it
    position = standoff - ranges[stamps >= stamps[-1] - 2_000_000_000]
    assert abs(np.mean(position) - target) < 5e-6, (np.mean(position), target)
    assert np.ptp(position) < 20e-6
    # the device's own static equilibrium at the last command puts magnet I at the target
    scene = scenes.load("paper_case_a")
    d_I = scene.equilibrium((got[-1, 1], 0.0))[0]
    assert abs(d_I - target) < 10e-6, (got[-1, 1], d_I, target)
    print(f"\ntutorial lockstep: {ticks} ticks, last command {got[-1, 1]:.3f} V, mean position "
          f"over the last 2 s {np.mean(position) * 1e3:.6f} mm (target {target * 1e3} mm)")
