"""Recordings (mcdea_sim.recording) read back by readers someone else wrote
(rosbags, mcap + mcap_ros2), replayed bit for bit, recovered after SIGKILL,
and refused with a clear message when damaged."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from mcdea_sim import cli, scenes
from mcdea_sim.interface import APPLIED_STATE_TOPIC
from mcdea_sim.params import ConfigError
from mcdea_sim.recording import (
    APPLIED_TOPIC,
    Recorder,
    RecordingError,
    cdr,
    compare,
    read,
    record_run,
    recover,
)
from mcdea_sim.sensor import displacement_to_range
from mcdea_sim.simulator import Samples

rosbags = pytest.importorskip("rosbags")
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_KILTED)
RATE = 40_000.0
COMMANDS = [(0.0213, 0, 1200.0), (0.05, 1, 800.0), (0.0871, 0, 0.0), (0.1, 1, 2500.0)]
TOPICS = {"/membrane_I/voltage": "std_msgs/msg/Float64",
          "/membrane_II/voltage": "std_msgs/msg/Float64",
          "/laser_I/range": "sensor_msgs/msg/Range", "/laser_II/range": "sensor_msgs/msg/Range",
          APPLIED_TOPIC: "std_msgs/msg/Float64MultiArray",
          APPLIED_STATE_TOPIC: "std_msgs/msg/Float64MultiArray",
          "/membrane_I/waveform": "std_msgs/msg/Float64MultiArray",
          "/membrane_II/waveform": "std_msgs/msg/Float64MultiArray"}


def make_recording(path, duration=0.15, compression="zstd", scene_name="paper_case_a"):
    scene = scenes.load(scene_name)
    sim = scene.simulator(sample_period=1.0 / RATE)
    with Recorder(path, scene, sim, compression=compression) as rec:
        samples = record_run(sim, duration, rec, commands=COMMANDS)
    return scene, samples, rec


def expected_readings(scene, samples: Samples, side: int) -> np.ndarray:
    d = samples.column("d_I" if side == 0 else "d_II")
    return displacement_to_range(d, side, scene.sensor, samples.valid).astype(np.float32)


# ---- message types against rosbags' type store ------------------------------------------
@pytest.mark.parametrize("msgtype", sorted(cdr.DEFINITIONS))
def test_definitions_and_hashes_match_rosbags(msgtype):
    text, _ = TS.generate_msgdef(msgtype, ros_version=2)
    assert cdr.DEFINITIONS[msgtype] == text
    assert cdr.TYPE_HASHES[msgtype] == TS.hash_rihs01(msgtype)


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "laser_I", "laser_II", "ns/laser_II_x"])
def test_range_bytes_match_rosbags(frame_id):
    Range, Header, Time = (TS.types[t] for t in ("sensor_msgs/msg/Range", "std_msgs/msg/Header",
                                                 "builtin_interfaces/msg/Time"))
    row = cdr.range_template(frame_id, 0.001, 0.02, 0.04)
    row["sec"], row["nanosec"], row["range"] = 12, 345_678_901, 0.0314
    ours = row.tobytes()
    ref = TS.serialize_cdr(Range(Header(Time(12, 345_678_901), frame_id), 1, np.float32(0.001),
                                 np.float32(0.02), np.float32(0.04), np.float32(0.0314),
                                 np.float32(0.0)), "sensor_msgs/msg/Range")
    assert ours == bytes(ref)
    assert cdr.unpack_range(ours) == (12_345_678_901, frame_id, float(np.float32(0.0314)))


@pytest.mark.parametrize("frame_id, names", [("", []), ("membrane_I", ["waveform", "time"]),
                                             ("membrane_II", ["a", "bc", "def", "ghij"]),
                                             ("ns/membrane_I_x", ["x"] * 12)])
def test_joint_state_positions_read_from_rosbags_bytes(frame_id, names):
    """The twin's bulk reader of applied states against rosbags' serializer:
    stamp, frame id and positions, whatever the strings' padding."""
    JointState, Header, Time = (TS.types[t] for t in ("sensor_msgs/msg/JointState",
                                                      "std_msgs/msg/Header",
                                                      "builtin_interfaces/msg/Time"))
    position = np.array([1.0, 0.25, -1740.5, 61.5, np.pi, 0.0, np.inf][:max(len(names), 1)])
    msg = JointState(Header(Time(7, 123_456_789), frame_id), names, position,
                     np.array([2.0, 3.0]), np.zeros(0))
    data = bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    assert cdr.unpack_joint_state(data) == (7_123_456_789, frame_id, tuple(position))


