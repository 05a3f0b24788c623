"""Recording from the device node and replaying commands over real DDS.

References: the rosbags reader (someone else's MCAP/CDR code), the readings
the node published over DDS, and the lockstep re-simulation."""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from std_msgs.msg import Float64

from mcdea_sim import scenes
from mcdea_sim.recording import Recorder, compare, read, record_run

from .conftest import FIRST_READING_TIMEOUT

pytestmark = pytest.mark.ros

rosbags = pytest.importorskip("rosbags")
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

INTERNAL = 40_000.0


def test_node_records_every_internal_sample_and_replays_bit_for_bit(nodes, probe, tmp_path):
    bag = tmp_path / "nodebag"
    laser_I = probe.ranges("laser_I/range")
    cmd = probe.voltage_publisher("membrane_I/voltage")
    started = time.time_ns()
    sim = nodes.start("mcdea_sim_node", {"record_path": str(bag), "internal_rate": INTERNAL,
                                         "sensor_rate": 1000.0})
    probe.spin_until(lambda: len(laser_I) >= 200, FIRST_READING_TIMEOUT, "readings", nodes)
    sent = [1500.0, 700.0, 2200.0]
    for volts in sent:
        cmd.publish(Float64(data=volts))
        probe.spin_for(0.3)
    assert nodes.stop(sim) == 0, nodes.logs()
    assert (bag / "metadata.yaml").is_file()

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        conns = {c.topic: c for c in reader.connections}
        commands = [reader.deserialize(raw, c.msgtype).data
                    for c, _, raw in reader.messages(connections=[conns["/membrane_I/voltage"]])]
        stamps, values, log_times = [], [], []
        for c, t_ns, raw in reader.messages(connections=[conns["/laser_I/range"]]):
            m = reader.deserialize(raw, c.msgtype)
            stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
            values.append(m.range)
            log_times.append(t_ns)
    assert commands == sent
    # ROS time as log time, as `ros2 bag record` does: the bag is dated when it was made
    assert log_times == stamps
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    start = info["starting_time"]["nanoseconds_since_epoch"]
    assert abs(start - started) < 60e9, (start, started)
    assert abs(info["duration"]["nanoseconds"] - (stamps[-1] - stamps[0])) < 0.01e9
    recording = read(bag)
    ns = recording.readings[0][0]
    k = np.rint(ns * INTERNAL / 1e9).astype(np.int64)
    np.testing.assert_array_equal(k, np.arange(1, len(k) + 1))   # lossless: every internal sample
    assert len(k) > INTERNAL * 0.5
    # what the node published over DDS (decimated to 1 kHz) is in the recording, bit for bit
    recorded = dict(zip(stamps, np.array(values, dtype=np.float32)))
    published = [(s, np.float32(r)) for s, r, _ in laser_I]
    matched = [(recorded[s], r) for s, r in published if s in recorded]
    assert len(matched) >= 0.9 * len(published) > 0
    assert all(a == b for a, b in matched)
    result = compare(recording)
    assert result.identical, result.as_dict()
    assert result.commands_applied == len(sent)


def test_replay_node_publishes_commands_with_their_timing(nodes, probe, tmp_path):
    scene = scenes.load("minimal")
    sim = scene.simulator(sample_period=1e-3)
    commands = [(0.2, 0, 100.0), (0.45, 1, 200.0), (0.7, 0, 300.0), (0.9, 1, 0.0)]
    with Recorder(tmp_path / "cmds.mcap", scene, sim) as rec:
        record_run(sim, 1.0, rec, commands=commands)
    received = []
    clock = probe.clock()
    for side, name in enumerate(("I", "II")):
        probe.node.create_subscription(
            Float64, f"membrane_{name}/voltage",
            lambda m, side=side: received.append((side, m.data, time.monotonic())), 10)
    replay = nodes.start("mcdea_replay_node", {"bag": str(tmp_path / "cmds.mcap"),
                                               "publish_clock": True})
    probe.spin_until(lambda: len(received) >= len(commands), 60.0, "replayed commands", nodes)
    assert [(s, v) for s, v, _ in received] == [(s, v) for _, s, v in commands]
    # original timing: the wall intervals between commands are the recorded ones
    wall = np.array([w for _, _, w in received])
    np.testing.assert_allclose(np.diff(wall), np.diff([t for t, _, _ in commands]), atol=0.06)
    probe.spin_until(lambda: replay.poll() is not None, 30.0, "the replay node to finish", nodes)
    assert replay.returncode == 0, nodes.logs()
    probe.spin_for(0.2)
    # /clock: the recorded sim time from clock_origin (default 1 s) on, never backwards
    origin = 1_000_000_000
    assert clock[0] == origin and np.all(np.diff(clock) >= 0)
    assert clock[-1] >= origin + 990_000_000   # the recording ends at about 1 s


def test_replay_node_redrives_the_sim_node_on_sim_time(nodes, probe, tmp_path):
    """Recorded commands, replayed with /clock into a node on sim_time that
    records again: the same commands arrive at nearly the same sim times
    (DDS jitter, not bit-identical), and the new recording replays bit for bit."""
    scene = scenes.load("paper_case_a", {"drive.I": {"kind": "constant", "value": 0.0},
                                         "drive.II": {"kind": "constant", "value": 0.0}})
    sim = scene.simulator(sample_period=1e-3)
    commands = [(0.3, 0, 1500.0), (0.6, 1, 800.0), (0.9, 0, 0.0)]
    with Recorder(tmp_path / "orig.mcap", scene, sim) as rec:
        record_run(sim, 1.2, rec, commands=commands)
    again = tmp_path / "again.mcap"
    device = nodes.start("mcdea_sim_node", {"clock_mode": "sim_time", "record_path": str(again),
                                            "sensor_rate": 1000.0, "command_timeout": 0.0})
    laser_I = probe.ranges("laser_I/range")
    # the replay lasts about 2 s: see the device's readings before it starts
    probe.spin_until(lambda: probe.node.count_publishers("laser_I/range") > 0,
                     FIRST_READING_TIMEOUT, "the device's laser publisher", nodes)
    replay = nodes.start("mcdea_replay_node", {"bag": str(tmp_path / "orig.mcap"),
                                               "publish_clock": True})
    probe.spin_until(lambda: replay.poll() is not None, FIRST_READING_TIMEOUT + 30,
                     "the replay to finish", nodes)
    assert replay.returncode == 0, nodes.logs()
    assert len(laser_I) > 0
    assert nodes.stop(device) == 0, nodes.logs()
    recording = read(again)
    rows = recording.applied
    assert [(int(s), v) for s, _, _, v, _ in rows] == [(s, v) for _, s, v in commands]
    for (t, _, _), at in zip(commands, rows[:, 1]):
        assert 0.0 <= at - t < 0.1, (at, t)   # arrives a little after its recorded time
    assert compare(recording).identical
