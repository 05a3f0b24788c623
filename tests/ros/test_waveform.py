"""Waveform commands over real DDS, in simulated time: the test publishes
``/clock`` and advances it only once the device has answered, so every
result is exact and the same on any machine.

- the device driven by the drive node (both with their defaults but the
  clock) records and publishes the readings of the offline run of the
  scene started where the drive took effect, and its recording replays
  bit for bit;
- bad waveform commands are refused, counted by kind, and the device goes
  on with its previous command; a frequency change is continuous; a past
  start starts at once and is counted as late."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import interface, scenes
from mcdea_sim.interface import Qos
from mcdea_sim.recording import read
from mcdea_sim.sensor import displacement_to_range
from mcdea_sim.waveforms import APPLIED_STATE_FIELDS, segment_from_state

from .conftest import FIRST_READING_TIMEOUT, VENV_BIN, Readings

pytestmark = pytest.mark.ros

MS = 1_000_000   # ns
#: simulation time 0 of the device: the first /clock, ns
ORIGIN_NS = 1_000_000_000
#: the clock advances this much at a time, ns (the device's readings answer each step)
CLOCK_STEP_NS = 10 * MS
#: what the drive node's setting of membrane I is compared over, s
COMPARED_S = 1.0
#: the device caps its adaptive step at a quarter of the sensor period outside free run
NODE_MAX_STEP = 0.25e-3
FIELD = {name: i for i, name in enumerate(APPLIED_STATE_FIELDS)}


class Lockstep:
    """The test's /clock, the device's laser I readings and applied states."""

    def __init__(self, probe, nodes) -> None:
        self.probe, self.nodes = probe, nodes
        self.pub = probe.node.create_publisher(Clock, "/clock", 10)
        self.now_ns = ORIGIN_NS
        # reliable (the device offers it): in lockstep no reading may be lost
        self.laser_I, self.laser_II = Readings(), Readings()
        for topic, out in zip(interface.READINGS, (self.laser_I, self.laser_II), strict=True):
            probe.node.create_subscription(
                Range, topic.name,
                lambda m, out=out: out.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                               float(m.range), m.header.frame_id)),
                qos_profile(Qos(reliability="reliable", depth=1000)))
        self.states: list[list[tuple[int, tuple]]] = [[], []]
        for side, topic in enumerate(interface.APPLIED_STATES):
            probe.node.create_subscription(
                JointState, topic.name,
                lambda m, s=side: self.states[s].append(
                    (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, tuple(m.position))),
                qos_profile(interface.APPLIED_STATE_QOS))

    def publish(self) -> None:
        self.pub.publish(Clock(clock=Time(sec=self.now_ns // 10**9, nanosec=self.now_ns % 10**9)))

    def start(self) -> None:
        """The first /clock, again until the device has started on it."""
        self.probe.spin_until(lambda: self.publish() or bool(self.states[0]),
                              FIRST_READING_TIMEOUT, "the device to start on /clock", self.nodes)

    def advance_to(self, t_ns: int) -> None:
        """Step the clock to ``t_ns``; after each step wait for the device's
        reading of the step before."""
        while self.now_ns < t_ns:
            self.now_ns = min(t_ns, self.now_ns + CLOCK_STEP_NS)
            self.publish()
            want = self.now_ns - MS
            self.probe.spin_until(lambda want=want: all(r and r[-1][0] >= want
                                                        for r in (self.laser_I, self.laser_II)),
                                  60.0, f"the readings up to {want} ns", self.nodes)

    def counts(self, *keys: str) -> dict[str, int]:
        values = self.probe.diag_of("/mcdea_sim_node") or {}
        return {k: int(values[k]) for k in keys if k in values}

    def wait_at_least(self, expected: dict[str, int]) -> None:
        """Wait (the clock standing) until the diagnostics show at least ``expected``."""
        def reached() -> bool:
            now = self.counts(*expected)
            return len(now) == len(expected) and all(now[k] >= v for k, v in expected.items())
        self.probe.spin_until(reached, 30.0, f"diagnostics at least {expected}", self.nodes)

    def wait_counts(self, expected: dict[str, int]) -> None:
        """Wait (the clock standing) until the diagnostics show ``expected``."""
        self.probe.spin_until(lambda: self.counts(*expected) == expected, 30.0,
                              f"diagnostics {expected}", self.nodes)


def node_scene_offline(duration: float):
    """The offline run of case (a) from rest with the device node's
    integrator (the scene's, its step capped at a quarter of the sensor
    period): the run a live device reproduces from its drive's start."""
    scene = scenes.with_overrides(scenes.load("paper_case_a"),
                                  {"initial": "rest", "integrator.max_step": NODE_MAX_STEP})
    return scene, scene.simulator(sample_period=1e-3).run(duration)