def test_float64_and_applied_bytes_match_rosbags():
    from mcdea_sim.recording.recorder import applied_packer
    F64 = TS.types["std_msgs/msg/Float64"]
    assert cdr.pack_float64(-1234.5) == bytes(TS.serialize_cdr(F64(-1234.5), "std_msgs/msg/Float64"))
    values = (1.0, 0.123456789012345, 1500.0, 1400.0, 1.0)
    msg = TS.deserialize_cdr(applied_packer().pack(values), "std_msgs/msg/Float64MultiArray")
    assert list(msg.data) == list(values)
    assert msg.layout.dim[0].label == "side,sim_time_s,volts_received,volts_applied,accepted"
    assert msg.layout.dim[0].size == 5


# ---- independent readers ------------------------------------------------------------------
@pytest.mark.parametrize("name,compression", [("run.mcap", "zstd"), ("bagdir", "lz4"),
                                              ("plain.mcap", "none")])
def test_independent_readers(tmp_path, name, compression):
    scene, samples, rec = make_recording(tmp_path / name, compression=compression)
    n = len(samples)
    assert n == rec.samples_written and rec.dropped_samples == 0
    want_ns = np.rint(samples.t * 1e9).astype(np.int64)
    want = [expected_readings(scene, samples, side) for side in (0, 1)]
    path = tmp_path / name
    if name == "bagdir":   # rosbag2 layout: metadata.yaml + bagdir_0.mcap, readable by rosbags' Reader
        assert sorted(p.name for p in path.iterdir()) == ["bagdir_0.mcap", "metadata.yaml"]
        meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
        counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
        assert counts["/laser_I/range"] == n
        from rosbags.rosbag2 import Reader
        with Reader(path) as reader:
            assert reader.message_count == 2 * n + 2 * len(COMMANDS)
    mcap_file = path if path.suffix == ".mcap" else path / "bagdir_0.mcap"

    # rosbags (its own MCAP parser and CDR decoder)
    with AnyReader([path], default_typestore=TS) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == TOPICS
        assert conns["/laser_I/range"].msgcount == n
        assert conns["/membrane_I/voltage"].msgcount == 2
        qos = conns["/laser_II/range"].ext.offered_qos_profiles[0]
        assert qos.reliability.name.lower() == "reliable" and qos.depth == 10
        got = {t: [] for t in TOPICS}
        last = -1
        for conn, t_ns, raw in reader.messages():
            assert t_ns >= last, "messages in log-time order"
            last = t_ns
            got[conn.topic].append((t_ns, reader.deserialize(raw, conn.msgtype)))
    for side, topic in enumerate(["/laser_I/range", "/laser_II/range"]):
        times = np.array([t for t, _ in got[topic]])
        np.testing.assert_array_equal(times, want_ns)
        msgs = [m for _, m in got[topic]]
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
        np.testing.assert_array_equal(stamps, want_ns)
        values = np.array([m.range for m in msgs], dtype=np.float32)
        np.testing.assert_array_equal(values.view(np.uint32), want[side].view(np.uint32))
        assert {m.header.frame_id for m in msgs} == {("laser_I", "laser_II")[side]}
        assert msgs[0].radiation_type == 1 and msgs[0].variance == 0.0
        assert msgs[0].max_range == pytest.approx(scene.sensor.max_range)
    for side, topic in enumerate(["/membrane_I/voltage", "/membrane_II/voltage"]):
        sent = [(round(t * 1e9), v) for t, s, v in COMMANDS if s == side]
        assert [(t, m.data) for t, m in got[topic]] == sent
    applied = [list(m.data) for _, m in got[APPLIED_TOPIC]]
    assert applied == [[s, t, v, v, 1.0] for t, s, v in COMMANDS]   # float64 time exact

    # mcap's own reader with the ROS 2 decoder, CRCs checked
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        stats = summary.statistics
        assert stats.message_count == 2 * n + 2 * len(COMMANDS)
        assert stats.message_start_time == want_ns[0] and stats.message_end_time == want_ns[-1]
        by_topic = {ch.topic: ch for ch in summary.channels.values()}
        assert stats.channel_message_counts[by_topic["/laser_II/range"].id] == n
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert summary.schemas[ch.schema_id].encoding == "ros2msg"
            assert summary.schemas[ch.schema_id].name == TOPICS[ch.topic]
            assert ch.metadata["topic_type_hash"] == TS.hash_rihs01(TOPICS[ch.topic])
            assert "reliability: reliable" in ch.metadata["offered_qos_profiles"]
        values, last = [], -1
        for _, channel, message, msg in reader.iter_decoded_messages(topics=["/laser_II/range"]):
            assert message.log_time >= last
            last = message.log_time
            values.append(msg.range)
        np.testing.assert_array_equal(np.array(values, dtype=np.float32), want[1])
        meta = {m.name: m for m in reader.iter_metadata()}
        scene_back = scenes.from_mapping(yaml.safe_load(meta["mcdea_sim"].metadata["scene_yaml"]))
        assert scene_back.name == scene.name and scene_back.integrator == scene.integrator
        assert "serialized_metadata" in meta["rosbag2"].metadata


