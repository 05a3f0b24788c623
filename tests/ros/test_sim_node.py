"""The device node over real DDS: sim node, drive node and this test's
subscriber in three processes. References are independent of the node: the
static equilibrium solved from docs/model.md (tests/ros/reference.py), the
documented range mapping written out here, and offline runs of the core."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT, REALTIME_RERUNS
from .reference import static_equilibrium

pytestmark = pytest.mark.ros

SCENE = scenes.load("paper_case_a")
STANDOFF = SCENE.sensor.standoff
MS = 1_000_000   # ns


def d_from_range_I(r):
    """Documented mapping: range_I = standoff - d_I."""
    return STANDOFF - np.asarray(r)


def d_from_range_II(r):
    """Documented mapping: range_II = standoff + d_II."""
    return np.asarray(r) - STANDOFF


def dominant_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """The frequency of the largest spectral peak of samples ``x`` at times
    ``t`` on a regular grid with gaps (best-effort readings a loaded probe
    dropped), filled by linear interpolation so the time axis stays true."""
    dt = np.median(np.diff(t))
    grid = t[0] + dt * np.arange(round((t[-1] - t[0]) / dt) + 1)
    x = np.interp(grid, t, x)
    x = x - x.mean()
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    return float(np.fft.rfftfreq(len(x), dt)[np.argmax(spectrum)])


def wait_readings(probe, nodes, readings, n=1, timeout=FIRST_READING_TIMEOUT):
    probe.spin_until(lambda: len(readings) >= n, timeout, f"{n} readings", nodes)


#: drive frequency of the real-time case (a) test, Hz (its docstring says why)
DRIVE_HZ = 61.5


@REALTIME_RERUNS
def test_rest_then_paper_case_a_drive(nodes, probe):
    """No command: the rest position; then the drive node's case (a) drive
    (1.74 kV + 1.74 kV cos(2 pi 61.5 t) on membrane I) gives a large in-phase
    61.5 Hz oscillation on both lasers. Both nodes exit cleanly on SIGINT.
    (The scene's own 63 Hz sits on the in-phase primary peak's fold, 63.000 to
    63.007 Hz with the calibrated device, where the response falls from 2.8
    to 1.7 mm within 0.2 Hz: a drive delivered with gaps by another process
    could not match the offline run there. On its rising flank at 61.5 Hz
    the amplitude changes 4 % per 0.1 Hz.)"""
    laser_I, laser_II = probe.ranges("laser_I/range"), probe.ranges("laser_II/range")
    sim = nodes.start("mcdea_sim_node")
    wait_readings(probe, nodes, laser_I)
    wait_readings(probe, nodes, laser_II, 300)

    msg = laser_I.last
    assert msg.radiation_type == Range.INFRARED
    assert msg.header.frame_id == "laser_I" and laser_II.last.header.frame_id == "laser_II"
    assert msg.min_range == pytest.approx(SCENE.sensor.min_range)
    assert msg.max_range == pytest.approx(SCENE.sensor.max_range)

    d_rest = static_equilibrium(SCENE, 0.0, 0.0)
    _, r1 = laser_I.arrays()
    _, r2 = laser_II.arrays()
    # float32 range: resolution about 2e-9 m at 30 mm
    np.testing.assert_allclose(d_from_range_I(r1), d_rest[0], atol=2e-8)
    np.testing.assert_allclose(d_from_range_II(r2), d_rest[1], atol=2e-8)

    n_rest = len(laser_I)
    drive = nodes.start("mcdea_drive_node", {"overrides": [f"drive.I.freq={DRIVE_HZ}"]})
    # the drive has started once readings leave the rest position
    moving = lambda: np.any(np.abs(d_from_range_I(laser_I.arrays()[1][n_rest:]) - d_rest[0]) > 1e-5)
    probe.spin_until(moving, FIRST_READING_TIMEOUT, "the drive to move magnet I", nodes)
    start = len(laser_I)
    before = dict(probe.diag_of("/mcdea_sim_node") or {})
    probe.spin_until(lambda: len(laser_I) >= start + 1500, 10.0, "1.5 s of driven readings", nodes)
    after = dict(probe.diag_of("/mcdea_sim_node") or {})
    delivery = {k: (before.get(k), after.get(k)) for k in ("commands_received", "ticks", "late_ticks")}

    s1, r1 = laser_I.arrays()
    s2, r2 = laser_II.arrays()
    # stamps on the 1 kHz sample grid, increasing
    assert np.all(s1 % MS == 0) and np.all(np.diff(s1) > 0)
    # the last second (after the start-up transient), matched by stamp
    window = s1 >= s1[-1] - 1000 * MS
    common, i1, i2 = np.intersect1d(s1[window], s2, return_indices=True)
    assert len(common) > 800
    d1 = d_from_range_I(r1[window][i1])
    d2 = d_from_range_II(r2[i2])
    t = common * 1e-9
    amp1, amp2 = np.ptp(d1) / 2, np.ptp(d2) / 2

    # offline reference: the same scene (scene drive, continuous signal), tight tolerance
    ref_scene = scenes.load("paper_case_a", overrides={
        "drive.I.freq": DRIVE_HZ,
        "integrator.method": "dopri5", "integrator.rtol": 1e-10, "integrator.atol": 1e-13})
    ref = ref_scene.simulator(sample_period=1e-3).run(2.0)
    late = ref.t >= 1.0
    ref_amp1 = np.ptp(ref.column("d_I")[late]) / 2
    ref_amp2 = np.ptp(ref.column("d_II")[late]) / 2
    assert ref_amp1 > 1e-3
    # The drive arrives as 1 kHz samples from another Python process; on a
    # loaded 2-core machine their gaps and bursts distort it (the amplitude
    # came out 26 % low once, under the full suite), so 30 % here; the
    # replay tests compare readings with the commands as the node applied
    # them exactly.
    assert amp1 == pytest.approx(ref_amp1, rel=0.3), delivery
    assert amp2 == pytest.approx(ref_amp2, rel=0.3), delivery
    assert amp1 > 1e-3 and amp2 > 1e-3, "large oscillation on both lasers"
    # in phase: both magnets move the same way (the reference agrees)
    corr = np.corrcoef(d1, d2)[0, 1]
    ref_corr = np.corrcoef(ref.column("d_I")[late], ref.column("d_II")[late])[0, 1]
    assert ref_corr > 0.8
    assert corr > 0.8
    assert dominant_frequency(t, d1) == pytest.approx(DRIVE_HZ, abs=2.0)

    assert nodes.stop(drive) == 0, nodes.logs()
    assert nodes.stop(sim) == 0, nodes.logs()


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
    cmd = probe.voltage_publisher("/dev_a/membrane_I/voltage")
    params = {"command_timeout": 0.0, "diagnostics_period": 0.2}
    nodes.start("mcdea_sim_node", params, namespace="/dev_a")
    nodes.start("mcdea_sim_node", {**params, "frame_prefix": "dev_b/"}, namespace="/dev_b")
    wait_readings(probe, nodes, a_I)
    wait_readings(probe, nodes, b_I)
    probe.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0, "command discovery", nodes)
    assert b_I.last.header.frame_id == "dev_b/laser_I"
    cmd.publish(Float64(data=3000.0))
    n_b = len(b_I)
    probe.spin_for(1.5)   # the step response settles in about 0.5 s (damped)
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    assert d_3kv - d_rest > 1e-4
    _, a_vals = a_I.arrays()
    assert d_from_range_I(a_vals[-50:]) == pytest.approx(d_3kv, abs=2e-6)
    _, b_vals = b_I.arrays()
    assert len(b_vals) - n_b > 1000
    np.testing.assert_allclose(d_from_range_I(b_vals), d_rest, atol=2e-8)
    diag_b = probe.diag_of("/dev_b/mcdea_sim_node")
    diag_a = probe.diag_of("/dev_a/mcdea_sim_node")
    assert diag_b["commands_received"] == "0" and diag_a["commands_received"] == "1"


def test_free_run_publishes_clock_and_stamps_on_it(nodes, probe):
    """Free run as fast as possible: /clock runs many times faster than the
    wall clock and the readings are stamped on it (1 kHz grid of /clock time)."""
    import time
    clock = probe.clock()
    laser_I = probe.ranges("laser_I/range")
    nodes.start("mcdea_sim_node", {"clock_mode": "free_run"})
    wait_readings(probe, nodes, laser_I)
    probe.spin_until(lambda: len(clock) > 0, 10.0, "/clock", nodes)
    wall0, clock0 = time.monotonic(), clock[-1]
    probe.spin_for(2.0)
    wall1, clock1 = time.monotonic(), clock[-1]
    rtf = (clock1 - clock0) * 1e-9 / (wall1 - wall0)
    assert rtf > 5.0, f"free run at {rtf:.1f}x real time"
    assert np.all(np.diff(np.array(clock)) >= 0)
    stamps, values = laser_I.arrays()
    assert np.all(stamps % MS == 0) and np.all(np.diff(stamps) > 0)
    # the node publishes /clock before the readings it covers; here on two
    # topics they may arrive in another order: allow 50 ms of wall time
    assert stamps[-1] <= clock[-1] + rtf * 50 * MS
    # and the readings keep up with it: the last one is at most 200 ms of
    # wall time behind (best effort; a loaded probe drains them late)
    recent = stamps[stamps >= clock0]
    assert len(recent) > 100 and recent[-1] > clock1 - max(500, rtf * 200) * MS
    assert np.all(np.isfinite(values))
    # /diagnostics on the same timeline as /clock and the readings (not the wall clock)
    diag = np.array(probe.diag_stamps)
    assert len(diag) >= 1
    assert np.all(diag <= clock[-1] + rtf * 1000 * MS) and np.all(diag >= 0), (diag, clock[-1])


def test_drive_node_follows_sim_time(nodes, probe):
    """Free run at 2x real time and the drive node on use_sim_time: the
    response oscillates at the drive's 61.5 Hz of simulated time (30.75 Hz
    if the drive were paced by the wall clock; 61.5 Hz, not the scene's
    63 Hz, for the reason of test_rest_then_paper_case_a_drive)."""
    laser_I = probe.ranges("laser_I/range")
    nodes.start("mcdea_sim_node", {"clock_mode": "free_run", "real_time_factor": 2.0})
    wait_readings(probe, nodes, laser_I)
    nodes.start("mcdea_drive_node", {"use_sim_time": True,
                                     "overrides": [f"drive.I.freq={DRIVE_HZ}"]})
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    n0 = len(laser_I)
    moving = lambda: np.any(np.abs(d_from_range_I(laser_I.arrays()[1][n0:]) - d_rest) > 1e-5)
    probe.spin_until(moving, FIRST_READING_TIMEOUT, "the drive", nodes)
    start = len(laser_I)
    probe.spin_until(lambda: len(laser_I) >= start + 1500, 10.0, "driven readings", nodes)
    stamps, values = laser_I.arrays()
    stamps, values = stamps[-1000:], values[-1000:]
    d = d_from_range_I(values)
    # a real oscillation; its size varies when a loaded machine makes the
    # drive node miss ticks (held voltage), so the frequency is the criterion
    assert np.ptp(d) / 2 > 0.5e-3
    assert dominant_frequency(stamps * 1e-9, d) == pytest.approx(DRIVE_HZ, abs=2.0)


def test_bad_commands_refused_or_clamped_and_timeout(nodes, probe):
    """NaN, Inf, -Inf, far outside the limits: refused; slightly outside:
    clamped; all counted in /diagnostics; no NaN reading ever. A command
    timeout puts the voltage back to 0 V (counted) and the magnet to rest."""
    laser_I = probe.ranges("laser_I/range")
    cmd = probe.voltage_publisher("membrane_I/voltage")
    nodes.start("mcdea_sim_node", {"command_timeout": 1.2, "diagnostics_period": 0.1})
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
    probe.spin_for(0.9)
    d_3kv = static_equilibrium(SCENE, 3000.0, 0.0)[0]
    assert d_from_range_I(laser_I.arrays()[1][-20:]) == pytest.approx(d_3kv, abs=2e-5)
    probe.spin_until(lambda: diag().get("command_timeouts") == "1", 5.0, "the command timeout", nodes)
    assert float(diag()["voltage_I"]) == 0.0
    probe.spin_for(1.5)
    d_rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    _, vals = laser_I.arrays()
    assert d_from_range_I(vals[-20:]) == pytest.approx(d_rest, abs=2e-6)
    assert not np.any(np.isnan(vals)), "a NaN reading was published"


def test_set_parameter_changes_the_device(nodes, probe):
    """``set:=device.gap=...;effects.viscosity.eta=...``: the node's rest
    readings are the docs/model.md equilibrium of the changed gap, not the
    scene's (the value reaches the compiled model as data)."""
    laser_I = probe.ranges("laser_I/range")
    nodes.start("mcdea_sim_node", {"set": "device.gap=1.2e-3; effects.viscosity.eta=400"})
    wait_readings(probe, nodes, laser_I, 50)
    changed = scenes.with_overrides(SCENE, {"device.gap": 1.2e-3})
    d_changed = static_equilibrium(changed, 0.0, 0.0)[0]
    d_scene = static_equilibrium(SCENE, 0.0, 0.0)[0]
    assert abs(d_changed - d_scene) > 1e-5
    _, r1 = laser_I.arrays()
    np.testing.assert_allclose(d_from_range_I(r1), d_changed, atol=2e-8)
