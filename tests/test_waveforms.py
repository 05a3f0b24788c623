"""Waveform commands: the segments against closed forms, phase and level
continuity, the refusals, the scene drives as settings, and a device driven
by waveforms from rest equal to the offline run of the same drive."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcdea_sim import scenes
from mcdea_sim import signals as sg
from mcdea_sim.recording import Recorder, read
from mcdea_sim.recording.replay import compare
from mcdea_sim.simulator import Samples
from mcdea_sim.waveforms import (
    CommandRefused,
    WaveformCommand,
    applied_state,
    continue_segment,
    from_fields,
    schedule,
    segment_from_state,
)

SWEEP = sg.Waveform(dc=1000.0, amplitude=500.0, freq=10.0, phase=0.3, sweep_rate=20.0,
                    sweep_to=40.0, ramp_time=0.4, dc_from=200.0, amplitude_from=50.0, start=0.5)


def closed_form(w: sg.Waveform, t: np.ndarray) -> np.ndarray:
    """The segment written out: the phase by integrating the frequency
    numerically (trapezoids on a fine grid), the levels as straight lines."""
    fine = np.linspace(w.start, t.max(), 800001)
    f = np.minimum(w.freq + w.sweep_rate * (fine - w.start), w.sweep_to)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(fine))])
    phase = w.phase + 2 * np.pi * np.interp(t, fine, cum)
    share = np.clip((t - w.start) / w.ramp_time, 0.0, 1.0)
    dc = w.dc_from + (w.dc - w.dc_from) * share
    ac = w.amplitude_from + (w.amplitude - w.amplitude_from) * share
    return dc + ac * np.cos(phase)


def test_a_segment_compiled_and_in_numpy_matches_its_closed_form():
    t = np.linspace(SWEEP.start, 3.0, 3001)
    u = sg.make_input_array([SWEEP, sg.Constant()])
    compiled = np.array([sg.signal_value(x, u, 0) for x in t])
    expected = closed_form(SWEEP, t)
    np.testing.assert_allclose(compiled, expected, atol=1e-5)
    np.testing.assert_allclose(SWEEP.at(t), compiled, atol=1e-9, rtol=1e-12)
    # the sweep stops at sweep_to: 40 Hz after 1.5 s, held from then on
    np.testing.assert_allclose(SWEEP.frequency(np.array([0.5, 1.25, 2.0, 3.0])),
                               [10.0, 25.0, 40.0, 40.0])


def test_a_chirp_command_is_the_closed_form_chirp():
    """From a held 0 V, a sweep from 5 Hz at 30 Hz/s: dc + ac cos(phase + 2 pi (f0 tau + r tau^2 / 2))."""
    cmd = WaveformCommand(dc=800.0, amplitude=700.0, frequency=5.0, phase=0.7, sweep_rate=30.0)
    seg = continue_segment(sg.Constant(value=0.0), 0.0, cmd, 2.0)
    tau = np.linspace(0.0, 3.0, 1001)
    expected = 800.0 + 700.0 * np.cos(0.7 + 2 * np.pi * (5.0 * tau + 15.0 * tau**2))
    np.testing.assert_allclose(seg.at(2.0 + tau), expected, atol=1e-9 * 1500)


@pytest.mark.parametrize("change", [
    {"frequency": 71.3}, {"sweep_rate": -12.0}, {"dc": 2500.0, "ramp_time": 0.05},
    {"amplitude": 100.0, "ramp_time": 0.2}])
def test_a_change_continues_the_voltage(change):
    """A new frequency, sweep or level (with a ramp) leaves no jump in the voltage."""
    first = WaveformCommand(dc=1740.0, amplitude=1740.0, frequency=63.0, phase=0.4)
    seg1 = continue_segment(sg.Constant(value=0.0), 0.0, first, 0.1)
    t = 0.1 + 0.123456
    second = WaveformCommand(**{**first.__dict__, **change})
    seg2 = continue_segment(seg1, first.phase, second, t)
    assert abs(float(seg2.at(np.array(t))) - float(seg1.at(np.array(t)))) < 1e-9
    # and the new setting is reached: the frequency, or the levels after the ramp
    later = t + 0.5
    assert float(seg2.frequency(np.array(t))) == second.frequency
    dc, ac = seg2.levels(later)
    assert (float(dc), float(ac)) == (second.dc, second.amplitude)


def test_a_phase_change_shifts_the_cosine_by_the_difference():
    first = WaveformCommand(dc=0.0, amplitude=1.0, frequency=40.0, phase=0.0)
    seg1 = continue_segment(sg.Constant(value=0.0), 0.0, first, 0.0)
    seg2 = continue_segment(seg1, 0.0, WaveformCommand(dc=0.0, amplitude=1.0, frequency=40.0,
                                                       phase=math.pi / 2), 0.3)
    t = np.linspace(0.3, 0.5, 50)
    np.testing.assert_allclose(seg2.at(t), np.cos(2 * np.pi * 40.0 * t + math.pi / 2), atol=1e-9)


def test_from_a_held_voltage_a_waveform_starts_at_its_phase_from_that_voltage():
    seg = continue_segment(sg.Constant(value=300.0), 0.0,
                           WaveformCommand(dc=1000.0, amplitude=200.0, frequency=50.0,
                                           phase=0.25, ramp_time=0.1), 1.0)
    assert seg.phase == 0.25 and seg.start_values == (300.0, 0.0)
    assert float(seg.at(np.array(1.0))) == pytest.approx(300.0, abs=1e-12)


@pytest.mark.parametrize(("labels", "values", "kind"), [
    (["dc", "amplitude"], [1.0, 2.0], "layout"),                     # no frequency
    (["dc", "amplitude", "frequency"], [1.0, 2.0], "layout"),        # wrong length
    (["dc", "amplitude", "frequency", "colour"], [1, 2, 3, 4], "layout"),
    (["dc", "amplitude", "frequency", "dc"], [1, 2, 3, 4], "layout"),
    (["dc", "amplitude", "frequency"], [1000.0, 100.0, math.nan], "not_finite"),
    (["dc", "amplitude", "frequency"], [1000.0, 100.0, math.inf], "not_finite"),
    (["dc", "amplitude", "frequency"], [1000.0, 100.0, -5.0], "frequency"),
    (["dc", "amplitude", "frequency"], [1000.0, 100.0, 600.0], "frequency"),   # above 500 Hz
    (["dc", "amplitude", "frequency"], [4900.0, 200.0, 50.0], "limits"),
    (["dc", "amplitude", "frequency"], [100.0, 200.0, 50.0], "limits"),
    (["dc", "amplitude", "frequency"], [1000.0, -1.0, 50.0], "limits"),
    (["dc", "amplitude", "frequency", "sweep_rate", "sweep_to"], [1e3, 1e2, 50, 1, 20], "sweep"),
    (["dc", "amplitude", "frequency", "ramp_time"], [1e3, 1e2, 50, -1], "ramp"),
    (["dc", "amplitude", "frequency", "phase"], [1e3, 1e2, 50, 1e9], "phase"),
])
def test_bad_waveform_commands_are_refused_by_kind(labels, values, kind):
    with pytest.raises(CommandRefused) as refused:
        from_fields(labels, values).check(0.0, 5000.0, 500.0)
    assert refused.value.kind == kind
    assert "\n" not in str(refused.value) and "waveform" in str(refused.value)


def test_a_good_command_passes_and_round_trips_through_its_fields():
    cmd = from_fields(["frequency", "dc", "amplitude", "start"], [63.0, 1740.0, 1740.0, 2.5])
    cmd.check(0.0, 5000.0, 500.0)
    assert cmd == WaveformCommand(dc=1740.0, amplitude=1740.0, frequency=63.0, start=2.5)
    assert from_fields(*cmd.fields()) == cmd


def test_an_applied_state_gives_back_the_same_segment():
    assert segment_from_state(applied_state(SWEEP, SWEEP.start)) == SWEEP
    held = sg.Constant(value=1234.5)
    assert segment_from_state(applied_state(held, 3.0)) == held


@pytest.mark.parametrize("signal", [
    sg.Cosine(dc=1740, ac=1740, freq=63, phase=0.3),
    sg.FixedPower(rms=2131.1, ratio=0.4, freq=50),
    sg.Chirp(dc=1000, ac=500, f_start=10, f_end=90, duration=2.0, start=0.5, phase=0.1),
    sg.Chirp(dc=0, ac=1, f_start=120, f_end=0, duration=3.0),
    sg.Step(before=100, after=2000, time=0.7),
    sg.Ramp(start_v=0, end_v=3000, t_start=0.2, t_end=1.2),
    sg.Piecewise(times=(0.0, 0.5, 1.0, 2.0), values=(0.0, 1000.0, -200.0, 50.0)),
    sg.Piecewise(times=(0.0, 0.5, 1.0, 2.0), values=(0.0, 1000.0, -200.0, 50.0), hold=True),
], ids=lambda s: s.kind)
def test_a_scene_drive_as_settings_gives_the_drive(signal):
    """The settings of schedule(), applied in turn from a held 0 V, give the signal."""
    segments, previous, offset = [], sg.Constant(value=0.0), 0.0
    for at, command in schedule(signal):
        previous = continue_segment(previous, offset, command, at)
        offset = command.phase
        segments.append((at, previous))
    t = np.linspace(0.0, 4.0, 40001)
    v = np.empty_like(t)
    for i, (at, seg) in enumerate(segments):
        end = segments[i + 1][0] if i + 1 < len(segments) else np.inf
        inside = (t >= at) & (t < end)
        v[inside] = seg.at(t[inside])
    np.testing.assert_allclose(v, signal.at(t), atol=1e-8 * 3000)


def _from_rest(method: str, start: float, duration: float):
    """Case (a) at rest and 0 V until ``start``, then its drive as a waveform
    command; and the offline run of the scene from rest. Both sample lists."""
    base = scenes.load("paper_case_a")
    overrides = {"initial": "rest", "integrator.method": method}
    offline = scenes.with_overrides(base, overrides).simulator(sample_period=1e-3)
    reference = offline.run(duration)
    held = scenes.with_overrides(base, {**overrides, "drive.I": {"kind": "constant", "value": 0.0}})
    sim = held.simulator(sample_period=1e-3)
    parts = [sim.advance(start)]
    (_, command), = schedule(base.drive[0])
    samples, _ = sim.set_waveform(0, command, at_time=start)
    parts += [samples, sim.advance(start + duration, exact=True)]
    live = Samples.concat(parts)
    return reference, live.data[live.t > start + 1e-9][:len(reference)]


@pytest.mark.parametrize("method", ["dop853", "taylor", "rk4"])
def test_a_waveform_from_rest_equals_the_offline_run(method):
    """The device at rest from 0 to 0.3 s, then case (a)'s drive as a waveform
    command: the same readings as the offline run from rest (the same steps
    after the start, so equal to rounding)."""
    reference, live = _from_rest(method, 0.3, 0.5)
    np.testing.assert_allclose(live[:, 0] - 0.3, reference.t, atol=1e-12)
    d, ref = live[:, 1], reference.column("d_I")
    rms = np.sqrt(np.mean((d - ref) ** 2)) / np.sqrt(np.mean((ref - ref[0]) ** 2))
    assert rms < 1e-9, rms


def test_the_taylor_method_follows_a_swept_ramped_segment():
    """The Taylor series of a segment (sweep, ramp, the sweep's end inside
    the run) against dop853 at a tight tolerance."""
    base = scenes.load("paper_case_a")
    segment = {"kind": "waveform", "dc": 1500.0, "amplitude": 1200.0, "freq": 40.0,
               "sweep_rate": 40.0, "sweep_to": 60.0, "ramp_time": 0.2, "dc_from": 0.0,
               "amplitude_from": 0.0, "start": 0.0}
    runs = {}
    for method, extra in (("taylor", {}), ("dop853", {"integrator.rtol": 1e-13,
                                                      "integrator.atol": 1e-15})):
        scene = scenes.with_overrides(base, {"initial": "rest", "drive.I": segment,
                                             "integrator.method": method, **extra})
        runs[method] = scene.simulator(sample_period=1e-3).run(1.0).column("d_I")
    np.testing.assert_allclose(runs["taylor"], runs["dop853"], atol=2e-9)


def test_a_waveform_recording_replays_bit_for_bit(tmp_path):
    """A recording of a run driven by waveform commands (a frequency change,
    a ramp, a sweep) is replayed to the last bit from its applied states."""
    path = tmp_path / "w.mcap"
    settings = [*SETTINGS, (0.62, 0, WaveformCommand(dc=2000.0, amplitude=1000.0, frequency=58.0,
                                                    ramp_time=0.05))]
    _waveform_recording(path, 1.11e-3, settings, 1.0)
    recording = read(path)
    assert len(recording.states) == len(settings)
    result = compare(recording)
    assert result.identical, result.as_dict()
    assert sum(result.compared) > 1500


#: waveform settings (time s, membrane, command): a start, a frequency change, a sweep on II
SETTINGS = [(0.05, 0, WaveformCommand(dc=1740.0, amplitude=1740.0, frequency=61.5)),
            (0.3, 0, WaveformCommand(dc=1740.0, amplitude=1740.0, frequency=58.0)),
            (0.4, 1, WaveformCommand(dc=1000.0, amplitude=500.0, frequency=30.0,
                                     sweep_rate=50.0, ramp_time=0.1))]


def _waveform_recording(path, gap: float, settings=SETTINGS, duration: float = 0.8) -> None:
    """A device of gap ``gap`` (m) at rest and 0 V, then driven by the
    waveform ``settings`` for ``duration`` s, recorded as a node records it:
    every sample, every applied state."""
    scene = scenes.with_overrides(scenes.load("paper_case_a"), {
        "initial": "rest", "device.gap": gap, "drive.I": {"kind": "constant", "value": 0.0}})
    sim = scene.simulator(sample_period=1e-3)
    with Recorder(path, scene, sim, background=False) as recorder:
        for at, side, command in settings:
            recorder.on_samples(sim.advance(at))
            samples, segment = sim.set_waveform(side, command, at_time=at)
            recorder.on_samples(samples)
            recorder.on_applied_state(side, applied_state(segment, sim.t))
        recorder.on_samples(sim.advance(duration))


def test_fit_reads_the_waveforms_of_a_recording(tmp_path, capsys):
    """fit takes the waveform segments the device applied: from a start 4 %
    off it finds the recorded gap (float32 readings: to 1e-5)."""
    import json

    from mcdea_sim import cli
    from mcdea_sim.studies import fit

    path = tmp_path / "w.mcap"
    _waveform_recording(path, 1.11e-3)
    data = fit.read_measurements(path)
    assert [type(c[2]).__name__ for c in data.commands] == ["Waveform"] * 3
    code = cli.main(["fit", str(path), "--params", "device.gap", "--set", "device.gap=1.155e-3",
                     "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0, report
    gap = report["parameters"]["device.gap"]
    assert abs(gap["fitted"] / 1.11e-3 - 1) < 1e-5, gap
    assert report["rms_after"] < 0.01 * report["rms_before"]


def test_the_offline_twin_follows_waveforms(tmp_path, capsys):
    """The twin's members take the waveform segments the device applied:
    from a start 8 % off, 2 um laser noise, it ends within 1 % of the
    recorded gap, the truth within 2 of its std, and OK."""
    import json

    from mcdea_sim import cli

    path = tmp_path / "w.mcap"
    _waveform_recording(path, 1.11e-3, duration=3.0)
    code = cli.main(["twin", str(path), "--params", "device.gap", "--set", "device.gap=1.2e-3",
                     "--noise", "2e-6", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0, report
    gap = report["estimates"]["device.gap"]
    assert gap["true"] == 1.11e-3
    assert abs(gap["relative_error"]) < 0.01 and gap["within_2_std"], gap
    assert report["level"] == "OK", report["transitions"]
    assert report["counts"]["commands"] == 3


COMMAND_FILE = """\
- {time: 0.2, membrane: I, waveform: {dc: 1740, amplitude: 1740, frequency: 61.5}}
- {time: 0.7, membrane: I, waveform: {dc: 1740, amplitude: 1740, frequency: 58.0, sweep_rate: -2.0}}
- {time: 0.9, membrane: II, volts: 800}
"""


def test_run_takes_timed_commands_as_the_device_does(tmp_path, capsys):
    """``run --commands``: the samples of the same commands given to the
    simulator in Python; ``--record`` of them replays bit for bit."""
    from mcdea_sim import cli
    from mcdea_sim.recording.replay import record_run

    path = tmp_path / "c.yaml"
    path.write_text(COMMAND_FILE)
    rest = ["--set", "initial=rest", "--set", "drive.I={kind: constant, value: 0}"]
    out, rec = tmp_path / "c.npz", tmp_path / "c.mcap"
    assert cli.main(["run", "paper_case_a", *rest, "--duration", "1.2", "--commands", str(path),
                     "--out", str(out), "--record", str(rec)]) == 0
    scene = scenes.load("paper_case_a", {"initial": "rest",
                                         "drive.I": {"kind": "constant", "value": 0.0}})
    commands = [(0.2, 0, WaveformCommand(dc=1740.0, amplitude=1740.0, frequency=61.5)),
                (0.7, 0, WaveformCommand(dc=1740.0, amplitude=1740.0, frequency=58.0,
                                         sweep_rate=-2.0)),
                (0.9, 1, 800.0)]
    expected = record_run(scene.simulator(), 1.2, None, commands)
    got = np.load(out)
    np.testing.assert_array_equal(got["t"], expected.t)
    np.testing.assert_array_equal(got["d_I"], expected.column("d_I"))
    np.testing.assert_array_equal(got["v_II"], expected.column("v_II"))
    assert compare(read(rec)).identical
    capsys.readouterr()


@pytest.mark.parametrize(("text", "says"), [
    ("- {time: 0.2, membrane: III, volts: 1}", "membrane = 'III': allowed values are I, II"),
    ("- {time: -1, membrane: I, volts: 1}", "time = -1: expected a time in s, 0 or more"),
    ("- {time: 1, membrane: I, volts: 1, waveform: {dc: 1}}", "give either volts or waveform"),
    ("- {time: 1, membrane: I, colour: red}", "unknown field 'colour'"),
    ("- {time: 1, membrane: I, waveform: {dc: 1000, amplitude: 10, frequency: .nan}}",
     "waveform.frequency = nan: must be a finite number"),
    ("- {time: 1, membrane: I, waveform: {dc: 1000, amplitude: 10, frequency: 5, start: 2}}",
     "its time is the entry's time"),
    ("{time: 1}", "expected a list of commands"),
])
def test_bad_command_files_are_refused_in_one_line(tmp_path, capsys, text, says):
    from mcdea_sim import cli

    path = tmp_path / "c.yaml"
    path.write_text(text + "\n")
    assert cli.main(["run", "paper_case_a", "--duration", "0.1", "--commands", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
