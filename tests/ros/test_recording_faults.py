"""The node's recording when the disk fills up: logged once at ERROR,
``/diagnostics`` at ERROR with the count, the node keeps publishing, Ctrl-C
closes cleanly and what was written is readable (by the ``mcap`` library).

The disk is a 5 MB tmpfs mounted in a private mount namespace
(``unshare -r -m``) that only the node's process sees; where that cannot be
done the test is skipped with the reason."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
from pathlib import Path

import pytest

from mcdea_sim.recording import compare, read

from .conftest import FIRST_READING_TIMEOUT, STOP_TIMEOUT, VENV_BIN

pytestmark = pytest.mark.ros

TMPFS_SIZE = "5m"
#: the node runs in the namespace; SIGINT is passed on, and the tmpfs's files are
#: copied out before the namespace (and the tmpfs) go away
WRAPPER = r"""
mount -t tmpfs -o size={size} tmpfs "$1" || exit 97
shift
out="$1"; shift
"$@" &
pid=$!
echo $pid > "$out/node.pid"
trap 'kill -INT $pid' INT TERM
wait $pid
wait $pid
rc=$?
cp -a "$MNT"/. "$out"/
exit $rc
"""


def _can_mount(where: Path) -> str | None:
    if shutil.which("unshare") is None:
        return "no unshare command"
    proc = subprocess.run(["unshare", "-r", "-m", "sh", "-c", f"mount -t tmpfs -o size=1m tmpfs {where}"],
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return f"cannot mount a tmpfs in a private namespace: {proc.stderr.strip()[:200]}"
    return None


def test_disk_full_while_recording_is_logged_and_survived(nodes, probe, tmp_path, monkeypatch):
    mnt, out = tmp_path / "small", tmp_path / "copied"
    mnt.mkdir()
    out.mkdir()
    reason = _can_mount(mnt)
    if reason:
        pytest.skip(reason)
    monkeypatch.setenv("MNT", str(mnt))
    laser_I = probe.ranges("laser_I/range")
    wrapper = ["unshare", "-r", "-m", "sh", "-c", WRAPPER.format(size=TMPFS_SIZE), "sh",
               str(mnt), str(out)]
    cmd = wrapper + [str(VENV_BIN / "mcdea_sim_node"), "--ros-args",
                     "-p", f"record_path:={mnt / 'full.mcap'}", "-p", "internal_rate:=40000.0",
                     "-p", "sensor_rate:=1000.0", "-p", "diagnostics_period:=0.5"]
    log = tmp_path / "node.log"
    with open(log, "w") as handle:
        proc = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, env=os.environ.copy())
        nodes.procs.append(("mcdea_sim_node (5 MB disk)", proc, log))
        try:
            probe.spin_until(lambda: len(laser_I) >= 100, FIRST_READING_TIMEOUT, "readings", nodes)

            def failed():
                d = probe.diag_of("/mcdea_sim_node")
                return d is not None and d.get("record_write_error", "") != ""
            # 40 kHz is about 1.7 MB/s compressed: 5 MB fill within a few seconds
            probe.spin_until(failed, 60.0, "the recording to fail on the full disk", nodes)
            diag = probe.diag_of("/mcdea_sim_node")
            assert diag["_level"] == 2, diag            # ERROR
            assert "recording failed" in diag["_message"] and "No space left" in diag["_message"], diag
            # still publishing: 500 more readings come (on the 1 kHz grid, half a second)
            n_before = len(laser_I)
            probe.spin_until(lambda: len(laser_I) > n_before + 500, 60.0, "readings after the failure", nodes)
            dropped = int(probe.diag_of("/mcdea_sim_node")["record_dropped_samples"])
            assert dropped > 0
            # Ctrl-C to the node itself: a shell's trap relaying it was seen, beside
            # two busy loops, never to reach the node (the shell then copies the
            # tmpfs out once the node has ended)
            node_pid = int((out / "node.pid").read_text())
            os.kill(node_pid, signal.SIGINT)
            try:
                proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()   # and the node below: killing the shell alone would orphan it
            assert proc.wait() == 0, nodes.logs()
        finally:   # never leave the node behind (the fixture stops only the shell)
            pid_file = out / "node.pid"
            if pid_file.exists() and (proc.poll() is None or proc.returncode != 0):
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid_file.read_text()), signal.SIGKILL)
    text = log.read_text()
    assert "Traceback" not in text, text[-3000:]
    errors = [line for line in text.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1 and "No space left on device" in errors[0], text[-3000:]
    assert "recording closed" in text
    copied = out / "full.mcap"
    # what was written is a complete MCAP file (cut back to its last whole chunk), or
    # the complete part of one: read by someone else's reader, replayed bit for bit
    from mcap.reader import make_reader
    with open(copied, "rb") as f:
        reader = make_reader(f)
        n = sum(1 for _ in reader.iter_messages())
    assert n > 40_000
    recording = read(copied)
    assert compare(recording).identical


def test_replay_node_refuses_a_damaged_recording_in_one_line(ros_domain, tmp_path):
    from mcdea_sim import scenes
    from mcdea_sim.recording import Recorder, record_run
    scene = scenes.load("minimal")
    sim = scene.simulator(sample_period=1e-3)
    with Recorder(tmp_path / "good.mcap", scene, sim) as rec:
        record_run(sim, 0.5, rec, commands=[(0.2, 0, 100.0)])
    data = (tmp_path / "good.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    for name, needle in (("cut.mcap", "truncated"), ("junk.mcap", "not an MCAP recording")):
        proc = subprocess.run([str(VENV_BIN / "mcdea_replay_node"), "--ros-args", "-p",
                               f"bag:={tmp_path / name}"], capture_output=True, text=True,
                              env=os.environ.copy(), timeout=120, check=False)
        lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
        assert proc.returncode == 2, proc.stderr
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr, proc.stderr
