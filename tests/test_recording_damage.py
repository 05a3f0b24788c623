"""Recordings that survive anything: a corpus built here (files from our
writer and from the ``mcap`` library's ROS 2 writer), truncated at many
points, with single bytes flipped in every record kind, with a damaged
middle chunk, fuzzed. ``recover`` must keep every intact message and write
them in log-time order (checked with the ``mcap`` library's stream reader,
CRCs validated), and every reader command answers one line and exit code
2 for what it cannot read, never a traceback."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
import tracemalloc
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mcdea_sim import cli, scenes
from mcdea_sim.recording import (
    Recorder,
    RecordingError,
    compare,
    read,
    record_run,
    recover,
)

mcap_stream = pytest.importorskip("mcap.stream_reader")
from mcap.records import Channel, Message

RATE = 40_000.0
COMMANDS = [(0.0213, 0, 1200.0), (0.05, 1, 800.0), (0.0871, 0, 0.0)]
READER_COMMANDS = ("replay", "recover", "rerun-convert", "fit")


# ---- the corpus ---------------------------------------------------------------------------
def ours(path: Path, duration: float = 0.1) -> Path:
    """Our recorder, a chunk per call (inline writer, flush after every item)."""
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1.0 / RATE)
    with Recorder(path, scene, sim, background=False, flush_interval=1e-9) as rec:
        record_run(sim, duration, rec, commands=COMMANDS, chunks=12)
    return path


def foreign(path: Path, n: int = 100, laser: bool = True) -> Path:
    """``mcap_ros2``'s Writer (what ``ros2 bag record`` is built on): small
    chunks, Schema and Channel records inside them."""
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2048)
        string = w.register_msgdef("std_msgs/msg/String", "string data")
        text, _ = ts.generate_msgdef("sensor_msgs/msg/Range", ros_version=2)
        rng = w.register_msgdef("sensor_msgs/msg/Range", text)
        for k in range(n):
            ns = 1_700_000_000_000_000_000 + k * 10_000_000
            w.write_message("/chatter", string, {"data": f"hello {k}"}, log_time=ns, publish_time=ns,
                            sequence=k)
            if laser:
                for j in range(2):
                    t = ns + j * 5_000_000
                    w.write_message("/laser_I/range", rng, {
                        "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9},
                                   "frame_id": "laser_I"},
                        "radiation_type": 1, "field_of_view": 0.01, "min_range": 0.02,
                        "max_range": 0.05, "range": 0.035 + 1e-5 * k, "variance": 0.0},
                        log_time=t, publish_time=t, sequence=2 * k + j)
        w.finish()
    return path


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("corpus")
    return {"ours": ours(d / "ours.mcap"), "foreign": foreign(d / "foreign.mcap")}


# ---- reading with the mcap library ------------------------------------------------------------
def library_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    """``(topic, log time, sequence, data)`` in file order, with the ``mcap``
    library's stream reader (chunk CRCs validated); raises on damage."""
    channels, out = {}, []
    with open(path, "rb") as f:
        for record in mcap_stream.StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                out.append((channels[record.channel_id], record.log_time, record.sequence,
                            bytes(record.data)))
    return out


