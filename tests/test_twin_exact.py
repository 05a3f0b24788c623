"""The twin's members get the device's exact input: held voltages at their
effect times and waveform segments as the device runs them.

Reference: the simulator itself, driven by the same commands (what the
device did); the members, with the device's parameters and tight
tolerances, must then predict its readings to the integrators' accuracy,
where a piecewise-linear guess of the same commands is off by far more."""

from __future__ import annotations

import numpy as np
import pytest

from mcdea_sim import scenes
from mcdea_sim.sensor import displacement_to_range
from mcdea_sim.signals import Constant, Piecewise, Waveform
from mcdea_sim.studies.twin import Twin, TwinSettings
from mcdea_sim.studies.twin.coverage import updates
from mcdea_sim.waveforms import WaveformCommand

PERIOD = 1e-3
UPDATE = 0.05
KEYS = ["device.gap", "effects.viscosity.eta"]


def drive_device(scene, waveforms=True):
    """The device under a lab's sequence: a waveform at 63 Hz, a 1 kHz stream
    of held samples, a sweep (``waveforms`` False: the stream alone, its
    samples from 0.1 s on); returns its readings and what it applied
    (``(t, side, volts or segment)``, as its applied_command and
    applied_state say)."""
    sim = scene.simulator(PERIOD)
    applied, parts = [], []

    def hold(t, side, volts):
        parts.append(sim.set_command(side, volts, at_time=t))
        applied.append((t, side, volts))

    def waveform(t, side, command):
        samples, segment = sim.set_waveform(side, command, at_time=t)
        parts.append(samples)
        applied.append((t, side, segment))

    hold(0.0, 0, 1500.0)
    hold(0.0, 1, 0.0)
    if waveforms:
        waveform(0.1, 0, WaveformCommand(dc=1800.0, amplitude=900.0, frequency=63.0))
        waveform(0.13, 1, WaveformCommand(dc=1200.0, amplitude=600.0, frequency=63.0,
                                          phase=np.pi / 2, ramp_time=0.02))
    for k in range(200 if waveforms else 500):   # a stream at 1 kHz, to 0.6 s
        t = (0.4 if waveforms else 0.1) + k * 1e-3
        hold(round(t, 9), 0, 1800.0 + 900.0 * np.cos(2 * np.pi * 40.0 * t))
    if waveforms:
        waveform(0.6, 0, WaveformCommand(dc=1800.0, amplitude=900.0, frequency=40.0,
                                         sweep_rate=50.0, sweep_to=60.0))
    parts.append(sim.advance(1.0, exact=True))
    t = np.concatenate([p.t for p in parts])
    data = np.concatenate([p.data for p in parts])
    valid = np.concatenate([p.valid for p in parts])
    readings = [displacement_to_range(data[:, 1 + k], k, scene.sensor, valid, None)
                for k in (0, 1)]
    return t, readings, applied


def follow(twin, t, readings, applied, exact, until=1.0):
    """The twin over the device's readings and commands, update by update;
    the largest difference of a predicted reading from the reading, m."""
    worst = 0.0
    for update in updates(twin, t, readings, applied, until, exact):
        for side in (0, 1):
            if update.predicted[side] is not None:
                worst = max(worst, abs(update.predicted[side][1] - update.measured[side][1]))
    return worst


def exact_twin(scene, method="taylor"):
    settings = TwinSettings(members=2, update_period=UPDATE, spread=1e-9, walk=0.0,
                            position_spread=0.0, velocity_spread=0.0, velocity_noise=0.0,
                            noise_std=1e-6, rtol=1e-11, atol=1e-14, method=method)
    return Twin(scene, KEYS, settings, sample_period=PERIOD)


SCENE = {"initial": "rest", "sensor.noise_std": 0.0,
         "drive.I": {"kind": "constant", "value": 0.0},
         "drive.II": {"kind": "constant", "value": 0.0},
         "integrator.rtol": 1e-11, "integrator.atol": 1e-14}


@pytest.fixture(scope="module")
def device():
    scene = scenes.load("paper_case_a", SCENE)
    return scene, *drive_device(scene)


@pytest.mark.parametrize("method", ["taylor", "dop853"])
def test_members_with_the_exact_input_predict_the_device(device, method):
    """Held voltages at their effect times, waveform segments (a start, a
    ramp, a sweep) as the device ran them: the members' prediction of every
    update's last reading is the device's to 1 nm (the tolerances'
    accuracy), whether their steps stop at a hold table's breaks
    (``taylor``) or the window is cut at every change (``dop853``)."""
    scene, t, readings, applied = device
    assert follow(exact_twin(scene, method), t, readings, applied, exact=True) < 1e-9


