"""The resonance tracker against references it does not use.

* the frequency it locks to against the frequency of the largest steady
  amplitude of fixed-frequency runs (an ensemble of plain runs at a grid of
  frequencies, amplitude after the transients) at the same device values
  and AC amplitude; the amplitude it holds against the half peak-to-peak of
  the simulated displacement;
* the drive it commands against the applied voltage the simulator samples
  (no jump at a frequency change, the phase between the two membranes);
* the mode against the motion of the two magnets;
* the fold: a frequency limit never passed, a drop to the lower branch
  seen in the simulated displacement;
* ``mcdea-sim control``: strict JSON, status and exit code, bad input in one line.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mcdea_sim import cli, scenes
from mcdea_sim.analysis import sweep_envelope
from mcdea_sim.ensemble import Ensemble
from mcdea_sim.simulator import Samples
from mcdea_sim.studies import control, experiments

#: the primary in-phase peak of case (a) lies near 62.3 Hz at a 1 mm amplitude
#: (docs/orbits.md: peak 3 near 63 Hz at the full drive); the tracker starts 3 Hz off
PEAK_NEAR = 62.3


def track(scene_name: str, duration: float, overrides=None, **params):
    scene = scenes.load(scene_name, overrides or {})
    tracker = control.tracker_for_scene(scene, control.TrackerParams(**params))
    sim = scene.simulator()
    states, kept = control.run_tracker(sim, tracker, duration, keep_samples=True)
    return scene, tracker, sim, states, Samples.concat(kept)


def half_peak_to_peak(samples: Samples, column: str, since: float) -> float:
    x = samples.column(column)[samples.t >= since]
    return 0.5 * float(np.ptp(x))


def steady_peak(scene: scenes.Scene, ac: float, centre: float, half_width: float = 1.0,
                step: float = 0.05, settle: float = 3.0, window: float = 1.0) -> float:
    """The frequency of the largest steady amplitude of ``d_I`` (Hz): plain
    runs at fixed frequencies around ``centre``, the amplitude after
    ``settle`` s, the grid's best refined by a parabola through it and its
    neighbours."""
    freqs = np.arange(centre - half_width, centre + half_width + 1e-9, step)
    lanes = [scenes.with_overrides(scene, {"drive.freq": float(f), "drive.I.ac": ac}).simulator()
             for f in freqs]
    amplitudes = np.array([half_peak_to_peak(s, "d_I", settle)
                           for s in Ensemble(lanes).run(settle + window)])
    i = int(np.argmax(amplitudes))
    assert 0 < i < len(freqs) - 1, "the peak is at the edge of the scan"
    a, b, c = amplitudes[i - 1:i + 2]
    return float(freqs[i] + 0.5 * step * (a - c) / (a - 2 * b + c))


# ---- against the steady-state scan -------------------------------------------------------
@pytest.mark.parametrize("offset", [-3.0, 3.0])
def test_locks_within_2_s_on_the_peak_of_a_steady_scan(offset):
    setpoint = 1.0e-3
    scene, tracker, sim, states, samples = track(
        "paper_case_a", 4.0, {"drive.freq": PEAK_NEAR + offset}, setpoint=setpoint)
    assert tracker.lock_time is not None and tracker.lock_time <= 2.0, states[-1].why_not
    last = [s for s in states if s.time >= 3.0]
    assert all(s.locked for s in last), [s.why_not for s in last if not s.locked]
    tracked = float(np.mean([s.frequency for s in last]))
    ac = float(np.mean([s.ac for s in last]))
    reference = steady_peak(scene, ac, tracked)
    assert abs(reference - (PEAK_NEAR + offset)) >= 2.8       # it did start 3 Hz off
    assert abs(tracked - reference) <= 0.2, (tracked, reference)
    amplitude = half_peak_to_peak(samples, "d_I", 3.0)
    assert abs(amplitude / setpoint - 1.0) <= 0.02, amplitude
    assert samples.valid.all() and not sim.events


def test_a_set_point_it_cannot_reach_is_not_a_lock():
    """With the AC amplitude capped far below what the set-point needs, the
    amplitude stays short of it, the drive stays at the cap and it never locks."""
    setpoint = 1.0e-3
    _, tracker, _, states, samples = track("paper_case_a", 3.0, {"drive.freq": 62.0},
                                           setpoint=setpoint, ac_limit=200.0)
    assert tracker.lock_time is None
    assert "AC amplitude at its limit" in states[-1].why_not
    assert max(s.next_ac for s in states) <= 200.0
    assert half_peak_to_peak(samples, "d_I", 2.0) < 0.9 * setpoint


# ---- the drive it commands, in the applied voltage ---------------------------------------
def test_frequency_changes_are_phase_continuous():
    """The applied voltage never jumps: between two samples it moves at most
    as fast as the cosine can (2 pi f ac dt), at every one of the frequency
    changes; and the tracker's phase reference is the simulator's drive phase."""
    _, tracker, sim, states, samples = track("paper_case_a", 1.5, {"drive.freq": 59.3})
    changes = sum(1 for s in states if s.next_frequency != s.frequency)
    assert changes > 10
    phi = samples.column("phi_I")
    dt = np.diff(samples.t)
    f_top = max(s.frequency for s in states) + 0.6
    ac_top = max(max(s.ac, s.next_ac) for s in states)
    bound = 2 * math.pi * f_top * ac_top * dt * 1.05 + 1e-9
    assert np.all(np.abs(np.diff(phi)) <= bound)
    drive_phase = float(sim.signals[0].running_phase(np.array(sim.t)))
    assert abs(math.remainder(drive_phase - float(tracker.reference_phase(sim.t)),
                              2 * math.pi)) < 1e-6


@pytest.mark.parametrize("mode, drive_sign, motion_sign", [("in_phase", -1, 1),
                                                            ("anti_phase", 1, -1)])
def test_the_mode_sets_the_phase_between_the_drives_and_the_motion(mode, drive_sign,
                                                                    motion_sign):
    """Case (c) (the scene drives II 90 deg after I): in phase, the two AC
    voltages are opposite and the magnets move together; anti-phase, the
    voltages are equal and the magnets move against each other."""
    start = {"in_phase": 60.0, "anti_phase": 79.0}[mode]
    *_, states, samples = track("paper_case_c", 3.0, {"drive.freq": start}, mode=mode)
    assert states[-1].locked, states[-1].why_not
    late = samples.t >= 2.5
    ac_i, ac_ii = (samples.column(c)[late] - samples.column(c)[late].mean()
                   for c in ("phi_I", "phi_II"))
    assert np.corrcoef(ac_i, ac_ii)[0, 1] == pytest.approx(drive_sign, abs=1e-6)
    d_i, d_ii = (samples.column(c)[late] - samples.column(c)[late].mean()
                 for c in ("d_I", "d_II"))
    assert np.sign(np.corrcoef(d_i, d_ii)[0, 1]) == motion_sign


def test_demodulation_of_a_known_signal():
    phase = 2 * math.pi * 62.0 * np.arange(0, 4 / 62.0, 1 / 2000.0) + 0.3
    x = 1e-3 + 2e-4 * np.cos(phase - 1.2) + 5e-5 * np.cos(2 * phase + 0.4)
    amplitude, lag = control.demodulate(phase, x)
    assert amplitude == pytest.approx(2e-4, rel=1e-9) and lag == pytest.approx(-1.2, abs=1e-9)


# ---- the fold --------------------------------------------------------------------------
def test_a_given_frequency_limit_is_never_passed():
    """With f_max below the resonance the frequency stops there, and the run
    ends unlocked saying so."""
    f_max = 61.5
    *_, states, _ = track("paper_case_a", 2.0, {"drive.freq": 59.3}, f_max=f_max)
    assert max(max(s.frequency, s.next_frequency) for s in states) <= f_max
    assert states[-1].frequency == f_max
    assert not states[-1].locked and "highest frequency" in states[-1].why_not


def test_a_drop_to_the_lower_branch_is_found_and_recovered():
    """Case (c), anti-phase mode at 2 mm: the peak bends far to higher
    frequencies and the approach overshoots its fold. The displacement
    falls to well under half the set-point after reaching it (seen in the
    samples), the tracker says so, never goes past the fold it found, and
    locks again on the upper branch."""
    setpoint = 2.0e-3
    _, tracker, _, states, samples = track("paper_case_c", 10.0, {"drive.freq": 82.0},
                                           mode="anti_phase", setpoint=setpoint)
    assert tracker.drops
    drop = tracker.drops[0]
    windows = [(t, half_peak_to_peak(Samples(samples.data[m], samples.valid[m]), "d_I", t))
               for t in np.arange(0.5, drop + 0.5, 0.1)
               if (m := (samples.t >= t) & (samples.t < t + 0.1)).any()]
    reached = next(t for t, a in windows if a >= setpoint)
    assert min(a for t, a in windows if t > reached) < 0.5 * setpoint
    assert "dropped to the lower branch" in next(s for s in states if s.time == drop).why_not
    after = [s for s in states if s.time >= drop]
    assert all(s.next_frequency <= s.f_max for s in after)
    assert states[-1].locked, states[-1].why_not
    assert abs(half_peak_to_peak(samples, "d_I", 9.0) / setpoint - 1.0) <= 0.02


def forward_sweep(scene: scenes.Scene, f_from: float, f_to: float, rate: float = 0.5):
    """A plain forward sweep of the scene's drive (its AC amplitude as it
    is): (drive frequency, amplitude of ``d_I``) in windows of 0.25 s."""
    swept = experiments.sweep(scene, f_from, f_to, rate)
    _, freq, amplitude = sweep_envelope(swept.samples.t, swept.samples.column("d_I"),
                                        swept.drive_hz, 0.25)
    return freq, amplitude


def test_near_the_fold_at_full_drive_the_viscosity_drift_never_drops_it():
    """Case (a)'s in-phase peak at full drive (AC = DC = 1740 V) ends at a
    fold: a forward sweep rides the upper branch up to it, then falls to
    the lower branch. The set-point is 93 % of the largest upper-branch
    amplitude of that sweep at the end of drift_viscosity (600 Pa s, the
    most damped: the highest set-point that stays within reach throughout),
    so by the end the drive is near full and the tracker sits just under
    the fold. Over the whole drift the simulated displacement never falls
    towards the lower branch (every 0.1 s window within 2 % of the
    set-point after the lock), the tracker sees no drop and stays locked."""
    scene = scenes.load("drift_viscosity")
    end = scenes.with_overrides(scene, {"changes": [], "effects.viscosity.eta": 600.0})
    freq, amplitude = forward_sweep(end, 61.0, 65.0)
    top = int(np.argmax(amplitude))
    beyond = amplitude[(freq > freq[top]) & (freq <= freq[top] + 1.0)]
    assert beyond.min() < 0.6 * amplitude[top], "no fold: the sweep does not fall past its peak"
    setpoint = 0.93 * float(amplitude[top])
    _, tracker, sim, states, samples = track("drift_viscosity", 60.0, setpoint=setpoint)
    assert tracker.lock_time is not None and tracker.lock_time <= 2.0, states[-1].why_not
    unlocked = [(round(s.time, 2), s.why_not) for s in states if s.time >= 2.0 and not s.locked]
    assert not unlocked, unlocked[:5]
    assert not tracker.drops
    d = samples.column("d_I")
    windows = [0.5 * float(np.ptp(d[(samples.t >= t) & (samples.t < t + 0.1)]))
               for t in np.arange(2.0, 59.95, 0.1)]
    assert min(windows) >= 0.98 * setpoint and max(windows) <= 1.02 * setpoint, (
        min(windows) / setpoint, max(windows) / setpoint)
    full = tracker.drive.dc[0]
    assert states[-1].ac >= 0.9 * full, (states[-1].ac, full)      # near full drive at the end
    assert samples.valid.all() and not sim.events


# ---- the command ---------------------------------------------------------------------------
def run_cli(argv, capsys):
    capsys.readouterr()
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip().splitlines()


def strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("duration, code", [(3.0, 0), (0.5, 3)])
def test_the_json_report_says_whether_it_ended_locked(capsys, duration, code):
    got, out, err = run_cli(["control", "paper_case_a", "--controller", "resonance",
                             "--set", "drive.freq=60", "--duration", duration, "--json"], capsys)
    assert got == code, err
    report = strict_json(out)
    st = report["status"]
    assert st["exit_code"] == code and st["ok"] == (code == 0)
    assert report["final"]["locked"] == (code == 0)
    assert [p["kind"] for p in st["problems"]] == ([] if code == 0 else ["not_locked"])
    assert len([line for line in err if ": warning: " in line]) == len(st["problems"])
    rows = report["per_second"]
    assert [math.floor(r["time"]) for r in rows] == list(range(len(rows)))
    for key in ("time", "frequency", "phase_error", "amplitude", "setpoint", "locked", "why_not"):
        assert key in rows[-1]
    if code == 0:
        assert report["lock_time_s"] <= 2.0 and rows[-1]["why_not"] == ""
        assert report["lock_time_s"] <= report["locked_since_s"] <= rows[-1]["time"]
    else:
        assert report["lock_time_s"] is None and report["locked_since_s"] is None


def test_the_text_output_has_a_row_a_second(capsys):
    got, out, err = run_cli(["control", "paper_case_a", "--set", "drive.freq=60",
                             "--duration", "3"], capsys)
    assert got == 0, err
    rows = [line.split() for line in out.splitlines() if line[:1] == " " and
            line.split()[0][0].isdigit()]
    assert len(rows) == 3 and rows[-1][-1] == "yes"
    assert abs(float(rows[-1][2]) - 1.0) < 0.02      # amplitude, mm


@pytest.mark.parametrize("argv, named", [
    (["--setpoint", "nan"], "--setpoint"),
    (["--setpoint", "-1e-3"], "--setpoint"),
    (["--setpoint", "0"], "--setpoint"),
    (["--setpoint", "abc"], "--setpoint"),
    (["--mode", "sideways"], "--mode"),
    (["--duration", "0"], "--duration"),
    (["--duration", "-2"], "--duration"),
    (["--duration", "inf"], "--duration"),
    (["--controller", "pid"], "--controller"),
    (["--measure", "III"], "--measure"),
    (["--f-max", "nan"], "--f-max"),
    (["--set", "drive.I.ac=-5"], "drive.I.ac"),
])
def test_bad_input_is_one_line_exit_2_before_any_simulation(capsys, monkeypatch, argv, named):
    def refuse(*args, **kwargs):
        raise AssertionError("a simulator was built for a bad input")
    monkeypatch.setattr(scenes.Scene, "simulator", refuse)
    code, _, err = run_cli(["control", "paper_case_a", *argv], capsys)
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("mcdea-sim: error: ") and named in err[0], err


@pytest.mark.parametrize("argv, named", [
    (["paper_case_a", "--setpoint", "0.02"], "--setpoint"),        # beyond the drive's reach
    (["free_oscillation"], "nothing to track"),
    (["paper_case_a", "--f-max", "50"], "--f-max"),                # the start above f_max
])
def test_a_set_point_or_scene_it_cannot_track_is_one_line_exit_2(capsys, argv, named):
    code, _, err = run_cli(["control", *argv], capsys)
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("mcdea-sim: error: ") and named in err[0], err


# ---- the drift scenes (slow: 60 s each) ------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name, key", [("drift_viscosity", "effects.viscosity.eta"),
                                       ("drift_gap", "device.gap")])
def test_the_drift_scenes_stay_locked_on_the_moving_peak(name, key):
    """The whole 60 s drift: locked from 2 s to the end; at 20, 40 and 60 s
    the tracked frequency within 0.2 Hz of a steady scan at the device values
    of that moment (the drift frozen there) and the amplitude within 2 %."""
    setpoint = 1.0e-3
    scene, tracker, sim, states, samples = track(name, 60.0, setpoint=setpoint)
    assert tracker.lock_time is not None and tracker.lock_time <= 2.0
    assert all(s.locked for s in states if s.time >= 2.0)
    assert not tracker.drops
    values = {c.time: c.value for c in sim.parameter_changes if c.key == key}
    times = np.array(sorted(values))
    for t in (20.0, 40.0, 60.0):
        near = [s for s in states if t - 0.5 <= s.time <= t]
        tracked = float(np.mean([s.frequency for s in near]))
        ac = float(np.mean([s.ac for s in near]))
        value = values[float(times[times <= t - 0.25][-1])]
        frozen = scenes.with_overrides(scene, {"changes": [], key: value})
        reference = steady_peak(frozen, ac, tracked)
        assert abs(tracked - reference) <= 0.2, (t, tracked, reference)
        m = (samples.t >= t - 0.5) & (samples.t <= t)
        amplitude = 0.5 * float(np.ptp(samples.column("d_I")[m]))
        assert abs(amplitude / setpoint - 1.0) <= 0.02, (t, amplitude)


#: ten minutes of drift on case (a): the viscosity up from 420 to 600 Pa s and
#: back, the gap opening from 1.11 to 1.25 mm all along (ramps in steps of 10 ms)
TEN_MINUTES = {"changes": [
    {"at": 0.0, "ramp": {"to": 300.0, "set": {"effects.viscosity.eta": 600.0}, "step": 0.01}},
    {"at": 300.0, "ramp": {"to": 600.0, "set": {"effects.viscosity.eta": 420.0}, "step": 0.01}},
    {"at": 0.0, "ramp": {"to": 600.0, "set": {"device.gap": 1.25e-3}, "step": 0.01}}],
    "run.duration": 600.0}


@pytest.mark.slow
def test_ten_minutes_of_drift_without_a_lost_lock():
    """600 s of drift (the viscosity up and back down, the gap opening):
    once locked (within 2 s) it stays locked to the end, without a drop;
    at 150, 300, 450 and 600 s the tracked frequency within 0.2 Hz of a
    steady scan at the device values of that moment (the drift frozen
    there) and the simulated amplitude within 2 % of the set-point."""
    setpoint = 1.0e-3
    scene, tracker, sim, states, samples = track("drift_viscosity", 600.0, TEN_MINUTES,
                                                 setpoint=setpoint)
    assert tracker.lock_time is not None and tracker.lock_time <= 2.0
    lost = [(round(s.time, 2), s.why_not) for s in states
            if s.time > tracker.lock_time and not s.locked]
    assert not lost, lost[:5]
    assert not tracker.drops
    keys = ("effects.viscosity.eta", "device.gap")
    changes = {key: sorted((c.time, c.value) for c in sim.parameter_changes if c.key == key)
               for key in keys}
    for t in (150.0, 300.0, 450.0, 600.0):
        near = [s for s in states if t - 0.5 <= s.time <= t]
        tracked = float(np.mean([s.frequency for s in near]))
        ac = float(np.mean([s.ac for s in near]))
        frozen = scenes.with_overrides(scene, {"changes": []} | {
            key: [v for at, v in changes[key] if at <= t - 0.25][-1] for key in keys})
        reference = steady_peak(frozen, ac, tracked)
        assert abs(tracked - reference) <= 0.2, (t, tracked, reference)
        m = (samples.t >= t - 0.5) & (samples.t <= t)
        amplitude = 0.5 * float(np.ptp(samples.column("d_I")[m]))
        assert abs(amplitude / setpoint - 1.0) <= 0.02, (t, amplitude)


# ---- reading by reading, as a live loop gets them -------------------------------------------
def stream_run(duration: float, stamp_times: bool, lead: float = 5e-3, late: float = 0.0,
               report: bool = True):
    """The stream tracker fed the 1 kHz samples of case (a) one at a time,
    each window's commands applied ``lead`` after the reading that ends it
    (``late`` s later still: a device that got them after their start and
    started them at once; with ``report`` the tracker is told the segment
    the device made, as the device's applied state tells the node); the
    reading times as a sample grid gives them or as clock stamps in ns give
    them (they differ in the last bits)."""
    scene = scenes.load("paper_case_a", {"drive.freq": 59.3})
    stream = control.StreamTracker(control.tracker_for_scene(scene, control.TrackerParams()),
                                   lead, 1e-3)
    # the membranes hold 0 V until the tracker's first commands (as a device does)
    held = {"drive.I": {"kind": "constant", "value": 0.0}}
    sim = scenes.with_overrides(scene, held).simulator(sample_period=1e-3)
    out, parts = [], []
    start, commands = stream.start(0.02)
    for side, command in commands:
        sim.set_waveform(side, command, at_time=start)
    k = round(sim.t / 1e-3)
    while sim.t < duration:
        k += 1
        samples = sim.advance(k * 1e-3, exact=True)
        parts.append(samples)
        for t, x in zip(samples.t, samples.column("d_I"), strict=True):
            t = round(t * 1e9) * 1e-9 if stamp_times else float(t)
            result = stream.reading(t, float(x))
            if result is not None:
                state, at, commands = result
                out.append((state, at, commands))
                for side, command in commands:
                    before, segment = sim.set_waveform(side, command, at_time=at + late)
                    parts.append(before)
                    if report and side == stream.tracker.reference:
                        stream.applied(segment.start, segment.freq, segment.phase)
                k = round(sim.t / 1e-3)
    return scene, out, Samples.concat(parts)


def test_started_on_a_running_drive_it_takes_the_drive_phase_there():
    """Started 0.3 s into the scene's drive (its phase there not 0), the
    tracker follows the phase the device continues from and locks."""
    scene = scenes.load("paper_case_a", {"drive.freq": 59.3})
    sim = scene.simulator()
    sim.run(0.3)
    tracker = control.tracker_for_scene(scene, control.TrackerParams())
    states, _ = control.run_tracker(sim, tracker, 3.0)
    assert states[-1].locked and tracker.lock_time - 0.3 <= 2.0, states[-1].why_not


def test_a_stream_of_readings_locks_on_the_peak_and_does_not_mind_the_time_base():
    scene, grid, samples = stream_run(3.5, stamp_times=False)
    _, stamped, _ = stream_run(3.5, stamp_times=True)
    # the same windows (a reading on a window's edge in both or in neither): the same
    # frequencies but for the last bits of the times
    assert [s.time for s, _, _ in grid] == pytest.approx([s.time for s, _, _ in stamped], abs=1e-12)
    assert [s.frequency for s, _, _ in grid] == pytest.approx([s.frequency for s, _, _ in stamped],
                                                              rel=1e-12)
    assert all(at > s.time and round(at * 1e3) == pytest.approx(at * 1e3, abs=1e-9)
               for s, at, _ in grid)          # commands start after the window, on the grid
    last = [s for s, _, _ in grid if s.time >= 3.0]
    assert all(s.locked for s in last), [s.why_not for s in last]
    tracked = float(np.mean([s.frequency for s in last]))
    reference = steady_peak(scene, float(np.mean([s.ac for s in last])), tracked)
    assert abs(tracked - reference) <= 0.2, (tracked, reference)
    assert abs(half_peak_to_peak(samples, "d_I", 3.0) / 1e-3 - 1.0) <= 0.02


def test_commands_that_reach_the_device_late_still_track_the_peak():
    """Every command applied 20 ms after its start (the drive runs on at
    the old frequency until then). Told the segments the device made (as
    the node is by the device's applied states), the stream tracker ends on
    the frequency it ends on with commands on time and on the steady scan's
    peak, the amplitude on the set-point; not told, its phase reference
    slips at every late frequency change and it ends well off (so the
    lateness matters here)."""
    scene, on_time, _ = stream_run(4.5, stamp_times=True)
    _, told, samples = stream_run(4.5, stamp_times=True, late=20e-3)
    _, blind, _ = stream_run(4.5, stamp_times=True, late=20e-3, report=False)

    def final(run):
        return float(np.mean([s.frequency for s, _, _ in run if s.time >= 4.0]))
    assert any(s.locked for s, _, _ in told)
    assert abs(final(told) - final(on_time)) <= 0.02, (final(told), final(on_time))
    last = [s for s, _, _ in told if s.time >= 4.0]
    reference = steady_peak(scene, float(np.mean([s.ac for s in last])), final(told))
    assert abs(final(told) - reference) <= 0.2, (final(told), reference)
    assert abs(half_peak_to_peak(samples, "d_I", 4.0) / 1e-3 - 1.0) <= 0.02
    assert abs(final(blind) - final(on_time)) > 0.1, (final(blind), final(on_time))


@pytest.mark.parametrize("stamp_times", [False, True])
def test_a_reading_on_a_window_edge_is_in_the_window_whatever_the_time_base(stamp_times):
    """A known response (1 mm at 1.0 rad behind a 62.5 Hz drive: windows of
    exactly 64 readings at 1 kHz) read as a sample grid or as ns stamps give
    the time: each window holds the reading on its end, and the phase found
    is the response's."""
    scene = scenes.load("paper_case_a", {"drive.freq": 62.5})
    stream = control.StreamTracker(control.tracker_for_scene(
        scene, control.TrackerParams(phase_ki=0.0, phase_kp=0.0)), 0.0, 1e-3)
    start, _ = stream.start(0.01)     # 0.01 + 0.064 is 0.074 on the grid, not as stamps
    seen = []
    update = stream.tracker.update

    def spy(t, x, *args, **kwargs):
        seen.append(np.asarray(t).copy())
        return update(t, x, *args, **kwargs)
    stream.tracker.update = spy
    windows = []
    for k in range(1, 300):
        t = round(k * 1e6) * 1e-9 if stamp_times else k * 1e-3
        x = 1e-3 * math.cos(2 * math.pi * 62.5 * (t - start) - 1.0)
        result = stream.reading(t, x)
        if result is not None:
            windows.append((t, result[0]))
    assert len(windows) >= 3
    for times, (t, state) in zip(seen, windows, strict=True):
        # the reading at the window's end is in it, and ends it
        assert len(times) == 64 and times[-1] == pytest.approx(state.time, abs=1e-9), times
        assert t == pytest.approx(state.time, abs=1e-9)
        assert state.phase == pytest.approx(-1.0, abs=1e-9)
        assert state.amplitude == pytest.approx(1e-3, rel=0.02)   # 16 samples a period