# ---- replay ----------------------------------------------------------------------------------
def test_record_replay_identical_and_other_integrator_differs(tmp_path):
    _, samples, _ = make_recording(tmp_path / "r.mcap", duration=0.2)
    recording = read(tmp_path / "r.mcap")
    same = compare(recording)
    assert same.identical and same.max_difference_m == 0.0
    assert same.compared == [len(samples), len(samples)] and same.commands_applied == len(COMMANDS)
    other = compare(recording, {"integrator.method": "dopri5"})
    assert not other.identical and other.max_difference_m > 0.0
    assert other.first_difference_s is not None and other.first_difference_s < 0.2


def test_node_like_loop_replays_bit_for_bit(tmp_path):
    """The node's pattern: many small ticks without ``exact``, commands cut in
    at the current clock time, refused commands, a background writer."""
    scene = scenes.load("paper_case_a", {"drive.I": {"kind": "constant", "value": 0.0}})
    sim = scene.simulator(sample_period=1.0 / RATE)
    rng = np.random.default_rng(7)
    parts = []
    with Recorder(tmp_path / "node.mcap", scene, sim, source="node") as rec:
        t = 0.0
        while t < 0.3:
            t += rng.uniform(0.0002, 0.003)
            if rng.random() < 0.1:
                side, volts = int(rng.integers(2)), float(rng.uniform(0, 3000))
                at = t + rng.uniform(0, 1e-3)
                s = sim.set_command(side, volts, at_time=at)
                rec.on_samples(s)
                parts.append(s)
                rec.on_command(side, at, volts, volts, True)
                if rng.random() < 0.3:
                    rec.on_command(side, at, float("nan"), None, False)   # refused: not applied
            s = sim.advance(t)
            rec.on_samples(s)
            parts.append(s)
    samples = Samples.concat(parts)
    recording = read(tmp_path / "node.mcap")
    assert len(recording.readings[0][0]) == len(samples)
    result = compare(recording)
    assert result.identical, result.as_dict()
    assert result.commands_applied == int(recording.applied[:, 4].sum()) > 3


