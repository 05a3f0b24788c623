"""The twin node over real DDS: the device node (with a scheduled change of
its viscosity), the drive node and the twin node each in its own process;
the test reads the twin's estimates, predictions and /diagnostics as any
subscriber would. Bad input: a wrong namespace, NaN readings, a parameter
that is not a field."""

from __future__ import annotations

import dataclasses
import subprocess
import time

import numpy as np
import pytest
from sensor_msgs.msg import Range
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import interface, scenes
from mcdea_sim.interface import READING_QOS

from .conftest import FIRST_READING_TIMEOUT, VENV_BIN

pytestmark = pytest.mark.ros

#: the device: the shipped case (a) scene's viscosity and gap, the viscosity then stepped by 15 %
_CASE_A = scenes.load("paper_case_a")
ETA = next(e.params.eta for e in _CASE_A.effects if e.name == "viscosity")
GAP = _CASE_A.device.gap
NEW_ETA = round(1.15 * ETA, 6)
#: device sim time of the viscosity step (the device starts when it is ready)
CHANGE_AT = 20.0


def twin_status(probe) -> dict | None:
    return probe.diag_of("/twin/mcdea_twin_node")


#: the commands the test sends: a new voltage on each membrane every STEP_S
#: (the magnets ring down after each: the damping shows; the rest
#: positions show the gap), the first after REST_S at rest
STEPS_I = (2000.0, 600.0, 1800.0, 0.0, 2500.0, 1200.0)
STEPS_II = (0.0, 1500.0, 0.0, 800.0, 0.0, 2000.0)
STEP_S = 0.4
REST_S = 2.0
#: the device is stepped one twin update period at a time (ticks of 1 ms)
UPDATE_TICKS = 50
#: the twin waits this long (device time) for a window's readings: two steps,
#: so each update takes readings of a step the twin has had whole for a step;
#: half a sample period less, so that the reading that makes an update due
#: is not one float rounding away from the bound
LATENCY = 2 * UPDATE_TICKS * 1e-3 - 0.5e-3
#: device time run after the viscosity step, s
AFTER_S = 15.0
#: the twin's parameters in the lockstep: its clock is the test's (standing)
#: /clock, so only readings move it; its filter settings are the node's defaults
TWIN_PARAMS = {"use_sim_time": True, "latency": LATENCY, "model_error_std": 0.0,
               "diagnostics_period": 0.05}


def twin_offline(readings, applied, steps):
    """The twin node's filter run here, as the node runs it in the lockstep:
    per step, the readings of the step and the commands the device applied
    before it (at their applied times), then every update that is due
    (mcdea_ros.twin_node's rule: a reading past the window's end plus
    ``latency``), the applied commands exact (held from their effect
    times). ``readings``: per laser ``(stamp_ns, range)``; ``applied``:
    ``(stamp_ns, side, volts)``; ``steps``: the stamp each step ended at, ns.
    Returns ``(stamp_s, innovation_ratio, level, mean..., std...)`` per update
    and ``(level, message)`` per update."""
    from mcdea_ros.twin_node import NODE_DEFAULTS
    from mcdea_sim.studies.twin import Twin, TwinSettings, parse_keys
    scene = scenes.load("paper_case_a", {"drive.I": {"kind": "constant", "value": 0.0},
                                         "drive.II": {"kind": "constant", "value": 0.0}})
    keys = parse_keys("device.gap,effects.viscosity.eta")
    values = {**{f.name: f.default for f in dataclasses.fields(TwinSettings)},
              **NODE_DEFAULTS, "model_error_std": 0.0}
    settings = TwinSettings.from_mapping(values, "parameter")
    twin = Twin(scene, keys, settings, walk={}, sample_period=1e-3)
    period, update_ns = settings.update_period, round(settings.update_period * 1e9)
    origin = min(r[0][0] for r in readings if r) - update_ns
    rows, messages, done = [], [], [0, 0]
    pending = sorted(applied)
    previous = -1
    for end in steps:
        for side, got in enumerate(readings):
            new = [r for r in got[done[side]:] if r[0] <= end]
            done[side] += len(new)
            if new:
                stamps = np.array([r[0] for r in new], dtype=np.int64)
                twin.add_readings((stamps - origin) * 1e-9, side, np.array([r[1] for r in new]))
        while pending and pending[0][0] <= previous + 1000:   # stamp_s: float s
            ns, side, volts = pending.pop(0)
            t = (ns - origin) * 1e-9
            if twin.counts["updates"] == 0:   # in force when the twin starts
                t = max(t, twin.t)
            twin.add_command(t, side, volts, exact=True)
        previous = end
        while twin.newest_reading >= twin.t + period + LATENCY:
            assert twin.newest_reading - LATENCY - (twin.t + period) <= period   # caught up
            last = twin.update(twin.t + period)
            messages.append((last.level, last.message))
            rows.append([(origin + round(last.t * 1e9)) * 1e-9, last.window_ratio,
                         float(last.level), *[v for m, sd in zip(last.mean, last.std)
                                              for v in (float(m), float(sd))]])
    return np.array(rows), messages


