"""The device node under faults, over real DDS: start-up failures, Ctrl-C at
any moment, a stall (SIGSTOP/SIGCONT), a second device on the same topics,
sim_time with no /clock. The node runs as its own process; the test's probe
is another DDS participant."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import Range

from .conftest import FIRST_READING_TIMEOUT, VENV_BIN
from .test_sim_node import wait_readings

pytestmark = pytest.mark.ros

MS = 1_000_000   # ns
#: the line rclpy prints when a node logs after its context was shut down
ROSOUT_NOISE = "Failed to publish log message to rosout"


def run_to_exit(params: dict, tmp_path: Path, timeout: float = 120.0,
                env: dict | None = None) -> tuple[int, list[str]]:
    """Run the node with ``params`` until it exits by itself; (code, output lines)."""
    cmd = [str(VENV_BIN / "mcdea_sim_node"), "--ros-args"]
    for key, value in params.items():
        cmd += ["-p", f"{key}:={value}"]
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})}, cwd=tmp_path)
    return proc.returncode, (proc.stdout + proc.stderr).splitlines()


def _problems(lines: list[str]) -> list[str]:
    """The lines that are not the node's INFO log."""
    return [line for line in lines if not line.startswith("[INFO]")]


NO_EQUILIBRIUM = "effects: {gent: {}, magnets: {}, maxwell: {}}\ndevice: {prestretch: 10.0}\n"
ALIAS_BOMB = ("effects: {gent: {}}\nanchors:\n" + "".join(
    f"  a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 10) if k else ', '.join(['1'] * 10)}]\n"
    for k in range(9)) + "device: {mass: *a8}\n")


START_UP_FAILURES = ["missing_dir", "non_empty_dir", "not_a_bag_overwrite", "existing_mcap",
                     "no_equilibrium", "alias_bomb", "clock_conflict", "status_period", "limits"]


@pytest.mark.parametrize("case", START_UP_FAILURES)
def test_start_up_failures_are_one_line_and_exit_2(ros_domain, tmp_path, case):
    """A record_path in a missing or non-empty directory (with
    record_overwrite too, when it holds more than a bag), an existing
    recording without record_overwrite, a scene with no static equilibrium,
    a 330-byte alias bomb, use_sim_time with free_run, a status period of
    1 ms, v_max below v_min: one line, exit code 2, no traceback, nothing
    created or changed, no rosout noise."""
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    (tmp_path / "old.mcap").write_bytes(b"an old recording")
    scene = tmp_path / "scene.yaml"
    scene.write_text(NO_EQUILIBRIUM if case == "no_equilibrium" else ALIAS_BOMB)
    params = {"missing_dir": {"record_path": str(tmp_path / "nodir" / "run.mcap")},
              "non_empty_dir": {"record_path": str(tmp_path / "full")},
              "not_a_bag_overwrite": {"record_path": str(tmp_path / "full"),
                                      "record_overwrite": "true"},
              "existing_mcap": {"record_path": str(tmp_path / "old.mcap")},
              "no_equilibrium": {"scene": str(scene)},
              "alias_bomb": {"scene": str(scene)},
              "clock_conflict": {"use_sim_time": "true", "clock_mode": "free_run"},
              "status_period": {"status_period": "0.001"},
              "limits": {"v_min": "100.0", "v_max": "50.0"}}[case]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code, lines = run_to_exit(params, tmp_path)
    problems = _problems(lines)
    assert code == 2, lines
    assert len(problems) == 1 and problems[0].startswith("error: "), lines
    expected = {"missing_dir": "does not exist", "non_empty_dir": "not an empty directory",
                "not_a_bag_overwrite": "never replaced", "existing_mcap": "record_overwrite:=true",
                "no_equilibrium": "device.prestretch = 10.0", "alias_bomb": "aliases expanded",
                "clock_conflict": "contradict", "status_period": "at least 0.5 s",
                "limits": "v_max = 50.0 must be a finite number above v_min = 100.0"}
    assert expected[case] in problems[0], problems
    assert len(problems[0]) < 400
    assert sorted(p.name for p in tmp_path.rglob("*") if p.name != "ros_log"
                  and "ros_log" not in p.parts) == [n for n in before if n != "ros_log"]
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"
    assert (tmp_path / "old.mcap").read_bytes() == b"an old recording"


def test_ctrl_c_while_compiling_exits_cleanly(nodes, tmp_path, monkeypatch):
    """SIGINT while the node compiles its kernels (a fresh kernel cache):
    exit code 0, one line saying so, no traceback, no half-written
    recording."""
    monkeypatch.setenv("MCDEA_SIM_KERNEL_CACHE", str(tmp_path / "kernel_cache"))
    record = tmp_path / "run.mcap"
    proc = nodes.start("mcdea_sim_node", {"record_path": str(record)})
    log = nodes.procs[-1][2]
    end = time.monotonic() + FIRST_READING_TIMEOUT
    while "compiling..." not in log.read_text():
        assert proc.poll() is None and time.monotonic() < end, nodes.logs()
        time.sleep(0.05)
    time.sleep(0.5)
    assert "ready" not in log.read_text(), "compiled too fast to interrupt it"
    proc.send_signal(signal.SIGINT)
    code = proc.wait(30)
    text = log.read_text()
    assert code == 0, text
    assert "interrupted while starting" in text and "Traceback" not in text, text
    assert ROSOUT_NOISE not in text
    assert not record.exists()