@pytest.mark.parametrize("internal_rate", [1000.0, 40_000.0])
@pytest.mark.parametrize("command_every", [0, 5, 50], ids=["no_commands", "200Hz", "20Hz"])
def test_node_loop_with_a_step_longer_than_the_sample_period_replays(tmp_path, internal_rate,
                                                                    command_every):
    """The node's loop at its step bound (0.25 ms at 1 kHz readings) with 1 ms
    ticks and commands at the tick's time: at 40 kHz the step is longer than
    the sample period, so the replay has to advance past the last recorded
    sample and must still apply every command at its time (it once went on
    10 ms at a time past commands not yet applied: DIFFERENT)."""
    scene = scenes.load("paper_case_a", {"drive.I": {"kind": "constant", "value": 0.0},
                                         "drive.II": {"kind": "constant", "value": 0.0},
                                         "integrator.max_step": 0.25e-3})
    sim = scene.simulator(sample_period=1.0 / internal_rate)
    sent = 0
    with Recorder(tmp_path / "n.mcap", scene, sim, source="node", flush_interval=0.05) as rec:
        for tick in range(1, 1201):
            t = tick * 1e-3
            if command_every and tick % command_every == 3:
                volts = 1500.0 + 1000.0 * np.sin(0.7 * sent)
                rec.on_samples(sim.set_command(sent % 2, volts, at_time=t))
                rec.on_command(sent % 2, t, volts, volts, True)
                sent += 1
            rec.on_samples(sim.advance(t))
    result = compare(read(tmp_path / "n.mcap"))
    assert result.identical, result.as_dict()
    assert result.commands_applied == sent and result.commands_late == 0
    assert result.compared[0] >= 0.99 * 1.2 * internal_rate   # every sample compared


def test_cli_record_replay_compare(tmp_path, capsys):
    out = tmp_path / "cli.mcap"
    assert cli.main(["run", "minimal", "--duration", "0.3", "--record", str(out)]) == 0
    assert cli.main(["replay", str(out), "--compare"]) == 0
    assert "bit-identical" in capsys.readouterr().out
    assert cli.main(["replay", str(out), "--compare", "--set", "integrator.method=dopri5"]) == 1
    assert "DIFFERENT" in capsys.readouterr().out
    bagdir = tmp_path / "clibag"
    assert cli.main(["run", "minimal", "--duration", "0.1", "--record", str(bagdir)]) == 0
    assert cli.main(["replay", str(bagdir), "--compare", "--json"]) == 0
    # an existing bag directory is not overwritten
    assert cli.main(["run", "minimal", "--duration", "0.1", "--record", str(bagdir)]) == 2
    assert "exists" in capsys.readouterr().err


