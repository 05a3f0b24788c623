"""The device node over real DDS: sim node, drive node and this test's
subscriber in three processes. References are independent of the node: the
static equilibrium solved from docs/model.md (tests/ros/reference.py), the
documented range mapping written out here, and offline runs of the core."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64

from mcdea_ros.ros_interface import qos_profile
from mcdea_sim import interface, scenes
from mcdea_sim.recording import read
from mcdea_sim.sensor import displacement_to_range
from mcdea_sim.waveforms import APPLIED_STATE_FIELDS

from .conftest import FIRST_READING_TIMEOUT, Readings
from .reference import static_equilibrium

pytestmark = pytest.mark.ros

SCENE = scenes.load("paper_case_a")
STANDOFF = SCENE.sensor.standoff
MS = 1_000_000   # ns
NODE = "/mcdea_sim_node"


def d_from_range_I(r):
    """Documented mapping: range_I = standoff - d_I."""
    return STANDOFF - np.asarray(r)


def d_from_range_II(r):
    """Documented mapping: range_II = standoff + d_II."""
    return np.asarray(r) - STANDOFF


def wait_readings(probe, nodes, readings, n=1, timeout=FIRST_READING_TIMEOUT):
    probe.spin_until(lambda: len(readings) >= n, timeout, f"{n} readings", nodes)


def test_rest_then_the_drive_node_in_real_time_equals_the_offline_run(nodes, probe, tmp_path):
    """In real time: no command, the rest position; then the drive node's
    case (a) drive (waveform commands, as a function generator sets them)
    gives, from the time it took effect, exactly the readings of the offline
    run of the scene from rest, however the two processes are scheduled
    (the device applies each setting at its named time; ``max_lag`` so
    large that a stall is caught up, never skipped; ``start_lead`` so long
    that a loaded machine still delivers the settings before their start):
    the device's recording holds them all, and every reading this
    subscriber got over DDS is one of them.
    Both nodes exit cleanly on SIGINT."""
    laser_I, laser_II = Readings(), Readings()
    for topic, out in zip(interface.READINGS, (laser_I, laser_II), strict=True):
        probe.node.create_subscription(
            Range, topic.name, lambda m, out=out: out.append(
                (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, float(m.range),
                 m.header.frame_id)) or setattr(out, "last", m),
            qos_profile(interface.Qos(reliability="reliable", depth=1000)))
    states = []
    probe.node.create_subscription(
        JointState, interface.APPLIED_STATES[0].name, lambda m: states.append(m),
        qos_profile(interface.APPLIED_STATE_QOS))
    record = tmp_path / "live.mcap"
    sim = nodes.start("mcdea_sim_node", {"max_lag": 60.0, "record_path": str(record)})
    wait_readings(probe, nodes, laser_I)
    wait_readings(probe, nodes, laser_II, 300)

    msg = laser_I.last
    assert msg.radiation_type == Range.INFRARED
    assert msg.header.frame_id == "laser_I" and laser_II.last.header.frame_id == "laser_II"
    assert msg.min_range == pytest.approx(SCENE.sensor.min_range)
    assert msg.max_range == pytest.approx(SCENE.sensor.max_range)
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)
    # float32 range: resolution about 2e-9 m at 30 mm
    np.testing.assert_allclose(d_from_range_I(laser_I.arrays()[1]), d_rest[0], atol=2e-8)
    np.testing.assert_allclose(d_from_range_II(laser_II.arrays()[1]), d_rest[1], atol=2e-8)

    drive = nodes.start("mcdea_drive_node", {"start_lead": 2.0})
    start, origin = drive_start(probe, nodes, states)
    end_ns = origin + round((start + 1.0) * 1e9)
    probe.spin_until(lambda: laser_I[-1][0] >= end_ns and laser_II[-1][0] >= end_ns, 30.0,
                     "1 s of driven readings", nodes)
    assert nodes.stop(drive) == 0, nodes.logs()
    assert nodes.stop(sim) == 0, nodes.logs()

    assert_live_equals_offline(record, start, origin, (laser_I, laser_II),
                               {"integrator.max_step": 0.25e-3})


def drive_start(probe, nodes, states) -> tuple[float, int]:
    """``(start, origin)``: the simulation time (s) the drive node's setting
    of membrane I took effect, from the device's applied state, and the ROS
    time (ns) of simulation time 0."""
    waveform = lambda: [m for m in states if m.position[0] == 1.0]
    probe.spin_until(lambda: waveform(), FIRST_READING_TIMEOUT, "the drive to take effect", nodes)
    (effect,) = waveform()
    start = effect.position[APPLIED_STATE_FIELDS.index("time")]
    return start, effect.header.stamp.sec * 10**9 + effect.header.stamp.nanosec - round(start * 1e9)


def assert_live_equals_offline(record, start, origin, received, overrides, duration=1.0) -> None:
    """The device's recording from ``start`` on equals the offline run of
    case (a) from rest (with ``overrides``: the node's integrator) for
    ``duration`` s, every sample; each reading in ``received`` (this
    subscriber's, per laser) is one of them."""
    scene = scenes.with_overrides(SCENE, {"initial": "rest", **overrides})
    offline = scene.simulator(sample_period=1e-3).run(duration)
    recording = read(record)
    for side, (rec_ns, rec_ranges) in enumerate(recording.readings):
        expected = displacement_to_range(offline.data[:, 1 + side], side, scene.sensor,
                                         offline.valid).astype(np.float32)
        swing = np.sqrt(np.mean((expected - expected[0]).astype(float) ** 2))
        assert swing > 1e-4
        # the device's own record of every sample: all of them, equal
        t = rec_ns * 1e-9 - start
        keep = (t > 1e-6) & (t <= duration + 1e-6)
        np.testing.assert_allclose(t[keep], offline.t, atol=1e-9)
        rel = np.sqrt(np.mean((rec_ranges[keep].astype(float) - expected) ** 2)) / swing
        assert rel <= 1e-9, (side, rel)
        # the readings this subscriber got over DDS (a loaded one may miss some): each equal
        stamps, ranges = received[side].arrays()
        assert np.all(stamps % MS == 0) and np.all(np.diff(stamps) > 0)
        k = np.rint(((stamps - origin) * 1e-9 - start) * 1e3).astype(int)
        inside = (k >= 1) & (k <= len(expected))
        assert inside.any()   # how many arrive depends on the machine; the recording has them all
        np.testing.assert_array_equal(ranges[inside].astype(np.float32), expected[k[inside] - 1])


def test_step_shows_on_next_sample(nodes, probe):
    """On sim time the test is the clock: a voltage step sent while the clock
    is held at T leaves every sample up to T at rest and shows on the sample
    at T + 1 ms (the next one published)."""
    clock_pub = probe.node.create_publisher(Clock, "/clock", 10)
    laser_I = probe.ranges("laser_I/range")
    cmd = probe.voltage_publisher("membrane_I/voltage")
    nodes.start("mcdea_sim_node", {"clock_mode": "sim_time", "command_timeout": 0.0,
                                   "diagnostics_period": 0.1})
    origin = 5_000 * MS
    now = [origin]

    def publish_clock(step_ns=0):
        now[0] += step_ns
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(now[0], 1_000_000_000)
        clock_pub.publish(msg)

    def run_clock(until_ns):
        while now[0] < until_ns:
            publish_clock(MS)
            probe.executor.spin_once(timeout_sec=0.001)

    # the node starts simulating at the first /clock; repeat it until it does
    def started():
        publish_clock()
        return bool(probe.diag_of("/mcdea_sim_node")) and \
            probe.diag_of("/mcdea_sim_node")["_message"] != "waiting for /clock"
    probe.spin_until(started, FIRST_READING_TIMEOUT, "the node to take the clock", nodes)
    t_step = now[0] + 300 * MS
    run_clock(t_step)
    probe.spin_until(lambda: laser_I and laser_I[-1][0] >= t_step - 5 * MS, 10.0,
                     "samples up to T", nodes)
    # (an adaptive integrator publishes the sample at T only once a step passes
    # T, or when a command cuts the step there)
    cmd.publish(Float64(data=3000.0))
    probe.spin_until(lambda: probe.diag_of("/mcdea_sim_node")["commands_received"] == "1", 10.0,
                     "the command to arrive", nodes)
    run_clock(t_step + 20 * MS)
    probe.spin_until(lambda: laser_I[-1][0] >= t_step + 20 * MS, 10.0, "samples after T", nodes)
    assert t_step in {r[0] for r in laser_I}, "the sample at T was published"

    stamps, values = laser_I.arrays()
    d = d_from_range_I(values)
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    before, after = stamps <= t_step, stamps > t_step
    np.testing.assert_allclose(d[before], d_rest, atol=2e-8)
    first_after = np.flatnonzero(after)[0]
    assert stamps[first_after] == t_step + MS, "no sample lost right after the step"
    # voltage relaxes the membrane: magnet I moves up, away from rest, at once
    assert d[first_after] - d_rest > 1e-7
    assert np.all(np.diff(d[after][:5]) > 0)
    # stamps are the /clock times of the samples
    assert stamps[0] > origin and np.all(stamps % MS == 0)


def test_two_namespaces_do_not_cross_talk(nodes, probe):
    """Two devices in /dev_a and /dev_b: a command to dev_a moves only dev_a
    (to the static equilibrium at that voltage); dev_b stays at rest."""
    a_I, b_I = probe.ranges("/dev_a/laser_I/range"), probe.ranges("/dev_b/laser_I/range")
    applied_a = probe.applied_states("/dev_a/membrane_I/applied_state")
    cmd = probe.voltage_publisher("/dev_a/membrane_I/voltage")
    params = {"command_timeout": 0.0, "diagnostics_period": 0.2}
    nodes.start("mcdea_sim_node", params, namespace="/dev_a")
    nodes.start("mcdea_sim_node", {**params, "frame_prefix": "dev_b/"}, namespace="/dev_b")
    wait_readings(probe, nodes, a_I)
    wait_readings(probe, nodes, b_I)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    assert b_I.last.header.frame_id == "dev_b/laser_I"
    cmd.publish(Float64(data=3000.0))
    # on the device's time (the applied state's stamp), not the wall clock:
    # the step response settles to 2 um in about 1.5 s (damped); readings from 2 s on
    applied = probe.wait_applied(applied_a, 3000.0, nodes)
    settled = applied + 2_000_000_000
    probe.spin_until(lambda: a_I.arrays()[0][-1] >= settled + 50 * MS
                     and b_I.arrays()[0][-1] >= settled + 50 * MS, 60.0, "readings 1 s after", nodes)
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    assert d_3kv - d_rest > 1e-4
    a_stamps, a_vals = a_I.arrays()
    after = a_stamps >= settled
    assert after.sum() >= 10   # best effort: most of the 50 come
    np.testing.assert_allclose(d_from_range_I(a_vals[after]), d_3kv, rtol=0, atol=2e-6)
    b_stamps, b_vals = b_I.arrays()
    assert (b_stamps >= settled).sum() >= 10
    np.testing.assert_allclose(d_from_range_I(b_vals), d_rest, atol=2e-8)
    diag_b = probe.diag_of("/dev_b/mcdea_sim_node")
    diag_a = probe.diag_of("/dev_a/mcdea_sim_node")
    assert diag_b["commands_received"] == "0" and diag_a["commands_received"] == "1"


def test_free_run_publishes_clock_and_stamps_on_it(nodes, probe):
    """Free run as fast as possible: the device is its own clock, it
    publishes /clock and stamps the readings on it (the 1 kHz grid of /clock
    time). Nothing paces it, so what is checked holds on any machine: /clock
    increases, /clock goes out before the readings it covers (by the DDS
    source timestamps of the device's own writes: two topics have no
    delivery order, so what a subscriber sees first says nothing), the
    stamps are every sample of the grid from the first on
    (reliable, deep history: none lost), the /diagnostics are on the same
    timeline and their counters add up."""
    from rclpy.qos import HistoryPolicy
    keep_all = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_ALL)
    clock: list[int] = []
    clock_sent: list[int] = []   # DDS source timestamps (the device's system clock), ns
    probe.node.create_subscription(
        Clock, "/clock", lambda m, info: (clock.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                          clock_sent.append(info["source_timestamp"])), keep_all)
    laser_I: list[tuple[int, int, float]] = []   # (stamp, source timestamp, range)
    subscription = probe.node.create_subscription(
        Range, "/free_run_test/laser_I/range", lambda m, info: laser_I.append(
            (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, info["source_timestamp"],
             float(m.range))), keep_all)
    nodes.start("mcdea_sim_node", {"clock_mode": "free_run", "reading_depth": 10000,
                                   "diagnostics_period": 0.05}, namespace="/free_run_test")
    n = 2000
    probe.spin_until(lambda: len(laser_I) >= n, FIRST_READING_TIMEOUT, f"{n} readings", nodes)
    # a reliable reader that stops taking can hold the device's writes back
    # until the middleware refuses them (counted as readings_dropped): gone instead
    probe.node.destroy_subscription(subscription)
    probe.spin_until(lambda: len(probe.diag_stamps) >= 3, 30.0, "/diagnostics", nodes)
    diag_stamps = np.array(probe.diag_stamps)
    history = [h for h in probe.diag_history if h["_name"].startswith("/free_run_test" + NODE + ":")]
    # the /clock the device wrote before its last /diagnostics may arrive after
    # it (two topics have no delivery order): wait for it
    probe.spin_until(lambda: clock[-1] >= diag_stamps[-1], 30.0, "the /clock of the /diagnostics",
                     nodes)
    clock_ns = np.array(clock)
    got = np.array(laser_I)
    stamps, sent, values = got[:, 0].astype(np.int64), got[:, 1].astype(np.int64), got[:, 2]
    assert len(clock_ns) > 1 and np.all(np.diff(clock_ns) > 0), "/clock increases"
    # /clock first: the newest reading a /clock covers (stamped at or before
    # it) was written after that /clock, by the device's own write times (its
    # DDS source timestamps, one process, one clock); what arrives first at a
    # subscriber is no evidence (two topics have no delivery order). A /clock
    # the keep-last writer dropped only leaves one fewer to check.
    clock_sent_ns = np.array(clock_sent, dtype=np.int64)
    covered = np.searchsorted(stamps, clock_ns, side="right") - 1
    checked = (covered >= 0) & (clock_ns <= stamps[-1])
    assert checked.sum() >= 10, (len(clock_ns), stamps[0], stamps[-1])
    ahead = sent[covered[checked]] < clock_sent_ns[checked]
    assert not ahead.any(), (f"{ahead.sum()} of {checked.sum()} /clock messages written after "
                             "the newest reading they cover")
    # on the 1 kHz grid, every sample from the first received on, none lost, in order
    assert stamps[0] % MS == 0
    np.testing.assert_array_equal(stamps, stamps[0] + MS * np.arange(len(stamps)))
    assert np.all(np.isfinite(values))
    # /diagnostics on the /clock timeline (not the wall clock), each at the
    # simulation time it reports, with every sample up to there published
    assert len(diag_stamps) == len(history) and np.all(np.diff(diag_stamps) >= 0)
    assert diag_stamps[-1] <= clock_ns[-1]
    for stamp, status in zip(diag_stamps, history, strict=True):
        sim_ns = round(float(status["sim_time"]) * 1e9)
        assert abs(stamp - sim_ns) <= 1000, (stamp, status["sim_time"])   # printed to 1 us
        assert int(status["samples_published"]) == int(stamp // MS), (stamp, status)
        assert status["clock_mode"] == "free_run" and status["state"] == "running"
        assert status["slips"] == "0" and status["slipped_time"] == "0.000000"
        assert status["loop_errors"] == "0" and status["paused_time"] == "0.000000"
        assert status["readings_dropped_I"] == status["readings_dropped_II"] == "0"
    published = [int(h["samples_published"]) for h in history]
    assert published == sorted(published) and published[-1] >= len(stamps)


def test_drive_node_follows_sim_time(nodes, probe, tmp_path):
    """Free run at 2x real time and the drive node on use_sim_time: from the
    time its setting took effect, the device's recording is exactly the
    offline run of the scene from rest (free run keeps the scene's own
    step), and every reading received is one of it. Paced by the wall
    clock the drive would run at half its frequency and could not match."""
    readings = (Readings(), Readings())
    for topic, out in zip(interface.READINGS, readings, strict=True):
        probe.node.create_subscription(
            Range, topic.name, lambda m, out=out: out.append(
                (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, float(m.range),
                 m.header.frame_id)), qos_profile(interface.Qos(reliability="reliable", depth=1000)))
    states = []
    probe.node.create_subscription(
        JointState, interface.APPLIED_STATES[0].name, lambda m: states.append(m),
        qos_profile(interface.APPLIED_STATE_QOS))
    record = tmp_path / "free.mcap"
    sim = nodes.start("mcdea_sim_node", {"clock_mode": "free_run", "real_time_factor": 2.0,
                                         "record_path": str(record)})
    wait_readings(probe, nodes, readings[0])
    # the lead in simulated seconds: 2 s of wall time at 2x, for a loaded machine
    drive = nodes.start("mcdea_drive_node", {"use_sim_time": True, "start_lead": 4.0})
    start, origin = drive_start(probe, nodes, states)
    end_ns = origin + round((start + 1.0) * 1e9)
    probe.spin_until(lambda: all(r and r[-1][0] >= end_ns for r in readings), 30.0,
                     "1 s of driven readings", nodes)
    assert nodes.stop(drive) == 0, nodes.logs()
    assert nodes.stop(sim) == 0, nodes.logs()
    assert_live_equals_offline(record, start, origin, readings, {})


def test_bad_commands_refused_or_clamped_and_timeout(nodes, probe):
    """NaN, Inf, -Inf, far outside the limits: refused; slightly outside:
    clamped; all counted in /diagnostics; no NaN reading ever. A command
    timeout puts the voltage back to 0 V (counted) and the magnet to rest."""
    laser_I = probe.ranges("laser_I/range")
    applied = probe.applied_states("membrane_I/applied_state")
    cmd = probe.voltage_publisher("membrane_I/voltage")
    nodes.start("mcdea_sim_node", {"command_timeout": 2.0, "diagnostics_period": 0.1})
    wait_readings(probe, nodes, laser_I)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    bad = [math.nan, math.inf, -math.inf, -5000.0, 1e9]      # refused
    clamped = [-500.0, 5500.0]                                # to 0 V and 5000 V
    for volts in bad + clamped + [3000.0]:
        cmd.publish(Float64(data=volts))
    diag = lambda: probe.diag_of("/mcdea_sim_node") or {}
    probe.spin_until(lambda: diag().get("commands_received") == "8", 10.0, "8 commands", nodes)
    values = diag()
    assert values["commands_rejected"] == "5"
    assert values["commands_clamped"] == "2"
    assert values["commands_accepted"] == "3"
    assert float(values["voltage_I"]) == 3000.0
    probe.spin_until(lambda: diag().get("command_timeouts") == "1", 30.0, "the command timeout", nodes)
    assert float(diag()["voltage_I"]) == 0.0
    # on the device's time (the applied states' stamps), not the wall clock:
    # 3 kV held until the timeout 2 s after the last command, 0 V after it
    # (the clamped 5000 V before it may have held a while on a loaded machine:
    # settled to 2e-5 m from 1.5 s on)
    t_3kv = probe.wait_applied(applied, 3000.0, nodes)
    probe.spin_until(lambda: any(t > t_3kv for t, _ in applied), 30.0, "the timeout's 0 V", nodes)
    t_safe, v_safe = next((t, v) for t, v in applied if t > t_3kv)
    # 2 s on the stamps' time base, give or take what the device reports it
    # skipped when it could not keep up (a slip re-locks the stamps); exact in
    # lockstep: test_fuzz_commands
    slipped = round(float(diag()["slipped_time"]) * 1e9)
    assert v_safe == 0.0 and abs(t_safe - t_3kv - 2.0e9) <= 2 * MS + slipped, (t_safe - t_3kv, slipped)
    probe.spin_until(lambda: laser_I.arrays()[0][-1] >= t_safe + 2100 * MS, 60.0,
                     "readings 2.1 s after the timeout", nodes)
    stamps, vals = laser_I.arrays()
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    held = (stamps >= t_3kv + 1500 * MS) & (stamps < t_safe)
    rest = stamps >= t_safe + 2000 * MS
    assert held.sum() >= 10 and rest.sum() >= 10   # best effort: most come
    np.testing.assert_allclose(d_from_range_I(vals[held]), d_3kv, rtol=0, atol=2e-5)
    np.testing.assert_allclose(d_from_range_I(vals[rest]), d_rest, rtol=0, atol=2e-6)
    assert not np.any(np.isnan(vals)), "a NaN reading was published"


def test_set_parameter_changes_the_device(nodes, probe):
    """``set:=[device.gap=..., effects.viscosity.eta=...]``: the node's rest
    readings are the docs/model.md equilibrium of the changed gap, not the
    scene's (the value reaches the compiled model as data)."""
    laser_I = probe.ranges("laser_I/range")
    nodes.start("mcdea_sim_node", {"set": ["device.gap=1.2e-3", "effects.viscosity.eta=400"]})
    wait_readings(probe, nodes, laser_I, 50)
    changed = scenes.with_overrides(SCENE, {"device.gap": 1.2e-3})
    d_changed = static_equilibrium(changed, 0.0, 0.0)[0]
    d_scene = static_equilibrium(SCENE, 0.0, 0.0)[0]
    assert abs(d_changed - d_scene) > 1e-5
    _, r1 = laser_I.arrays()
    np.testing.assert_allclose(d_from_range_I(r1), d_changed, atol=2e-8)