def test_ctrl_c_when_running_closes_the_recording_quietly(nodes, probe, tmp_path):
    """SIGINT while running: the recording is closed (an indexed file the
    mcap reader opens) and no log line goes to a dead rosout."""
    from mcap.reader import make_reader
    laser_I = probe.ranges("laser_I/range")
    record = tmp_path / "run.mcap"
    proc = nodes.start("mcdea_sim_node", {"record_path": str(record)})
    wait_readings(probe, nodes, laser_I, n=500)
    assert nodes.stop(proc) == 0
    text = nodes.logs()
    assert "recording closed" in text and ROSOUT_NOISE not in text and "Traceback" not in text, text
    with open(record, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 1000


def test_realtime_relocks_to_the_clock_after_a_stall(nodes, probe, tmp_path):
    """SIGSTOP for 3 s, then SIGCONT: one slip counted in the diagnostics
    (with the time skipped), and the stamps are on ROS time again, within a
    tick, instead of 3 s behind for good; the stamps stay on the 1 ms grid
    and never go backwards. In the recording (read with mcap_ros2), header
    stamp minus log time (simulation time) steps up by the slip, once."""
    received: list[tuple[int, int]] = []   # (receive ROS time, stamp), ns
    clock = probe.node.get_clock()

    def on_range(msg: Range) -> None:
        received.append((clock.now().nanoseconds,
                         msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))
    from mcdea_ros.ros_interface import qos_profile
    from mcdea_sim.interface import READING_SUBSCRIPTION_QOS
    probe.node.create_subscription(Range, "laser_I/range", on_range, qos_profile(READING_SUBSCRIPTION_QOS))
    record = tmp_path / "stall.mcap"
    proc = nodes.start("mcdea_sim_node", {"diagnostics_period": 0.2, "record_path": str(record)})
    probe.spin_until(lambda: len(received) > 0, FIRST_READING_TIMEOUT, "readings", nodes)
    probe.spin_for(1.0)
    received.clear()
    probe.spin_for(2.0)
    before = np.array(received)
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        probe.spin_for(3.0)
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    probe.spin_for(2.0)          # the node notices and skips ahead
    mark = len(received)
    node_lags = []               # the node's own: ROS time now minus the newest stamp
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        probe.spin_for(0.2)
        node_lags.append(float(probe.diag_of("/mcdea_sim_node")["stamp_lag_ms"]))
    after = np.array(received[mark:])
    lag_before = np.median(before[:, 0] - before[:, 1]) / 1e9
    lag_after = np.median(after[:, 0] - after[:, 1]) / 1e9
    assert len(after) > 1000, len(after)
    # without the re-lock both stay at the stall, 3 s; a quiet machine gives
    # a few ms; the bounds leave room for a loaded one (load 10: 18 -> 53 ms
    # at the probe, which is itself late)
    print(f"stamp lag: node {np.median(node_lags):.2f} ms after; probe {lag_before * 1e3:.1f} -> {lag_after * 1e3:.1f} ms")
    assert np.median(node_lags) < 50.0, node_lags
    assert lag_after < lag_before + 0.1, (lag_before, lag_after)
    stamps = np.array([s for _, s in received])
    assert np.all(stamps % MS == 0) and np.all(np.diff(stamps) > 0)
    gap = np.diff(stamps).max() / 1e9
    assert 2.5 < gap < 3.6, gap      # the skipped span is a gap in the stamps
    probe.spin_until(lambda: float((probe.diag_of("/mcdea_sim_node") or {}).get(
        "slipped_time", "0")) > 2.5, 10.0, "the slip in the diagnostics", nodes)
    diag = probe.diag_of("/mcdea_sim_node")
    assert int(diag["slips"]) >= 1 and 2.5 < float(diag["slipped_time"]) < 3.6, diag
    # WARN from the first status that counts the stall's slip; once the node
    # keeps up again it clears within SLIP_WARN_HOLD (the counters keep it)
    from mcdea_ros.sim_node import SLIP_WARN_HOLD
    ours = [d for d in probe.diag_history if d["_name"].startswith("/mcdea_sim_node:")]
    first = next(d for d in ours if float(d["slipped_time"]) > 2.5)
    assert first["_level"] == 1 and "cannot keep up" in first["_message"], first
    probe.spin_until(lambda: probe.diag_of("/mcdea_sim_node")["_message"] == "running",
                     SLIP_WARN_HOLD + 5.0, "the WARN to clear", nodes)
    calm = next(d for d in probe.diag_history if d["_name"] == first["_name"]
                and d["_received"] > first["_received"] and d["_message"] == "running")
    assert calm["_level"] == 0 and calm["slips"] == diag["slips"], calm
    assert calm["_received"] - first["_received"] >= SLIP_WARN_HOLD - 0.5
    assert nodes.stop(proc) == 0
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(record, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        offsets = np.array([msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                            - message.log_time for _, _, message, msg
                            in reader.iter_decoded_messages(topics=["/laser_I/range"])])
    steps = np.flatnonzero(np.diff(offsets))
    assert len(steps) == int(diag["slips"]), steps
    assert 2.5 < (offsets[-1] - offsets[0]) / 1e9 < 3.6


def test_a_second_device_on_the_same_topics_is_reported(nodes, probe):
    """Two device nodes in one namespace: each sees the other publisher on
    its laser topics and says so at WARN, in the log and the diagnostics."""
    laser_I = probe.ranges("laser_I/range")
    params = {"diagnostics_period": 0.2}
    nodes.start("mcdea_sim_node", params)
    wait_readings(probe, nodes, laser_I)
    probe.spin_until(lambda: probe.diag_of("/mcdea_sim_node") is not None, 10.0, "diagnostics",
                     nodes)
    alone = probe.diag_of("/mcdea_sim_node")
    assert alone["_level"] == 0 and alone["other_publishers"] == "0", alone
    nodes.start("mcdea_sim_node", params)
    probe.spin_until(lambda: probe.diag_of("/mcdea_sim_node")["other_publishers"] == "1"
                     and "another publisher" in probe.diag_of("/mcdea_sim_node")["_message"],
                     FIRST_READING_TIMEOUT, "the second device in the diagnostics", nodes)
    assert probe.diag_of("/mcdea_sim_node")["_level"] == 1   # WARN
    end = time.monotonic() + 20.0
    while time.monotonic() < end:
        logs = [log.read_text() for _, _, log in nodes.procs]
        if all("2 publishers on /laser_I/range" in text for text in logs):
            break
        probe.spin_for(0.2)
    for text in logs:
        warn = [line for line in text.splitlines() if "2 publishers on /laser_I/range" in line]
        assert warn and warn[0].startswith("[WARN]"), text


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_sim_time_without_clock_waits_without_spinning(nodes, probe):
    """use_sim_time with nobody publishing /clock: the node waits (WARN
    'waiting for /clock' in the diagnostics) using a few percent of a core,
    not a quarter of one."""
    proc = nodes.start("mcdea_sim_node", {"use_sim_time": "true"})
    log = nodes.procs[-1][2]
    end = time.monotonic() + FIRST_READING_TIMEOUT
    while "ready" not in log.read_text():
        assert proc.poll() is None and time.monotonic() < end, nodes.logs()
        time.sleep(0.1)
    probe.spin_until(lambda: probe.diag_of("/mcdea_sim_node") is not None, 10.0, "diagnostics",
                     nodes)
    assert probe.diag_of("/mcdea_sim_node")["_message"] == "waiting for /clock"
    cpu0, wall0 = _cpu_seconds(proc.pid), time.monotonic()
    probe.spin_for(4.0)
    share = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
    assert share < 0.08, f"{share:.1%} of a core while waiting for /clock"


def test_run_script_shows_the_device_working(ros_domain, tmp_path):
    """``scripts/run.sh`` (the README's first command): the device driven by
    the drive node on case (a), a status line every STATUS_PERIOD s with the
    simulation time, the real-time factor, readings, commands and the
    displacements, until Ctrl-C (SIGINT to the whole process group, as a
    terminal sends it): exit 0, no traceback, no process left behind."""
    import re
    root = Path(__file__).resolve().parents[2]
    log = tmp_path / "run.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(["bash", str(root / "scripts" / "run.sh")], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "RUN_SKIP_SETUP": "1", "STATUS_PERIOD": "1.0"})
    pattern = re.compile(r"t = ([\d.]+) s, ([\d.]+)x real time, (\d+) readings per laser, "
                         r"commands (\d+) received / (\d+) accepted, (\d+) waveforms applied .* "
                         r"d_I = ([+-][\d.]+) mm "
                         r"\(([+-][\d.]+) \.\. ([+-][\d.]+)\)")
    try:
        end = time.monotonic() + FIRST_READING_TIMEOUT + 30
        while time.monotonic() < end:
            lines = [m for m in map(pattern.search, log.read_text().splitlines()) if m]
            if len(lines) >= 5:
                break
            assert proc.poll() is None, log.read_text()
            time.sleep(0.2)
        else:
            raise AssertionError(log.read_text())
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(30)
    text = log.read_text()
    assert code == 0, text
    assert "Traceback" not in text and ROSOUT_NOISE not in text, text
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)          # nothing of the script's group is left
    times = [float(m.group(1)) for m in lines]
    assert np.all(np.diff(times) > 0)
    last = lines[-1]
    assert 0.8 < float(last.group(2)) < 1.2                      # realtime
    assert int(last.group(3)) >= 900 * float(last.group(1))      # 1 kHz readings
    # the drive's commands: one waveform setting per membrane (case (a): 63 Hz on I, 0 V on II)
    assert last.group(4) == last.group(5) and int(last.group(6)) == 2
    # case (a) at 63 Hz: magnet I swings by more than half a millimetre within a second
    assert float(last.group(9)) - float(last.group(8)) > 0.5, last.group(0)