def updates_due(first_ns: int, end_ns: int) -> int:
    """Updates the twin has made once it has every reading up to ``end_ns``:
    its time 0 is one update period before the first reading, and the
    update of ``(t - period, t]`` is due at a reading of ``t + latency``."""
    period_ns, latency_ns = UPDATE_TICKS * 1_000_000, round(LATENCY * 1e9)
    return max(0, (end_ns - (first_ns - period_ns) - latency_ns) // period_ns)


def handshake(probe, lockstep, nodes) -> int:
    """Until the twin has one: 0 V on membrane I at t = 0, where it stands
    at 0 V (the device's motion does not change; the twin holds a command
    from before its first reading from its start), each answered by the device's
    applied_command, which the twin counts. Once it has one, the device's
    publishers have matched the twin's subscriptions (one discovery of both
    processes), so the twin has every reading from the first step on: the
    same run every time. The applied commands the twin has counted."""
    def received() -> int:
        return int((twin_status(probe) or {}).get("applied_received", 0))

    def twin_statuses() -> int:
        return sum(h["_name"].startswith("/twin/") for h in probe.diag_history)
    while received() == 0:
        assert len(lockstep.applied) < 600, "the twin took no applied_command"
        entry = lockstep.command(0, 0.0)
        assert entry[1] == lockstep.ORIGIN_NS * 1e-9 and entry[3] == 0.0, entry
        n = twin_statuses()
        lockstep.wait(lambda n=n: twin_statuses() >= n + 2, "the twin's diagnostics")
    return received()


def join_twin(probe, lockstep, nodes) -> list[int]:
    """Step the device one sample at a time until the twin has a reading of
    each laser (its best-effort subscriptions match the device's publishers
    some time after both exist, and no event here says when): after each
    step, wait for two of the twin's diagnostics messages; the stamp of the
    first reading it has of each laser, ns (from its counters: none is lost
    once matched, which its counters check at the end)."""
    def twin_counts() -> list[tuple[int, int]]:
        return [(int(h["readings_received_I"]), int(h["readings_received_II"]))
                for h in probe.diag_history if h["_name"].startswith("/twin/")]
    while True:
        lockstep.step(1)
        n = len(twin_counts())
        lockstep.wait(lambda n=n: len(twin_counts()) >= n + 2, "the twin's diagnostics")
        counts = twin_counts()[-1]
        if min(counts) > 0:
            break
        assert lockstep.steps < 1000, f"the twin got no reading in {lockstep.steps} steps"
    return [got[len(got) - c][0] for got, c in zip(lockstep.readings, counts, strict=True)]


def test_the_twin_follows_a_device_whose_viscosity_steps(nodes, probe, lockstep):
    """The device's viscosity steps 15 % at its sim time CHANGE_AT: the twin,
    which knows nothing of it, tracks the device before the step (status
    OK, estimates at the device's values), says WARN naming the viscosity
    within a few seconds of it, and then estimates the new value.

    In lockstep: the device paused on sim_time, stepped one update period
    at a time (each step waited for: every reading here, the twin's update
    of it); commands sent while it stands, taken by the twin from the
    device's applied_command (its command topics are remapped away, so no
    command is timed by when it came); the twin on the test's /clock, which
    stands, so only readings move it. Every estimate, level and innovation
    ratio is then the same on any machine: the filter run here on the same
    readings and applied commands gives them."""
    rows, label = [], []
    probe.node.create_subscription(
        Float64MultiArray, "/twin/estimates",
        lambda m: (rows.append(list(m.data)), label.append(m.layout.dim[0].label)), 50)
    # the device first, paused at t = 0 (its first sample, if any, went out
    # before the twin was there), then the twin, then a handshake
    lockstep.start({"noise_std": 2e-6,
                    "set": f'"changes=[{{at: {CHANGE_AT}, set: {{effects.viscosity.eta: {NEW_ETA}}}}}]"'})
    predicted = []   # after the lockstep's start (it waits for a publisher of each /range here)
    probe.node.create_subscription(Range, "/twin/predicted/laser_I/range",
                                   lambda m: predicted.append(m), 50)
    nodes.start("mcdea_twin_node", TWIN_PARAMS, namespace="/twin", extra_args=[
        "-r", "/membrane_I/voltage:=/twin_unheard/membrane_I/voltage",
        "-r", "/membrane_II/voltage:=/twin_unheard/membrane_II/voltage"])
    probe.spin_until(lambda: twin_status(probe) is not None, FIRST_READING_TIMEOUT,
                     "the twin's diagnostics", nodes)
    handshakes = handshake(probe, lockstep, nodes)
    firsts = join_twin(probe, lockstep, nodes)
    joined_ns = lockstep.readings[0][-1][0]
    steps = []
    total = round((CHANGE_AT + AFTER_S) / (UPDATE_TICKS * 1e-3))
    every = round(STEP_S / (UPDATE_TICKS * 1e-3))
    first = round(REST_S / (UPDATE_TICKS * 1e-3))
    commands = 0
    for k in range(total):
        if k >= first and (k - first) % every == 0:
            for side, values in enumerate((STEPS_I, STEPS_II)):
                lockstep.command(side, values[commands % len(values)])
            commands += 1
        lockstep.step(UPDATE_TICKS)
        # where it stands (a step's float target may take a sample more or less)
        steps.append(lockstep.readings[0][-1][0])
        assert abs(steps[-1] - (joined_ns + (k + 1) * UPDATE_TICKS * 1_000_000)) <= 1_000_000
        # the twin's updates so far (one per step once it runs), waited for
        want = updates_due(min(firsts), steps[-1])
        try:
            lockstep.wait(lambda want=want: len(rows) >= want, f"the twin's update {want}")
        except AssertionError as exc:
            raise AssertionError(f"{exc}\ntwin: {twin_status(probe)}; device published "
                                 f"{lockstep.published}, firsts {firsts}") from None
        assert len(rows) == want, (len(rows), want)
    last_step = lockstep.steps
    # the twin's counters of the last step: every reading from its first
    want = [sum(r[0] >= f for r in got) for got, f in zip(lockstep.readings, firsts, strict=True)]
    probe.spin_until(lambda: twin_status(probe)["readings_received_I"] == str(want[0])
                     and twin_status(probe)["readings_received_II"] == str(want[1]),
                     30.0, f"the twin's counters of the last step: {want}", nodes)
    assert lockstep.steps == last_step
    status = twin_status(probe)
    readings = [[(r[0], r[1]) for r in got if r[0] >= f]
                for got, f in zip(lockstep.readings, firsts, strict=True)]
    applied = [(round(a[1] * 1e9), int(a[0]), a[3]) for a in lockstep.applied if a[4]]
    # the handshake's: 0 V at t = 0 (one change however many the twin got),
    # before the twin's first reading: held from its start
    assert len([a for a in applied if a[0] > lockstep.ORIGIN_NS]) == 2 * commands
    want, messages = twin_offline(readings, applied, steps)

    # exact: every update the filter here makes on the same input
    got = np.array(rows)
    assert got.shape == want.shape, (got.shape, want.shape)
    np.testing.assert_array_equal(got[:, 0], want[:, 0])      # stamps
    np.testing.assert_array_equal(got[:, 2], want[:, 2])      # levels
    np.testing.assert_allclose(got[:, 1], want[:, 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got[:, 3:], want[:, 3:], rtol=1e-9, atol=0)
    assert status["readings_late"] == "0" and status["readings_missing"] == "0", status
    assert status["readings_out_of_order"] == "0" and status["catchups"] == "0", status
    assert status["skips"] == "0" and status["clock_updates"] == "0", status
    assert int(status["applied_received"]) == handshakes + 2 * commands and \
        status["commands_received"] == "0", status
    assert firsts == [lockstep.ORIGIN_NS + 1_000_000] * 2, firsts   # from the first step on

    # the behaviour, on those numbers
    fields = label[-1].split(",")
    t = got[:, 0] - lockstep.ORIGIN_NS * 1e-9
    level = got[:, 2]
    eta, gap = got[:, fields.index("effects.viscosity.eta")], got[:, fields.index("device.gap")]
    before = (t > 1.0) & (t < CHANGE_AT)
    assert np.all(level[before] == 0), np.unique(level[before], return_counts=True)
    assert abs(gap[before][-1] / GAP - 1) < 0.02 and abs(eta[before][-1] / ETA - 1) < 0.05, \
        (gap[before][-1], eta[before][-1])
    # a WARN naming the viscosity within a few seconds of the step (its
    # message: the same filter's, on the same numbers)
    late = t >= CHANGE_AT
    assert np.any(level[late] == 1), np.unique(level[late], return_counts=True)
    first_warn = int(np.flatnonzero(late & (level == 1))[0])
    assert t[first_warn] - CHANGE_AT < 5.0, t[first_warn]
    assert "effects.viscosity.eta moved" in messages[first_warn][1], messages[first_warn]
    assert not np.any(level[late] == 2), np.unique(level[late], return_counts=True)
    assert abs(eta[-1] / NEW_ETA - 1) < 0.05 and abs(gap[-1] / GAP - 1) < 0.02, (eta[-1], gap[-1])
    print(f"\ntwin lockstep: {len(got)} updates, largest relative difference from the "
          f"offline filter {np.max(np.abs(got[:, 3:] / want[:, 3:] - 1)):.3g}, first WARN at "
          f"{t[first_warn]:.3f} s ({messages[first_warn][1]}), eta {eta[-1]:.9g} (device {NEW_ETA}), "
          f"{handshakes} handshake(s), {lockstep.steps} steps")
    # the predicted readings are the device's readings, with a variance
    stamp = predicted[-1].header.stamp.sec * 10**9 + predicted[-1].header.stamp.nanosec
    measured = dict(readings[0])[stamp]
    assert predicted[-1].variance > 0 and abs(predicted[-1].range - measured) < 0.5e-3


#: the waveform test's device: 7 % below the gap the twin starts from
WAVEFORM_GAP = round(0.93 * GAP, 9)
#: device time driven by the waveform, s
WAVEFORM_S = 6.0


def test_the_twin_follows_a_device_driven_by_a_waveform(nodes, probe, lockstep):
    """The device's gap 7 % below the twin's start, driven by a function
    generator's waveform (61.5 Hz, from a start the test names): the twin
    takes the segment from the device's applied_state (the members run it
    as the device does) and ends with the gap within 1 %, the truth within
    2 std, status OK. In lockstep (see the viscosity test): the segment
    reaches the twin before the window it starts in is due."""
    rows = []
    probe.node.create_subscription(Float64MultiArray, "/twin/estimates",
                                   lambda m: rows.append(list(m.data)), 50)
    waveform = probe.node.create_publisher(Float64MultiArray, interface.WAVEFORMS[0].name,
                                           qos_profile(interface.COMMAND_QOS))
    lockstep.start({"noise_std": 2e-6, "set": f"device.gap={WAVEFORM_GAP}"})
    nodes.start("mcdea_twin_node", TWIN_PARAMS, namespace="/twin", extra_args=[
        "-r", "/membrane_I/voltage:=/twin_unheard/membrane_I/voltage",
        "-r", "/membrane_II/voltage:=/twin_unheard/membrane_II/voltage"])
    probe.spin_until(lambda: twin_status(probe) is not None, FIRST_READING_TIMEOUT,
                     "the twin's diagnostics", nodes)
    handshake(probe, lockstep, nodes)
    firsts = join_twin(probe, lockstep, nodes)
    start = round(lockstep.ended + 0.1, 3)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="dc,amplitude,frequency,start", size=4, stride=4)]
    msg.data = [1740.0, 1740.0, 61.5, start]
    probe.spin_until(lambda: waveform.get_subscription_count() >= 1, FIRST_READING_TIMEOUT,
                     "the device's waveform topic", nodes)
    waveform.publish(msg)
    lockstep.wait(lambda: (probe.diag_of(lockstep.node) or {}).get("waveforms_pending") == "1",
                  "the device to hold the waveform for its start")
    for _ in range(round(WAVEFORM_S / (UPDATE_TICKS * 1e-3))):
        lockstep.step(UPDATE_TICKS)
        if lockstep.ended >= start:   # applied: the twin has the segment before its window is due
            lockstep.wait(lambda: (twin_status(probe) or {}).get("waveforms_received") == "1",
                          "the twin to receive the device's waveform segment")
        want = updates_due(min(firsts), lockstep.readings[0][-1][0])
        lockstep.wait(lambda want=want: len(rows) >= want, f"the twin's update {want}")
    status = twin_status(probe)
    assert status["commands_late"] == "0" and status["readings_late"] == "0", status
    assert status["waveforms_received"] == "1", status
    final = rows[-1]
    gap, gap_std, level = final[3], final[4], final[2]
    assert abs(gap / WAVEFORM_GAP - 1) < 0.01, (gap, WAVEFORM_GAP)
    assert abs(gap - WAVEFORM_GAP) < 2 * gap_std, (gap, gap_std)
    assert level == 0, status