def test_a_stream_exactly_held_and_as_requested_commands():
    """A 1 kHz stream of samples: held at their effect times the members
    predict the device to 1 nm; the same samples as requested commands
    (piecewise linear, the twin's model of a device that does not say
    when it applied them) are off by the hold's ripple, far more."""
    scene = scenes.load("paper_case_a", SCENE)
    t, readings, applied = drive_device(scene, waveforms=False)
    exact = follow(exact_twin(scene), t, readings, applied, exact=True)
    requested = follow(exact_twin(scene), t, readings, applied, exact=False)
    assert exact < 1e-9
    assert requested > 1e-8


def test_a_stream_of_held_samples_is_one_hold_table_and_waveforms_cut(device):
    """The pieces of a window: a stream of held samples is one zero-order
    hold table (one ensemble call), a waveform segment starts a piece of its
    own at its start, the held value in force carries across windows."""
    scene, _, _, applied = device
    twin = exact_twin(scene)
    for at, side, value in applied:
        twin.add_command(at, side, value, exact=True)
    model = twin.commands
    pieces = model.exact_pieces(0.45, 0.5)
    assert [p[0] for p in pieces] == [0.45]
    stream = pieces[0][1][0]
    assert isinstance(stream, Piecewise) and stream.hold
    assert stream.times[0] == 0.45 and len(stream.times) == 50
    assert pieces[0][1][1] is None or isinstance(pieces[0][1][1], Waveform)
    pieces = model.exact_pieces(0.55, 0.65)
    assert [p[0] for p in pieces] == [0.55, 0.6]
    assert isinstance(pieces[1][1][0], Waveform) and pieces[1][1][0].start == 0.6
    # a held value given to the lanes is not given again
    twin.commands.give(1, Constant(value=0.0))
    fresh = exact_twin(scene)
    fresh.add_command(0.0, 1, 0.0, exact=True)
    fresh.commands.give(1, Constant(value=0.0))
    assert fresh.commands.exact_pieces(0.0, 0.05) == []


def test_a_late_exact_command_is_applied_now_and_counted(device):
    scene = device[0]
    twin = exact_twin(scene)
    twin.update(0.05)
    twin.add_command(0.02, 0, 1000.0, exact=True)
    assert twin.counts["commands_late"] == 1
    pieces = twin.commands.exact_pieces(0.05, 0.1)
    assert pieces == [(0.05, [Constant(value=1000.0), None])]


def test_a_change_reported_twice_or_superseded_is_given_once():
    """The device reports every change on two topics: the second copy is
    dropped, in whatever order they come; a late copy of a change a newer
    one replaced does not bring the old value back."""
    scene = scenes.load("paper_case_a", SCENE)
    twin = exact_twin(scene)
    twin.add_command(0.01, 0, 100.0, exact=True)
    twin.add_command(0.02, 0, 200.0, exact=True)
    twin.add_command(0.01, 0, 100.0, exact=True)
    assert twin.counts["commands"] == 2
    twin.update(0.05)
    twin.add_command(0.02, 0, 200.0, exact=True)   # the second copy, after its window
    twin.add_command(0.015, 0, 150.0, exact=True)  # late, and a newer one holds
    assert twin.counts["commands"] == 3 and twin.counts["commands_late"] == 1
    # 200 V holds (the window's table ended on it: now a constant)
    assert twin.commands.exact_pieces(0.05, 0.1) == [(0.05, [Constant(value=200.0), None])]
    twin.add_command(0.04, 0, 400.0, exact=True)   # late, the newest: from now on
    assert twin.commands.exact_pieces(0.05, 0.1) == [(0.05, [Constant(value=400.0), None])]


def test_two_reports_of_a_change_within_a_microsecond_are_one():
    """applied_command's float64 seconds and applied_state's ns stamp of one
    change differ by up to 0.24 us: one change; a value held again 2 us
    later is another command."""
    twin = exact_twin(scenes.load("paper_case_a", SCENE))
    twin.add_command(1700000000.0123456, 0, 100.0, exact=True)
    twin.add_command(1700000000.0123458, 0, 100.0, exact=True)
    twin.add_command(1700000000.0123478, 0, 100.0, exact=True)
    assert twin.counts["commands"] == 2