def test_replay_and_recover_outputs_are_never_overwritten_silently_nor_left_partial(
        tmp_path, capsys, monkeypatch):
    rec = tmp_path / "r.mcap"
    assert cli.main(["run", "minimal", "--duration", "0.1", "--record", str(rec)]) == 0
    for argv, out in ((["replay", str(rec), "--out"], tmp_path / "x.csv"),
                      (["recover", str(rec)], tmp_path / "y.mcap")):
        out.write_text("someone's file")
        capsys.readouterr()
        assert cli.main(argv + [str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "exists" in err[0] and "--force" in err[0], err
        assert out.read_text() == "someone's file"
        assert cli.main(argv + [str(out), "--force"]) == 0
        assert out.read_bytes() != b"someone's file"
    assert np.loadtxt(tmp_path / "x.csv", delimiter=",", skiprows=1).shape[1] == 7
    assert read(tmp_path / "y.mcap").topics == read(rec).topics
    # a recovery that fails half way leaves neither its output nor a temporary file, nor
    # the bag directory it made
    from mcdea_sim.recording import mcap_writer

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(mcap_writer.McapWriter, "add_records", full_disk)
    before = sorted(p.name for p in tmp_path.iterdir())
    for out in (tmp_path / "z.mcap", tmp_path / "zbag"):
        with pytest.raises(ConfigError, match="No space"):
            recover(rec, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")
    return json.loads(text, parse_constant=refuse)


def test_replay_compare_json_is_strict_and_says_the_exit_code(tmp_path, capsys):
    """A replay whose readings leave the laser's range where the recorded ones
    did not: the largest difference is no number (``null`` with the reason,
    not ``Infinity``), the verdict and the exit code are in the JSON."""
    out = tmp_path / "a.mcap"
    assert cli.main(["run", "paper_case_a", "--duration", "0.2", "--record", str(out)]) == 0
    capsys.readouterr()
    assert cli.main(["replay", str(out), "--compare", "--json"]) == 0
    same = _strict_json(capsys.readouterr().out)
    assert same["exit_code"] == 0 and same["comparison"]["identical"] and same["comparison"]["reproduced"]
    narrow = ["--set", "sensor.max_range=0.03001", "--set", "sensor.min_range=0.02999"]
    assert cli.main(["replay", str(out), "--compare", "--json", *narrow]) == 1
    other = _strict_json(capsys.readouterr().out)["comparison"]
    assert other["max_difference_m"] is None and "finite" in other["max_difference_reason"]
    assert not other["reproduced"] and sum(other["finiteness_mismatch"]) > 0
    # the tolerance does not make an out-of-range reading a small difference
    assert cli.main(["replay", str(out), "--compare", "--tolerance", "1", *narrow]) == 1
    assert "DIFFERENT" in capsys.readouterr().out


# ---- damaged input ------------------------------------------------------------------------
def _damaged(tmp_path) -> dict[str, Path]:
    make_recording(tmp_path / "good.mcap", duration=0.1)
    data = (tmp_path / "good.mcap").read_bytes()
    cases = {}
    (tmp_path / "random.mcap").write_bytes(np.random.default_rng(1).bytes(5000))
    cases["random"] = tmp_path / "random.mcap"
    (tmp_path / "empty.mcap").write_bytes(b"")
    cases["empty"] = tmp_path / "empty.mcap"
    (tmp_path / "half.mcap").write_bytes(data[:len(data) // 2])
    cases["truncated"] = tmp_path / "half.mcap"
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF      # inside the compressed chunk
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    cases["flipped"] = tmp_path / "flipped.mcap"
    (tmp_path / "nodir").mkdir()
    cases["empty_dir"] = tmp_path / "nodir"
    cases["missing"] = tmp_path / "does_not_exist.mcap"
    return cases


def test_damaged_input_clear_error(tmp_path, capsys):
    for what, path in _damaged(tmp_path).items():
        with pytest.raises(RecordingError) as err:
            read(path)
        assert str(path.name) in str(err.value), what
        assert cli.main(["replay", str(path), "--compare"]) == 2, what
        msg = capsys.readouterr().err
        assert msg.startswith("mcdea-sim: error:") and "Traceback" not in msg, (what, msg)
    with pytest.raises(RecordingError, match="truncated"):
        read(tmp_path / "half.mcap")


def test_damaged_input_cli_process(tmp_path):
    """The installed command: exit code 2, one clear line, no traceback."""
    path = _damaged(tmp_path)["truncated"]
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "replay", str(path), "--compare"],
                          check=False, capture_output=True, text=True, env=os.environ.copy(),
                          timeout=120)
    assert proc.returncode == 2
    assert "truncated" in proc.stderr and "mcdea-sim recover" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


# ---- crash safety ---------------------------------------------------------------------------
RECORDER_SCRIPT = textwrap.dedent("""
    import math, sys
    from mcdea_sim import scenes
    from mcdea_sim.pacing import run_paced
    from mcdea_sim.recording import Recorder
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1.0 / 40000.0)
    sim.advance(0.001)       # compile before the clock starts
    sim = scene.simulator(sample_period=1.0 / 40000.0)
    rec = Recorder(sys.argv[1], scene, sim)
    last_report = [0.0]

    def sink(samples):
        rec.on_samples(samples)
        if sim.t - last_report[0] >= 0.05:
            print(f"{sim.t:.6f} {rec.samples_written}", flush=True)
            last_report[0] = sim.t

    run_paced(sim, math.inf, sink, publish_period=0.001)   # the node's realtime loop, until killed
""")


def test_sigkill_while_recording_recovers_up_to_last_chunk(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", RECORDER_SCRIPT, str(path)],
                            stdout=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        reports = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            reports.append(float(line.split()[0]))
            if reports[-1] >= 2.5:
                break
        assert reports and reports[-1] >= 2.5, f"the recorder did not run: {reports[-3:]}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    t_kill = reports[-1]
    with pytest.raises(RecordingError, match="truncated"):
        read(path)
    info = recover(path, tmp_path / "recovered.mcap")
    assert not info["complete_input"]
    recording = read(tmp_path / "recovered.mcap")
    for side in (0, 1):
        ns, _ = recording.readings[side]
        k = np.rint(ns * RATE / 1e9).astype(np.int64)
        # every sample from the first on, no gap, and at most about 1 s lost
        np.testing.assert_array_equal(k, np.arange(1, len(k) + 1))
        assert ns[-1] / 1e9 >= t_kill - 1.0, (ns[-1] / 1e9, t_kill)
    # the recovered readings are what the simulation produced: the replay is bit-identical
    assert compare(recording).identical
    with AnyReader([tmp_path / "recovered.mcap"], default_typestore=TS) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/laser_I/range"] == len(recording.readings[0][0])


def test_recover_into_bag_directory(tmp_path, capsys):
    make_recording(tmp_path / "good.mcap", duration=0.05)
    data = (tmp_path / "good.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:-200])     # footer and summary gone
    assert cli.main(["recover", str(tmp_path / "cut.mcap"), str(tmp_path / "fixed")]) == 0
    with AnyReader([tmp_path / "fixed"], default_typestore=TS) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/laser_I/range"] == read(tmp_path / "good.mcap").topics["/laser_I/range"][1]


# ---- counters written from one thread each --------------------------------------------------
def test_dropped_samples_are_counted_by_one_thread_each(tmp_path):
    """The caller drops samples while the writer is ``max_backlog`` behind, the
    writer drops what was queued when writing fails (disk full): each counter
    must be changed by one thread only (``+=`` from two threads can lose an
    update), and every offered sample is either written or counted dropped."""
    writers: dict[str, set[int]] = {}

    class Spied(Recorder):
        def __setattr__(self, name, value):
            if "dropped" in name and value:   # a count, not the zero it starts at
                writers.setdefault(name, set()).add(threading.get_ident())
            super().__setattr__(name, value)

    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1.0 / RATE)
    rec = Spied(tmp_path / "full.mcap", scene, sim, max_backlog=40)
    write = rec._write_samples
    calls = []

    def fails_after_three(*args):
        calls.append(1)
        if len(calls) > 3:
            raise OSError(28, "No space left on device")
        write(*args)

    rec._write_samples = fails_after_three
    data = np.zeros((7, 7))
    data[:, 0] = np.arange(7)
    offered = 0
    deadline = time.monotonic() + 30.0
    while (len(calls) <= 3 or rec.error is None) and time.monotonic() < deadline:
        rec.on_samples(Samples(data, np.ones(7, bool)))
        offered += 7
    for _ in range(200):   # after the failure: dropped by the caller
        rec.on_samples(Samples(data, np.ones(7, bool)))
        offered += 7
    with pytest.raises(RecordingError, match="No space left"):
        rec.close()
    assert rec.error is not None and rec.samples_written > 0
    assert rec.samples_written + rec.dropped_samples == offered
    assert all(len(threads) == 1 for threads in writers.values()), writers