def test_a_wrong_namespace_is_a_warning_not_a_crash(nodes, probe):
    proc = nodes.start("mcdea_twin_node", {"device_namespace": "/nowhere",
                                           "silence_after": 0.5}, namespace="/twin")

    def warned() -> bool:
        s = twin_status(probe)
        return bool(s and s["_level"] == 1 and "waiting for readings" in s["_message"])

    probe.spin_until(warned, FIRST_READING_TIMEOUT, "WARN waiting for readings", nodes)
    assert "/nowhere/laser_I/range" in twin_status(probe)["_message"]
    assert proc.poll() is None


def test_nan_readings_are_counted_and_say_so(nodes, probe):
    """A device that sends only NaN (REP 117: not valid): counted, WARN."""
    pubs = [probe.node.create_publisher(Range, f"/nan/laser_{s}/range", qos_profile(READING_QOS))
            for s in ("I", "II")]
    nodes.start("mcdea_twin_node", {"device_namespace": "/nan", "silence_after": 0.5},
                namespace="/twin")
    msg = Range()
    msg.range = float("nan")
    sent = [0]

    def publish_and_check() -> bool:
        now = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        for pub in pubs:
            pub.publish(msg)
        sent[0] += 1
        s = twin_status(probe)
        return bool(s and int(s.get("readings_nan", "0")) > 50 and s["_level"] == 1
                    and "no usable readings" in s["_message"])

    end = time.monotonic() + FIRST_READING_TIMEOUT
    while not publish_and_check():
        assert time.monotonic() < end, f"no WARN for NaN readings\n{nodes.logs()}"
        probe.spin_for(0.005)


def test_a_parameter_that_is_not_a_field_stops_the_node_in_one_line(ros_domain):
    result = subprocess.run([str(VENV_BIN / "mcdea_twin_node"), "--ros-args", "-p",
                             "params:=device.gapp"], capture_output=True, text=True, timeout=120,
                            check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "params:.device.gapp" in lines[0] and "allowed" in lines[0], result.stderr


@pytest.mark.parametrize("walk, words", [
    ("device.gap=1e300", ["param_walk device.gap", "allowed [0, 1]"]),
    ("device.mass=0.01", ["param_walk 'device.mass=0.01'", "device.gap"]),
])
def test_a_walk_out_of_range_or_of_another_key_stops_the_node_in_one_line(ros_domain, walk, words):
    result = subprocess.run([str(VENV_BIN / "mcdea_twin_node"), "--ros-args", "-p",
                             f"param_walk:={walk}"], capture_output=True, text=True, timeout=120,
                            check=False)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), result.stderr
