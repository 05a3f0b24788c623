"""The closed-loop example controller over real DDS, in lockstep: the device
node (sim_time, paused, advanced by ~/step) and the controller (on
use_sim_time) in their own processes, this test the clock of both. Each
millisecond the device steps one sample period, then the test publishes the
next /clock and waits until the device has applied the controller's command
for it. So the controller sees every reading before its tick and each
command takes effect where the device stands: the loop is the same on any
machine, and an offline run of the same simulator and control law here
(mcdea_sim's API, :class:`mcdea_ros.amplitude_controller.AmplitudeLoop`,
the documented range mapping) gives its numbers exactly: every reading,
every command, every ``ac``. The behaviour itself: from ac = 0 the
amplitude of magnet I settles at the target."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from mcdea_ros.amplitude_controller import AmplitudeLoop, half_peak_to_peak

from .conftest import FIRST_READING_TIMEOUT
from .reference import Offline, assert_float32_equal, device_scene

pytestmark = pytest.mark.ros

SCENE = device_scene()
STANDOFF = SCENE.sensor.standoff
#: the operating point: 60 Hz, 1.74 kV DC, below the in-phase primary peak
#: (63.9 Hz forward) and off its fold, where the response is single-valued
#: and nearly linear in the AC amplitude (about ac = 380 V for the target)
FREQ = 60.0          # Hz
DC = 1740.0          # V
TARGET = 0.2e-3      # m
GAIN = 4.0e6         # V per (m s): settles within 1 % in 3 s (offline)
WINDOW = 0.1         # s, the controller's default
TICKS = 3000         # 1 ms each
MS = 1_000_000


def controller_reference(n: int):
    """The closed loop offline, as the lockstep runs it: per tick k the
    device steps to k ms (its step target accumulates, ``max(asked, t) +
    period``), the controller reads what came and commands ``dc + ac cos(2 pi
    f t)``, applied where the simulator stands. (offline run, commands
    ``(t_applied, volts)``, ``ac`` per window)."""
    offline = Offline(SCENE)
    loop = AmplitudeLoop(target=TARGET, gain=GAIN, ac_max=DC)
    asked, window_start, seen, commands, acs, count = 0.0, 0.0, [], [], [], 0
    for k in range(n + 1):
        if k:
            asked = max(asked, offline.sim.t) + 1e-3
            offline.advance(asked)
            _, d_I, _ = offline.displacements()
            ranges = (STANDOFF - d_I[count:]).astype(np.float32)   # documented: standoff - d_I
            count = len(d_I)
            seen.extend(STANDOFF - ranges.astype(np.float64))
        t = (k * MS) * 1e-9
        if t - window_start >= WINDOW:
            acs.append(loop.update(half_peak_to_peak(np.array(seen)), t - window_start))
            seen, window_start = [], t
        volts = DC + loop.ac * math.cos(2.0 * math.pi * FREQ * t)
        commands.append((offline.command(0, volts), volts))
    return offline, commands, acs


def test_amplitude_controller_converges(nodes, probe, lockstep):
    ac_values = []
    probe.node.create_subscription(
        Float64, "/mcdea_amplitude_controller/ac", lambda m: ac_values.append(m.data), 100)
    # (no subscriber of the commands here but the device: the controller starts
    # its loop once its command publisher has matched one)
    # the controller on a clock of its own (remapped): the device's start
    # (its origin, /clock at ORIGIN_NS) does not tick it
    clock = probe.node.create_publisher(Clock, "/controller_clock", 10)
    nodes.start("mcdea_amplitude_controller", {"target_amplitude": TARGET, "freq": FREQ, "dc": DC,
                                               "gain": GAIN, "window": WINDOW, "use_sim_time": True},
                extra_args=["-r", "/clock:=/controller_clock"])
    probe.spin_until(lambda: probe.node.count_publishers("/membrane_I/voltage") >= 2
                     and clock.get_subscription_count() >= 1
                     and probe.node.count_publishers("/mcdea_amplitude_controller/ac") >= 1,
                     FIRST_READING_TIMEOUT, "the controller's endpoints", nodes)
    lockstep.start()
    # The device's subscription must have matched the controller's publisher
    # before its first tick, or that command is lost (volatile): seen in 2 of
    # 3 runs when the tick came at once. The device says how many publishers
    # its command subscription has matched: this test's and the controller's.
    lockstep.wait(lambda: int((probe.diag_of(lockstep.node) or {})
                              .get("command_publishers_I", 0)) >= 2,
                  "the device's command subscription to match the controller's publisher")

    def publish_clock(ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        clock.publish(msg)

    now = base = lockstep.ORIGIN_NS

    def tick() -> None:
        """/clock at ``now``: the controller's tick; wait for its command applied."""
        n = len(lockstep.applied)
        publish_clock(now)
        lockstep.wait(lambda: len(lockstep.applied) > n,
                      f"the command of the tick at {now} ns ({len(ac_values)} ac)")
        assert len(lockstep.applied) == n + 1, lockstep.applied[n:]

    # its first tick (t = 0: dc, with ac = 0) comes with one of the /clock
    # messages at the origin (the clock does not move, so it ticks once)
    def first_tick() -> bool:
        publish_clock(now)
        return bool(lockstep.applied)
    lockstep.wait(first_tick, "the controller's first command")
    for _ in range(TICKS):
        lockstep.step(1)
        now += MS
        tick()
    offline, commands, acs = controller_reference(TICKS)
    probe.spin_until(lambda: len(ac_values) >= len(acs), 30.0, f"the controller's {len(acs)} ac",
                     nodes)
    # every command as the offline loop gives it, applied where it is there
    got = np.array([(a[1] - lockstep.ORIGIN_NS * 1e-9, a[3]) for a in lockstep.applied])
    assert now == base + TICKS * MS and {a[0] for a in lockstep.applied} == {0.0}
    want = np.array(commands)
    assert got.shape == want.shape
    np.testing.assert_allclose(got[:, 0], want[:, 0], rtol=0, atol=2e-9)   # float s of the stamp
    np.testing.assert_allclose(got[:, 1], want[:, 1], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ac_values, acs, rtol=1e-12, atol=1e-9)
    # every reading of the run
    t_ref, d_ref, d2_ref = offline.displacements()
    stamps, ranges = lockstep.arrays(0)
    np.testing.assert_array_equal(stamps, lockstep.ORIGIN_NS + np.rint(t_ref * 1e9).astype(np.int64))
    assert_float32_equal(ranges, STANDOFF - d_ref)
    assert_float32_equal(lockstep.arrays(1)[1], STANDOFF + d2_ref)

    # the behaviour: it started away from the target and settled on it
    d = STANDOFF - ranges
    windows = d[: len(d) // 100 * 100].reshape(-1, 100)
    amplitude = np.ptp(windows, axis=1) / 2
    assert amplitude[1] < 0.6 * TARGET, amplitude
    assert np.all(np.abs(amplitude[-5:] / TARGET - 1) < 0.02), amplitude[-5:]
    # on an AC amplitude that drives a real oscillation (not 0, not the limit)
    assert 50.0 < ac_values[-1] < 1700.0
