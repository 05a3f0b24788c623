"""``replay --compare`` on every kind of recording the node makes: internal
rate x command rate x how the node ended, bit for bit.

The node runs as its own process in real time, the commands come over DDS
from this process's node, and the recording is read back and replayed by
the ``mcdea-sim`` command (its exit code and strict JSON). References: the
readings the node published over DDS (decimated to the sensor rate) must
be in the recording bit for bit, and the lockstep replay must reproduce
every recorded reading bit for bit with every command applied at its
recorded time. Before the replay stopped at each pending command, 40 kHz
recordings with commands compared DIFFERENT.

One case runs in the default set; the whole matrix is ``-m slow``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess

import numpy as np
import pytest
from std_msgs.msg import Float64

from mcdea_sim.recording import RecordingError, read, recover

from .conftest import FIRST_READING_TIMEOUT, STOP_TIMEOUT, VENV_BIN

pytestmark = pytest.mark.ros

SENSOR_RATE = 1000.0
#: seconds of commands after the first readings
COMMAND_SECONDS = 3.0
ENDINGS = ("sigterm", "sigint", "sigkill")


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def _replay_compare(path) -> tuple[int, dict]:
    proc = subprocess.run([str(VENV_BIN / "mcdea-sim"), "replay", str(path), "--compare", "--json"],
                          capture_output=True, text=True, env=os.environ.copy(), timeout=300,
                          check=False)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.returncode, _strict(proc.stdout)


def _record(nodes, probe, tmp_path, internal_rate: float, command_hz: float, ending: str):
    """Run the node, send commands at ``command_hz``, end it as ``ending``;
    (recording path, commands the node accepted, readings received over DDS)."""
    path = tmp_path / "node.mcap"
    laser_I = probe.ranges("laser_I/range")
    pubs = [probe.voltage_publisher("membrane_I/voltage"),
            probe.voltage_publisher("membrane_II/voltage")]
    node = nodes.start("mcdea_sim_node", {"record_path": str(path), "internal_rate": internal_rate,
                                          "sensor_rate": SENSOR_RATE, "command_timeout": 0.0,
                                          "diagnostics_period": 0.2})
    probe.spin_until(lambda: len(laser_I) >= 200 and all(p.get_subscription_count() for p in pubs),
                     FIRST_READING_TIMEOUT, "readings and the node's command subscriptions", nodes)
    sent = 0
    for k in range(round(COMMAND_SECONDS * command_hz)):
        pubs[k % 2].publish(Float64(data=1500.0 + 1000.0 * math.sin(0.7 * k)))
        sent += 1
        probe.spin_for(1.0 / command_hz)

    def accepted() -> int:
        diag = probe.diag_of("/mcdea_sim_node") or {}
        return int(diag.get("commands_accepted", -1))
    # the node's own count, once every command sent arrived (or a little later: a reliable
    # keep-last-10 queue on a loaded machine may lose some, which the node never sees)
    try:
        probe.spin_until(lambda: accepted() == sent, 5.0, "the node to count every command")
    except AssertionError:
        pass
    probe.spin_for(0.5)
    applied = accepted()
    assert applied >= 0.9 * sent, (applied, sent)
    if ending == "sigkill":
        node.send_signal(signal.SIGKILL)
        node.wait(STOP_TIMEOUT)
    else:
        node.send_signal(signal.SIGINT if ending == "sigint" else signal.SIGTERM)
        node.wait(STOP_TIMEOUT)
        assert node.returncode == 0, nodes.logs()
    return path, applied, laser_I


def _stamped_ranges(recording, side: int) -> dict[int, float]:
    """Header stamp (ns) -> range (float32) of every recorded reading of laser
    ``side`` (the stamps move with the clock after a slip; the log times do not)."""
    from mcdea_sim.recording.mcap_scan import Chunk, walk
    from mcdea_sim.recording.reader import range_layout
    cid = next(c for c, s in recording.reading_channels.items() if s == side)
    out = {}
    for chunk in walk(recording.mcap_path):
        if not isinstance(chunk, Chunk) or not len(chunk):
            continue
        rows = np.flatnonzero(chunk.channel == cid)
        if len(rows):
            layout = range_layout(chunk, rows)
            sec = chunk.field(rows, layout.fields["sec"][1], "<i4").astype(np.int64)
            stamps = sec * 1_000_000_000 + chunk.field(rows, layout.fields["nanosec"][1], "<u4")
            out.update(zip(stamps.tolist(), chunk.field(rows, layout.fields["range"][1], "<f4").tolist()))
    return out


def _check(tmp_path, path, internal_rate: float, accepted: int, laser_I, ending: str) -> None:
    if ending == "sigkill":
        with pytest.raises(RecordingError, match="truncated"):
            read(path)
        recovered = tmp_path / "recovered.mcap"
        recover(path, recovered)
        path = recovered
    recording = read(path)
    ns, _ = recording.readings[0]
    k = np.rint(ns * internal_rate / 1e9).astype(np.int64)
    np.testing.assert_array_equal(k, np.arange(1, len(k) + 1))   # every internal sample, no gap
    assert ns[-1] / 1e9 > COMMAND_SECONDS - 1.0
    applied = recording.commands_applied
    if ending == "sigkill":   # what the last chunks held is lost: most commands are kept
        assert applied >= 0.5 * accepted > 0, (applied, accepted)
    else:
        assert applied == accepted, (applied, accepted)
    # what the node published over DDS is what it recorded, matched by header stamp
    recorded = _stamped_ranges(recording, 0)
    matched = [(recorded[s], float(np.float32(r))) for s, r, _ in laser_I if s in recorded]
    assert len(matched) > 0.5 * len(laser_I) > 0
    assert all(a == b for a, b in matched)
    code, out = _replay_compare(path)
    comparison = out["comparison"]
    assert code == 0 and out["exit_code"] == 0, comparison
    assert comparison["identical"] and comparison["reproduced"], comparison
    assert comparison["commands_applied"] == applied and comparison["commands_late"] == 0
    assert comparison["compared"] == [len(ns), len(recording.readings[1][0])]
    assert comparison["max_difference_m"] == 0.0 and comparison["first_difference_s"] is None


MATRIX = [(rate, hz, ending) for rate in (1000.0, 40_000.0) for hz in (20.0, 200.0)
          for ending in ENDINGS]
DEFAULT = (40_000.0, 20.0, "sigkill")


@pytest.mark.parametrize("internal_rate,command_hz,ending", [
    pytest.param(*case, marks=() if case == DEFAULT else pytest.mark.slow,
                 id=f"{case[0]:g}Hz-{case[1]:g}Hz_commands-{case[2]}") for case in MATRIX])
def test_node_recording_replays_bit_for_bit(nodes, probe, tmp_path, internal_rate, command_hz,
                                            ending):
    path, accepted, laser_I = _record(nodes, probe, tmp_path, internal_rate, command_hz, ending)
    _check(tmp_path, path, internal_rate, accepted, laser_I, ending)