@pytest.mark.parametrize("method", ["taylor", "dop853"])
def test_at_the_members_own_tolerances_a_stream_is_held_exactly(method):
    """At the twin's default tolerances (rtol 1e-6, atol 1e-9 m) a 1 kHz
    stream of held samples: within 1 nm of the device with either method
    (``dop853`` stepping across the jumps of a hold table was 0.26 um off,
    which biased the viscosity)."""
    scene = scenes.load("paper_case_a", SCENE)
    t, readings, applied = drive_device(scene, waveforms=False)
    settings = TwinSettings(members=2, update_period=UPDATE, spread=1e-9, walk=0.0,
                            position_spread=0.0, velocity_spread=0.0, velocity_noise=0.0,
                            noise_std=1e-6, method=method)
    twin = Twin(scene, KEYS, settings, sample_period=PERIOD)
    assert follow(twin, t, readings, applied, exact=True) < 1e-9


@pytest.mark.parametrize("freq, velocity_bound", [(63.0, 0.05), (95.0, 0.1), (120.0, 0.25)])
def test_joining_a_moving_device_finds_its_state_at_any_phase(freq, velocity_bound):
    """The members' state from the first readings of a moving device (a 2 mm
    oscillation read at 1 kHz with 2 um noise; the reference: the sinusoid
    itself), at 40 phases: the velocity within the bound (a few times the
    fit's RMS error, inside the members' spread at 63 Hz), the position
    within 15 um. The quadratic through 6 readings used before was up to
    0.26 m/s and 60 um off at 63 Hz."""
    from mcdea_sim.sensor import SIGN
    from mcdea_sim.studies.twin.readings import join_states
    rng = np.random.default_rng(4)
    amplitude, omega, standoff = 2e-3, 2 * np.pi * freq, 0.03
    worst_v = worst_d = 0.0
    for phase in np.linspace(0.0, 2 * np.pi, 40, endpoint=False):
        times = np.arange(1, 11) * 1e-3
        t = times[-1]
        sides = np.repeat([0, 1], len(times))
        d = amplitude * np.sin(omega * (times - t) + phase)
        values = np.concatenate([standoff + SIGN[k] * d for k in (0, 1)])
        values += 2e-6 * rng.standard_normal(values.shape)
        states = np.zeros((4, 200))
        assert join_states(states, t, np.tile(times, 2), sides, values, standoff, 2e-6, rng)
        worst_v = max(worst_v, abs(states[2].mean() - amplitude * omega * np.cos(phase)))
        worst_d = max(worst_d, abs(states[0].mean() - amplitude * np.sin(phase)))
    assert worst_v < velocity_bound and worst_d < 15e-6, (worst_v, worst_d)


def test_a_twin_that_joins_a_moving_device_waits_for_enough_readings():
    """A twin joining case (a) a second into its drive (2 mm at 63 Hz), its
    time 0 one update before the first reading (as the node's): the first
    window holds one reading per laser, too few to join on; it joins on the
    first window with enough of both lasers' readings, assimilates only
    after, and ends within 1 % (gap) and 5 % (viscosity) of the device, no
    update near a bound (members left at the scene's rest, without the join,
    run to the bounds)."""
    scene = scenes.load("paper_case_a", {"sensor.noise_std": 2e-6})
    sim = scene.simulator(PERIOD)
    samples = sim.advance(3.0, exact=True)
    keep = samples.t >= 1.0 - 1e-9
    t = samples.t[keep]
    rng = np.random.default_rng(2)
    readings = [displacement_to_range(samples.data[keep, 1 + k], k, scene.sensor,
                                      samples.valid[keep], rng) for k in (0, 1)]
    truth = np.array([scene.device.gap, 420.0])
    start = {"device.gap": truth[0] * 1.1, "effects.viscosity.eta": truth[1] * 0.9}
    twin = Twin(scene, KEYS, TwinSettings(join=True), start=start, sample_period=PERIOD,
                t0=1.0 - UPDATE)
    lows, highs = np.exp(twin.bounds[0]), np.exp(twin.bounds[1])
    last = None
    for k in range(1, round(2.0 / UPDATE) + 1):
        t_end = 1.0 - UPDATE + k * UPDATE
        lo, hi = np.searchsorted(t, [t_end - UPDATE, t_end], side="right")
        for side in (0, 1):
            twin.add_readings(t[lo:hi], side, readings[side][lo:hi])
        last = twin.update(t_end)
        assert np.all(last.mean > 1.05 * lows) and np.all(last.mean < highs / 1.05), (k, last.mean)
    assert abs(last.mean[0] / truth[0] - 1) < 0.01 and abs(last.mean[1] / truth[1] - 1) < 0.05