def test_the_drive_node_live_equals_the_offline_run(nodes, probe, tmp_path):
    live = tmp_path / "live.mcap"
    step = Lockstep(probe, nodes)
    sent: list[list] = [[], []]
    for side, topic in enumerate(interface.WAVEFORMS):
        probe.node.create_subscription(
            Float64MultiArray, topic.name,
            lambda m, s=side: sent[s].append(dict(zip(m.layout.dim[0].label.split(","), m.data))),
            qos_profile(interface.COMMAND_QOS))
    nodes.start("mcdea_sim_node", {"clock_mode": "sim_time", "record_path": str(live)})
    step.start()
    drive = nodes.start("mcdea_drive_node", {"use_sim_time": True})
    # the drive node sees the device's start, then names its drive's start in sim time
    while not (sent[0] and sent[1]):
        step.advance_to(step.now_ns + CLOCK_STEP_NS)
        assert step.now_ns < ORIGIN_NS + 60 * 10**9, nodes.logs()
    start = sent[0][0]["start"]
    assert sent[1][0]["start"] == start and start * 1e9 > step.now_ns - ORIGIN_NS
    # both reached the device before their start (and maybe a refresh of each)
    step.wait_at_least({"waveforms_received": 2})
    step.advance_to(ORIGIN_NS + round((start + COMPARED_S + 0.01) * 1e9))
    # the diagnostics come once a second of wall time: wait for the ones of now
    step.wait_counts({"waveforms_applied": 2, "waveforms_late": 0, "waveforms_refused": 0,
                      "command_timeouts": 0, "waveforms_pending": 0})
    assert nodes.stop(drive) == 0
    assert nodes.stop(nodes.procs[0][1]) == 0

    # both membranes took their setting at the drive's start, stamped there
    applied = [[s for s in states if s[1][FIELD["waveform"]] == 1.0] for states in step.states]
    assert [len(a) for a in applied] == [1, 1], step.states
    for a in applied:
        assert a[0][1][FIELD["time"]] == start and a[0][0] == ORIGIN_NS + round(start * 1e9)
    assert segment_from_state(applied[0][0][1]).freq == 63.0

    scene, offline = node_scene_offline(COMPARED_S)
    for side, readings in enumerate((step.laser_I, step.laser_II)):
        stamps, ranges = readings.arrays()
        t = (stamps - ORIGIN_NS) * 1e-9 - start
        keep = (t > 1e-6) & (t <= COMPARED_S + 1e-6)
        expected = displacement_to_range(offline.data[:, 1 + side], side, scene.sensor,
                                         offline.valid).astype(np.float32)
        assert keep.sum() == len(expected)
        np.testing.assert_allclose(t[keep], offline.t, atol=1e-9)
        got = ranges[keep].astype(float)
        swing = np.sqrt(np.mean((expected - expected[0]).astype(float) ** 2))
        rel = np.sqrt(np.mean((got - expected) ** 2)) / swing
        assert swing > 1e-4 and rel <= 1e-9, (side, rel)

    replay = subprocess.run([str(VENV_BIN / "mcdea-sim"), "replay", str(live), "--compare"],
                            check=False, capture_output=True, text=True, timeout=300)
    assert replay.returncode == 0 and "bit-identical" in replay.stdout, replay.stdout + replay.stderr

    # re-driven over DDS by mcdea_replay_node (the waveform commands as received, with the
    # starts they name; /clock on the recorded time line): another device records the same
    again = tmp_path / "again.mcap"
    device = nodes.start("mcdea_sim_node", {"clock_mode": "sim_time", "record_path": str(again)})
    replayer = nodes.start("mcdea_replay_node", {"bag": str(live), "publish_clock": True})
    assert replayer.wait(FIRST_READING_TIMEOUT + 60) == 0, nodes.logs()
    assert nodes.stop(device) == 0
    first, second = read(live).readings, read(again).readings
    for side in (0, 1):
        window = [(ns > round(start * 1e9)) & (ns <= round((start + COMPARED_S) * 1e9))
                  for ns, _ in (first[side], second[side])]
        assert window[0].sum() == window[1].sum() == round(COMPARED_S * 1e3)
        np.testing.assert_array_equal(first[side][0][window[0]], second[side][0][window[1]])
        np.testing.assert_array_equal(first[side][1][window[0]], second[side][1][window[1]])