def top_records(data: bytes) -> list[tuple[int, int, int]]:
    """``(opcode, offset, length)`` of the top-level records of an intact file."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, length))
        pos += 9 + length
        if op == 0x02:
            break
    return out


def chunk_messages(path: Path) -> list[int]:
    """Messages per chunk, in file order, from the Message Index records
    that follow each chunk."""
    data = path.read_bytes()
    counts = []
    for op, pos, _ in top_records(data):
        if op == 0x06:
            counts.append(0)
        elif op == 0x07 and counts:
            (size,) = struct.unpack_from("<I", data, pos + 9 + 2)
            counts[-1] += size // 16
    return counts


def check_recovered(out: Path, original: list) -> list:
    """The recovered file reads with the library, is in log-time order, and
    holds only messages of the original; its messages."""
    got = library_messages(out)
    times = [m[1] for m in got]
    assert times == sorted(times), "recovered messages out of log-time order"
    assert not Counter(got) - Counter(original), "recovered a message the original does not hold"
    return got


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mcdea-sim: error:"), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err


# ---- any writer ---------------------------------------------------------------------------
def test_recover_keeps_every_message_of_another_writers_file(corpus, tmp_path, capsys):
    original = library_messages(corpus["foreign"])
    assert len(original) == 300
    code, out, _ = run_cli(capsys, "recover", corpus["foreign"], tmp_path / "r.mcap")
    assert code == 0 and "300 messages recovered" in out, out
    got = check_recovered(tmp_path / "r.mcap", original)
    assert Counter(got) == Counter(original)
    # rosbags reads the bag directory recover writes
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    assert run_cli(capsys, "recover", corpus["foreign"], tmp_path / "bagdir")[0] == 0
    with AnyReader([tmp_path / "bagdir"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        assert {c.topic: c.msgcount for c in r.connections} == {"/chatter": 100,
                                                                  "/laser_I/range": 200}


def test_foreign_files_are_read_or_refused_in_one_line(corpus, tmp_path, capsys):
    code, _, err = run_cli(capsys, "replay", corpus["foreign"], "--compare")
    assert_one_line_error(code, err, "no 'mcdea_sim' metadata")
    code, out, _ = run_cli(capsys, "rerun-convert", corpus["foreign"], tmp_path / "f.rrd")
    assert code == 0 and "200 samples" in out, out
    # /laser_I/range of another type, and a "Range" without a header
    from mcap_ros2.writer import Writer
    for name, (msgtype, msgdef, msg) in {
            "string": ("std_msgs/msg/String", "string data", {"data": "x"}),
            "headerless": ("sensor_msgs/msg/Range", "float32 range", {"range": 0.03})}.items():
        path = tmp_path / f"{name}.mcap"
        with open(path, "wb") as f:
            w = Writer(f)
            schema = w.register_msgdef(msgtype, msgdef)
            for k in range(5):
                w.write_message("/laser_I/range", schema, msg, log_time=k, publish_time=k)
            w.finish()
        code, _, err = run_cli(capsys, "rerun-convert", path, tmp_path / "x.rrd")
        assert_one_line_error(code, err, "laser")
        code, _, err = run_cli(capsys, "replay", path, "--compare")
        assert_one_line_error(code, err)
    # a bag directory whose metadata.yaml is not UTF-8
    bagdir = tmp_path / "latin"
    bagdir.mkdir()
    shutil.copy(corpus["ours"], bagdir / "latin_0.mcap")
    (bagdir / "metadata.yaml").write_bytes(b"rosbag2_bagfile_information: \xff\xfe\n")
    for argv in (("replay", bagdir, "--compare"), ("recover", bagdir, tmp_path / "l.mcap"),
                 ("rerun-convert", bagdir, tmp_path / "l.rrd")):
        code, _, err = run_cli(capsys, *argv)
        assert_one_line_error(code, err, "metadata.yaml")


# ---- truncation ---------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["ours", "foreign"])
def test_recover_after_truncation_at_many_points(corpus, tmp_path, which):
    src = corpus[which]
    data = src.read_bytes()
    original = library_messages(src)
    records = top_records(data)
    chunk_ends = [(pos + 9 + length) for op, pos, length in records if op == 0x06]
    per_chunk = chunk_messages(src)
    cuts = sorted(set(np.linspace(30, len(data) - 1, 37).astype(int).tolist()
                      + [e for e in chunk_ends] + [e + 1 for e in chunk_ends]))
    for cut in cuts:
        path = tmp_path / f"cut_{cut}.mcap"
        path.write_bytes(data[:cut])
        out = tmp_path / f"rec_{cut}.mcap"
        if cut < records[0][1] + 9 + records[0][2]:     # inside the Header record
            with pytest.raises(RecordingError, match="nothing to recover"):
                recover(path, out)
            continue
        report = recover(path, out)
        got = check_recovered(out, original)
        whole = sum(n for end, n in zip(chunk_ends, per_chunk) if end <= cut)
        # every message of every chunk that was complete before the cut
        assert len(got) >= whole, (cut, len(got), whole)
        assert report["messages"] == len(got)
        assert report["complete_input"] == (cut == len(data))
    with pytest.raises(RecordingError, match="not an MCAP"):
        (tmp_path / "tiny.mcap").write_bytes(data[:5])
        recover(tmp_path / "tiny.mcap", tmp_path / "tiny_out.mcap")


# ---- single bytes flipped in every record kind -------------------------------------------------
KINDS = {"chunk header": (0x06, "head"), "chunk body": (0x06, "body"),
         "message index": (0x07, "body"), "metadata": (0x0C, "body"), "schema": (0x03, "body"),
         "summary": (None, "summary"), "footer": (0x02, "body")}


def _flip_positions(data: bytes, kind: str, count: int = 6) -> list[int]:
    op, part = KINDS[kind]
    records = top_records(data)
    data_end = next(pos for o, pos, _ in records if o == 0x0F)
    if part == "summary":
        footer = next(pos for o, pos, _ in records if o == 0x02)
        lo, hi = data_end + 9 + 4, footer
    else:
        chosen = [(pos, length) for o, pos, length in records if o == op and pos < data_end
                  or (o == op == 0x02)]
        pos, length = chosen[len(chosen) // 2]
        if part == "head":   # times, sizes, CRC, compression of the chunk: 9 + 32 bytes
            lo, hi = pos, pos + 9 + 32
        else:
            lo, hi = pos + 9 + (40 if op == 0x06 else 0), pos + 9 + length
    return sorted(set(np.linspace(lo, hi - 1, count).astype(int).tolist()))


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("which", ["ours", "foreign"])
def test_recover_after_a_flipped_byte(corpus, tmp_path, capsys, which, kind):
    src = corpus[which]
    data = src.read_bytes()
    original = library_messages(src)
    per_chunk = chunk_messages(src)
    if kind in ("metadata", "schema") and which == "foreign":
        pytest.skip("mcap_ros2's writer writes no metadata record, and its schemas only "
                    "inside chunks (the chunk cases)")
    for pos in _flip_positions(data, kind):
        damaged = bytearray(data)
        damaged[pos] ^= 0x5A
        path = tmp_path / f"flip_{pos}.mcap"
        path.write_bytes(bytes(damaged))
        out = tmp_path / f"rec_{pos}.mcap"
        recover(path, out)
        got = check_recovered(out, original)
        # at most the one chunk the byte fell in is lost
        lost = max(per_chunk) if kind.startswith("chunk") else 0
        assert len(got) >= len(original) - lost, (kind, pos, len(got), len(original))
        for command in ("replay", "rerun-convert"):
            argv = ([command, path, "--compare"] if command == "replay"
                    else [command, path, tmp_path / "x.rrd"])
            code, _, err = run_cli(capsys, *argv)
            assert code in (0, 2) if which == "ours" or command == "rerun-convert" else code == 2, err
            if code == 2:
                assert_one_line_error(code, err)


def test_damaged_middle_chunk_loses_only_that_chunk(corpus, tmp_path, capsys):
    src = corpus["ours"]
    data = src.read_bytes()
    original = library_messages(src)
    per_chunk = chunk_messages(src)
    chunks = [(pos, length) for op, pos, length in top_records(data) if op == 0x06]
    assert len(chunks) >= 5
    # a middle chunk without commands (losing a command changes the rest of the run)
    k = next(i for i in range(2, len(chunks) - 1)
             if per_chunk[i] and _chunk_topics(src, i) == {"/laser_I/range", "/laser_II/range"})
    pos, length = chunks[k]
    damaged = bytearray(data)
    damaged[pos + 9 + length // 2] ^= 0xFF
    path = tmp_path / "middle.mcap"
    path.write_bytes(bytes(damaged))
    code, _, err = run_cli(capsys, "replay", path, "--compare")
    assert_one_line_error(code, err, "damaged", "recover")
    code, out, _ = run_cli(capsys, "recover", path, tmp_path / "fixed.mcap")
    assert code == 0 and "in 1 region(s): 1 chunks with" in out, out
    report = recover(path, tmp_path / "fixed2.mcap")
    assert report["skipped_chunks"] == 1
    assert report["skipped_messages_indexed"] == per_chunk[k]
    got = check_recovered(tmp_path / "fixed.mcap", original)
    assert len(got) == len(original) - per_chunk[k]
    # the recovered part replays bit for bit (the lost chunk's samples are just not compared)
    result = compare(read(tmp_path / "fixed.mcap"))
    assert result.identical, result.as_dict()
    assert sum(result.compared) == len(got) - 2 * len(COMMANDS)   # a voltage and an applied each


def _chunk_topics(path: Path, index: int) -> set[str]:
    """Topics of the messages in chunk ``index`` (its Message Index records)."""
    data = path.read_bytes()
    channels = {}
    with open(path, "rb") as f:
        for record in mcap_stream.StreamReader(f).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
    k, topics = -1, set()
    for op, pos, _ in top_records(data):
        if op == 0x06:
            k += 1
        elif op == 0x07 and k == index:
            cid, size = struct.unpack_from("<HI", data, pos + 9)
            if size:
                topics.add(channels[cid])
    return topics


def test_recovered_file_is_in_log_time_order_whatever_the_input_order(tmp_path):
    """Chunks written out of time order (two channels, each in its own run
    of chunks): the recovered file interleaves them by log time."""
    from mcap.writer import Writer
    path = tmp_path / "runs.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=512)
        w.start("ros2", "test")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        a = w.register_channel("/a", "cdr", sid)
        b = w.register_channel("/b", "cdr", sid)
        for cid in (a, b):
            for k in range(200):
                w.add_message(cid, log_time=k * 1000 + cid, data=b"\0\1\0\0" + bytes(12),
                              publish_time=0, sequence=k)
        w.finish()
    original = library_messages(path)
    assert [m[1] for m in original] != sorted(m[1] for m in original)
    recover(path, tmp_path / "sorted.mcap")
    got = check_recovered(tmp_path / "sorted.mcap", original)
    assert Counter(got) == Counter(original)


# ---- metadata -----------------------------------------------------------------------------------
def test_metadata_that_does_not_parse_is_unreadable_never_different(tmp_path, capsys):
    path = ours(tmp_path / "m.mcap", duration=0.02)
    data = path.read_bytes()
    _, pos, length = next(r for r in top_records(data) if r[0] == 0x0C)
    for at in range(pos + 9, pos + 9 + length, 37):
        damaged = bytearray(data)
        damaged[at] ^= 0x20
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(bytes(damaged))
        code, _, err = run_cli(capsys, "replay", bad, "--compare")
        assert_one_line_error(code, err)
        assert "unreadable" in err or "damaged" in err or "truncated" in err, err
    # metadata whose scene YAML does not parse (CRC intact): unreadable, in one line
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1.0 / RATE)
    rec = Recorder(tmp_path / "yaml.mcap", scene, sim, background=False, log_time_origin=lambda: 0)
    rec.info["scene_yaml"] = "device: [unclosed\n  - {\n"
    record_run(sim, 0.01, rec)
    rec.close()
    code, _, err = run_cli(capsys, "replay", tmp_path / "yaml.mcap", "--compare")
    assert_one_line_error(code, err, "unreadable")


# ---- the property test ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small(tmp_path_factory) -> bytes:
    return ours(tmp_path_factory.mktemp("small") / "small.mcap", duration=0.01).read_bytes()


#: the most any reader command may allocate on a fuzzed copy of the small recording, B
#: (numpy and Python allocations, tracemalloc; the file is about 40 kB)
MEMORY_BOUND = 64 << 20


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)),
                      min_size=1, max_size=6),
       cut=st.one_of(st.none(), st.floats(0, 1)))
def test_fuzzed_recordings_never_crash_a_reader(small, tmp_path, capsys, flips, cut):
    damaged = bytearray(small)
    for where, xor in flips:
        damaged[int(where * len(damaged))] ^= xor
    if cut is not None:
        damaged = damaged[:int(cut * len(damaged))]
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(bytes(damaged))
    for command in READER_COMMANDS:
        out = tmp_path / ("fuzz_out.rrd" if command == "rerun-convert" else "fuzz_out.mcap")
        if out.exists():
            out.unlink()
        argv = {"replay": ["replay", path, "--compare"], "recover": ["recover", path, out],
                "rerun-convert": ["rerun-convert", path, out],
                "fit": ["fit", path, "--params", "effects.viscosity.eta"]}[command]
        tracemalloc.start()
        try:
            code, _, err = run_cli(capsys, *argv)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert code in (0, 1, 2), (command, code)
        assert "Traceback" not in err
        if code == 2:
            assert len(err.strip().splitlines()) == 1, (command, err)
        assert peak < MEMORY_BOUND, (command, peak)
    # what mcdea_replay_node reads (no ROS here): read() and the schedule, or one error
    from mcdea_sim.recording import command_schedule
    try:
        command_schedule(read(path))
    except RecordingError as exc:
        assert "\n" not in str(exc)


# ---- run --record on a full disk -------------------------------------------------------------------
def test_run_record_on_a_full_disk_is_refused_before_the_run(tmp_path):
    """A 12 MB tmpfs in a private mount namespace (skipped where that cannot be mounted):
    the 8 s run at 40 kHz would write about 32 MB (outputs.BYTES_PER_SAMPLE): refused in
    one line before the run, nothing written (not the run's --out either)."""
    mnt, out = tmp_path / "small", tmp_path / "copied"
    mnt.mkdir()
    out.mkdir()
    if shutil.which("unshare") is None:
        pytest.skip("no unshare command")
    probe = subprocess.run(["unshare", "-r", "-m", "sh", "-c", f"mount -t tmpfs -o size=1m tmpfs {mnt}"],
                           capture_output=True, text=True, check=False)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a private namespace: {probe.stderr.strip()[:200]}")
    script = (f"mount -t tmpfs -o size=12m tmpfs {mnt} || exit 97; "
              f"{sys.executable} -m mcdea_sim.cli run paper_case_a --duration 8 "
              f"--set run.sample_rate=40000 --record {mnt / 'run.mcap'} --out {out / 'run.npz'}; "
              f"rc=$?; cp -a {mnt}/. {out}/; exit $rc")
    proc = subprocess.run(["unshare", "-r", "-m", "sh", "-c", script], capture_output=True,
                          text=True, env=os.environ.copy(), check=False, timeout=600)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "to write and" in lines[0] and "free on" in lines[0], proc.stderr
    assert list(out.iterdir()) == []              # nothing run, nothing written


def _file_size_limit(limit: int):
    """preexec_fn: writes past ``limit`` bytes fail with EFBIG (the disk
    filling up while the command writes, for any user)."""
    def apply():
        import resource
        import signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


@pytest.mark.parametrize("target", ["run.mcap", "bag"])
def test_run_record_that_fails_while_writing_leaves_nothing(tmp_path, target):
    """The space check passes, then writing fails (a 2 MB file size limit: a
    disk that fills up meanwhile): one line, exit code 2, and neither the
    recording nor a part of it is left."""
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "run", "paper_case_a",
                           "--duration", "8", "--set", "run.sample_rate=40000",
                           "--record", str(tmp_path / target)],
                          capture_output=True, text=True, check=False, timeout=600,
                          preexec_fn=_file_size_limit(2_000_000))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "writing failed (File too large); nothing written" in lines[0], lines
    assert list(tmp_path.iterdir()) == []