def _waveform(labels: str, values) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=labels, size=len(values), stride=len(values))]
    msg.data = [float(v) for v in values]
    return msg


BAD = {  # kind: the messages of that kind sent
    "layout": [_waveform("dc,amplitude", [1.0, 2.0]), _waveform("dc,amplitude,frequency", [1.0]),
               _waveform("dc,amplitude,frequency,colour", [1, 2, 3, 4])],
    "not_finite": [_waveform("dc,amplitude,frequency", [1000.0, 100.0, math.nan]),
                   _waveform("dc,amplitude,frequency", [math.inf, 100.0, 50.0])],
    "frequency": [_waveform("dc,amplitude,frequency", [1000.0, 100.0, -3.0]),
                  _waveform("dc,amplitude,frequency", [1000.0, 100.0, 501.0])],
    "limits": [_waveform("dc,amplitude,frequency", [4900.0, 500.0, 50.0])],
}


def test_bad_waveforms_are_refused_and_changes_are_continuous(nodes, probe):
    step = Lockstep(probe, nodes)
    pubs = [probe.node.create_publisher(Float64MultiArray, t.name, qos_profile(interface.COMMAND_QOS))
            for t in interface.WAVEFORMS]
    nodes.start("mcdea_sim_node", {"clock_mode": "sim_time", "command_timeout": 0.0})
    step.start()
    step.advance_to(ORIGIN_NS + 100 * MS)
    # a setting from t = 0.2 s (waits), a frequency change at 0.4 s
    pubs[0].publish(_waveform("dc,amplitude,frequency,start", [1740.0, 1740.0, 61.5, 0.2]))
    pubs[0].publish(_waveform("dc,amplitude,frequency,start", [1740.0, 1740.0, 58.0, 0.4]))
    step.wait_counts({"waveforms_received": 2, "waveforms_pending": 2})
    step.advance_to(ORIGIN_NS + 500 * MS)
    for msgs in BAD.values():
        for msg in msgs:
            pubs[0].publish(msg)
    n_bad = sum(len(m) for m in BAD.values())
    expected = {"waveforms_refused": n_bad, **{f"waveforms_refused_{k}": len(m) for k, m in BAD.items()}}
    step.wait_counts({"waveforms_received": 2 + n_bad, **expected})
    # a start in the past: at once, counted as late
    pubs[1].publish(_waveform("dc,amplitude,frequency,start", [1000.0, 500.0, 30.0, 0.1]))
    step.wait_counts({"waveforms_late": 1})
    step.advance_to(ORIGIN_NS + 800 * MS)
    step.wait_counts({"waveforms_applied": 3, "waveforms_pending": 0})

    first, change = [s[1] for s in step.states[0] if s[1][FIELD["waveform"]] == 1.0]
    assert first[FIELD["time"]] == 0.2 and change[FIELD["time"]] == 0.4
    # the voltage at the change is the first setting's there: no jump
    before = float(segment_from_state(first).at(np.array(0.4)))
    assert abs(change[FIELD["volts"]] - before) < 1e-9
    assert change[FIELD["frequency"]] == 58.0
    (late,) = [s[1] for s in step.states[1] if s[1][FIELD["waveform"]] == 1.0]
    # at once: on the internal sample grid where the clock stood (0.5 s)
    assert late[FIELD["time"]] == pytest.approx(0.5, abs=1e-12) and late[FIELD["frequency"]] == 30.0
    # the device went on: readings on the grid to the end, the refused ones changed nothing
    stamps, _ = step.laser_I.arrays()
    assert np.all(np.diff(stamps) == MS) and stamps[-1] >= ORIGIN_NS + 799 * MS


def test_a_drive_node_on_another_clock_than_the_device_says_so(nodes, probe):
    """A device on /clock and the drive node on the wall clock: one error
    line, and no setting sent (it would start about 1.8e9 s from now)."""
    step = Lockstep(probe, nodes)
    sent = []
    probe.node.create_subscription(Float64MultiArray, interface.WAVEFORMS[0].name, sent.append,
                                   qos_profile(interface.COMMAND_QOS))
    nodes.start("mcdea_sim_node", {"clock_mode": "sim_time"})
    step.start()
    nodes.start("mcdea_drive_node")
    probe.spin_until(lambda: "on different clocks" in nodes.logs(), FIRST_READING_TIMEOUT,
                     "the drive node's error", nodes)
    assert sent == []
