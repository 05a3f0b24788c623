"""``mcdea-sim fit``: parameters identified from recordings and sweep peaks.

References: synthetic measurements from our simulator with known parameters
(noise and quantisation from the sensor model, a seeded generator), bags
written by the ``mcap`` library's ROS 2 writer (not by our recorder) and read
back with the ``mcap`` reader, the lockstep replay of ``mcdea_sim.recording``
for our own recordings, and single simulators for the ensemble lanes."""

from __future__ import annotations

import json

import fit_data as fd
import numpy as np
import pytest

from mcdea_sim import cli, scenes, status
from mcdea_sim.recording import Recorder, read, record_run, resimulate
from mcdea_sim.studies import experiments, fit

NOISE, RESOLUTION = 3e-6, 2e-6


def _refuse(constant):
    """parse_constant of a strict JSON parser: NaN and Infinity are not JSON."""
    raise ValueError(f"not strict JSON: {constant}")
GAP_VISC = {"device.gap": 1.2e-3, "effects.viscosity.eta": 450.0}
GAP_MASS = {"device.gap": 1.25e-3, "device.mass": 1.45e-3}


def _noisy_bag(path, truth, seed=1, **kw):
    samples = fd.simulate(truth)
    readings = fd.laser(samples, NOISE, RESOLUTION, seed)
    fd.write_foreign_bag(path, [samples.t, samples.t], readings, fd.STEP_COMMANDS, **kw)
    return samples, readings


def _check_recovered(result, truth, tolerances, within_two_se=True):
    for key, value in truth.items():
        i = result.keys.index(key)
        fitted, se = result.fitted[i], result.stderr[i]
        assert abs(fitted / value - 1) < tolerances[key], (key, fitted, value)
        if within_two_se:
            assert abs(fitted - value) < 2 * se, (key, fitted, value, se)
        assert se > 0
    assert result.rms_after < result.rms_before


@pytest.mark.parametrize("truth, tolerances", [
    (GAP_VISC, {"device.gap": 0.01, "effects.viscosity.eta": 0.05}),
    (GAP_MASS, {"device.gap": 0.01, "device.mass": 0.01}),
], ids=["gap+viscosity", "gap+mass"])
def test_synthetic_noisy_recording_recovers_the_parameters(tmp_path, truth, tolerances):
    path = tmp_path / "synthetic.mcap"
    _noisy_bag(path, truth)
    data = fit.read_measurements(path, scene="paper_case_a")
    assert data.source == "foreign" and data.time_base == "header stamps"
    assert data.n_readings == 2000 and len(data.commands) == len(fd.STEP_COMMANDS)
    result = fit.fit(data, list(truth))
    _check_recovered(result, truth, tolerances)
    # the residual left is the laser's: noise plus quantisation (uniform, step^2 / 12)
    expected = np.sqrt(NOISE ** 2 + RESOLUTION ** 2 / 12)
    assert result.rms_after == pytest.approx(expected, rel=0.1)
    assert result.runs == result.evaluations * (len(truth) + 1)


@pytest.mark.parametrize("together", [True, False], ids=["ensemble", "one-by-one"])
def test_lanes_equal_single_simulators_with_set_command(together):
    lanes = [{}, {"device.gap": 1.2e-3}, {"effects.viscosity.eta": 300.0, "device.mass": 1.5e-3}]
    base = fd.commanded_scene()
    data = fit.Measurements(fd.__file__, base, 1e-3, 0.0, "rest", [(np.array([0.9]), np.zeros(1))] * 2,
                            sorted(fd.STEP_COMMANDS), "foreign", "", {}, {})
    lane_scenes = [scenes.with_overrides(base, o) for o in lanes]
    for overrides, samples in zip(lanes, fit.simulate_lanes(data, lane_scenes, together)):
        alone = fd.simulate(overrides, duration=0.9)
        n = len(alone) - 2      # the last step of each is cut at its own end
        np.testing.assert_array_equal(samples.data[:n], alone.data[:n])


def _own_recording(path, truth):
    scene = fd.commanded_scene("paper_case_a", truth)
    sim = scene.simulator(1.0 / 2000)
    recorder = Recorder(path, scene, sim, source="offline")
    try:
        record_run(sim, 1.0, recorder, commands=fd.STEP_COMMANDS)
    finally:
        recorder.close()


def test_own_recording_fits_to_float32_rounding(tmp_path):
    """Our recordings are noise-free (float32 readings): the fit's simulation
    at the recorded values is the lockstep replay, bit for bit, and the fit
    lands on them to about 1e-6. The standard errors are not checked here:
    the rounding of a noise-free reading is not independent noise (stretches
    at rest repeat the same rounding), so they come out too small; with laser
    noise (the tests above) the truth lies within two of them."""
    path = tmp_path / "own.mcap"
    _own_recording(path, GAP_VISC)
    # at the recorded values the fit's simulation is the lockstep replay, bit for bit
    data = fit.read_measurements(path)
    assert data.source == "mcdea_sim" and data.sample_period == 1.0 / 2000
    _, _, replayed = resimulate(read(path))
    ours = fit.simulate_lanes(data, [data.scene])[0]
    n = min(len(ours), len(replayed)) - 2
    np.testing.assert_array_equal(ours.data[:n], replayed.data[:n])
    # the mcap library's reader and decoder read the same readings and commands
    other = fit.read_measurements(path, library=True)
    for (t, v), (t2, v2) in zip(data.readings, other.readings):
        np.testing.assert_array_equal(t, t2)
        np.testing.assert_array_equal(v, v2)
    assert data.commands == other.commands and len(data.commands) == len(fd.STEP_COMMANDS)
    # started from the shipped values, the fit finds the recorded ones (noise-free float32 readings)
    start = {"device.gap": 1.35e-3, "effects.viscosity.eta": 550.0}
    data = fit.read_measurements(path, overrides=start)
    result = fit.fit(data, list(start))
    _check_recovered(result, GAP_VISC, {"device.gap": 1e-5, "effects.viscosity.eta": 1e-4},
                     within_two_se=False)
    assert result.rms_after < 1e-9     # float32 spacing at 28 mm is 1.9e-9 m: rounding RMS 0.54e-9


def test_foreign_bag_with_drops_nans_and_a_namespace(tmp_path):
    samples = fd.simulate(GAP_VISC, period=5e-4)
    readings = fd.laser(samples, NOISE, RESOLUTION)
    rng = np.random.default_rng(7)
    times = []
    kept = []
    for side in (0, 1):
        keep = rng.random(len(samples)) > 0.25              # a quarter dropped
        values = readings[side][keep].copy()
        bad = rng.choice(len(values), 40, replace=False)    # REP 117 values
        values[bad[:20]] = np.nan
        values[bad[20:30]] = np.inf
        values[bad[30:]] = -np.inf
        times.append(samples.t[keep])
        kept.append(values)
    path = tmp_path / "foreign.mcap"
    fd.write_foreign_bag(path, times, kept, fd.STEP_COMMANDS, log_delay_ns=300_000,
                         namespace="/rig7")
    data = fit.read_measurements(path, scene="paper_case_a")
    assert data.topics["laser_I"] == "/rig7/laser_I/range"
    assert data.skipped["nonfinite_readings"] == 80
    assert data.n_readings == sum(len(v) for v in kept) - 80
    assert data.time_base == "header stamps"
    result = fit.fit(data, list(GAP_VISC))
    _check_recovered(result, GAP_VISC, {"device.gap": 0.01, "effects.viscosity.eta": 0.05})


def test_cli_fit_json_and_plot(tmp_path, capsys):
    path = tmp_path / "rig.mcap"
    _noisy_bag(path, GAP_VISC)
    plot = tmp_path / "fit.png"
    code = cli.main(["fit", str(path), "--scene", "paper_case_a", "--params",
                     "device.gap,effects.viscosity.eta", "--window", "0.2:", "--json",
                     "--plot", str(plot), "--bounds", "device.gap=1e-3:2e-3"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    gap = report["parameters"]["device.gap"]
    assert abs(gap["fitted"] / 1.2e-3 - 1) < 0.01 and gap["stderr"] > 0
    assert report["skipped"]["outside_window"] > 0
    assert report["rms_after"] < report["rms_before"] and report["runs"] > 0
    assert plot.stat().st_size > 10_000 and not list(tmp_path.glob(".*tmp*"))


def _one_line_error(capsys, argv):
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("mcdea-sim: error:"), err
    return err[0]


def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys):
    good = tmp_path / "rig.mcap"
    _noisy_bag(good, GAP_VISC)
    nan = tmp_path / "nan.mcap"
    fd.write_foreign_bag(nan, [np.arange(1, 50) * 1e-3] * 2, [np.full(49, np.nan)] * 2, [])
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(good.read_bytes()[:len(good.read_bytes()) // 2])
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    plot = tmp_path / "never.png"
    cases = {
        "no usable readings": ["fit", str(nan), "--scene", "paper_case_a", "--params", "device.gap"],
        "no numeric field": ["fit", str(good), "--scene", "paper_case_a", "--params", "device.colour"],
        "does not enable the effect": ["fit", str(good), "--scene", "paper_case_a", "--params",
                               "effects.contact.stiffness"],
        "exclude the start": ["fit", str(good), "--scene", "paper_case_a", "--params", "device.gap",
                              "--bounds", "device.gap=1.2e-3:1.3e-3"],
        "allows device.prestretch only within": [
            "fit", str(good), "--scene", "paper_case_a", "--params", "device.prestretch",
            "--bounds", "device.prestretch=0.5:2"],
        "--scene": ["fit", str(good), "--params", "device.gap"],
        "recover": ["fit", str(truncated), "--scene", "paper_case_a", "--params", "device.gap"],
        "not a readable": ["fit", str(junk), "--scene", "paper_case_a", "--params", "device.gap"],
        "no such recording": ["fit", str(tmp_path / "missing.mcap"), "--scene", "paper_case_a",
                              "--params", "device.gap"],
        "--window": ["fit", str(good), "--scene", "paper_case_a", "--params", "device.gap",
                     "--window", "3:1"],
        "--topics": ["fit", str(good), "--scene", "paper_case_a", "--params", "device.gap",
                     "--topics", "laser_III=/x"],
        "--target-peaks": ["fit", "--target-peaks", "31,40", "--params", "device.gap"],
    }
    for expected, argv in cases.items():
        line = _one_line_error(capsys, [*argv, "--plot", str(plot)] if "--target-peaks" not in argv
                               else argv)
        assert expected in line, (expected, line)
    assert not plot.exists() and not list(tmp_path.glob(".*tmp*"))


def test_default_bounds_stay_inside_what_the_scene_allows():
    scene = scenes.load("paper_case_a")
    keys = ["device.prestretch", "device.gap"]
    start = [fit.parameter_value(scene, k) for k in keys]
    lo, hi = fit.parse_bounds(None, keys, start, [fit.parameter_range(scene, k) for k in keys])
    assert lo[0] == 1.0 and hi[0] == pytest.approx(3.6)        # prestretch >= 1
    assert lo[1] == pytest.approx(start[1] / 3) and hi[1] == pytest.approx(3 * start[1])


def test_a_fit_that_does_not_converge_says_so(tmp_path):
    """One evaluation allowed: the optimizer stops on its evaluation count,
    not its convergence test; the result says so (converged false, the
    reason), where the same fit given its evaluations converges and fits."""
    path = tmp_path / "rig.mcap"
    _noisy_bag(path, GAP_VISC)
    data = fit.read_measurements(path, scene="paper_case_a")
    stopped = fit.fit(data, list(GAP_VISC), max_evaluations=1)
    assert not stopped.converged and not stopped.fitted_ok
    assert stopped.problems[0][0] == "not_converged"
    assert "did not converge" in stopped.problems[0][1]
    report = json.loads(status.dumps(stopped.as_dict()), parse_constant=_refuse)
    assert report["converged"] is False and report["problems"][0]["kind"] == "not_converged"
    done = fit.fit(data, list(GAP_VISC))
    assert done.converged and done.fitted_ok, done.problems


def test_peaks_mode_recovers_the_gap_of_a_sweep():
    """Targets: the peaks of an independent sweep (experiments.sweep, one
    simulator) at a known gap; the fit starts at the shipped gap."""
    truth = 1.15e-3
    scene = scenes.load("paper_case_a")
    swept = experiments.sweep(scenes.load("paper_case_a", {"device.gap": truth}), 0.0, 120.0, 1.0)
    targets = []
    for harmonic, mode in fit.PEAK_KINDS:
        match = [p for p in swept.peaks if p.harmonic == harmonic and p.mode == mode]
        targets.append(max(match, key=lambda p: p.amplitude_m).drive_hz)
    result = fit.fit_peaks(scene, ["device.gap"], targets)
    assert abs(result.fitted[0] / truth - 1) < 0.01, result.as_dict()
    assert result.extra["max_relative_error_after"] < 0.002
    assert result.extra["max_relative_error_before"] > result.extra["max_relative_error_after"]


# ---- --scene with a recording of ours; fits that do not fit -------------------------------
def _cli(capsys, argv):
    """``mcdea-sim`` in this process: (exit code, stdout, stderr lines)."""
    capsys.readouterr()
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip().splitlines()


@pytest.mark.parametrize("recorded, overrides, truth", [
    ("paper_case_a", ["--set", "device.gap=0.0012"], 1.2e-3),     # the scene it was made from
    ("paper_case_d", ["--set", "device.gap=0.00125"], 1.25e-3),   # another drive, same device
], ids=["case-a-as-a", "case-d-as-a"])
def test_scene_with_our_recording_keeps_its_drive(tmp_path, capsys, recorded, overrides, truth):
    """``fit --scene`` on a recording of ours: the scene's device and effect
    values replace the recorded ones (the start of the fit), the recording
    keeps its drive (a cosine, no commands), integrator and sensor, and the
    fit finds the recorded gap from the scene's (float32 readings: to 1e-5). Before, the drive was replaced by 0 V: 1.3348 mm "fitted" for
    case (a) with the residual unchanged, 1.107 mm for case (d)."""
    path = tmp_path / "x.mcap"
    assert _cli(capsys, ["run", recorded, "--duration", "0.5", *overrides, "--record", path])[0] == 0
    data = fit.read_measurements(path, scene="paper_case_a")
    import yaml
    assert yaml.safe_load(read(path).info["scene_yaml"])["device"]["gap"] == truth
    assert data.scene.drive == scenes.load(recorded).drive and len(data.commands) == 0
    assert data.scene.integrator == scenes.load(recorded).integrator
    start = scenes.load("paper_case_a").device.gap
    assert start != truth
    assert data.scene.device.gap == start          # the scene's value: the start of the fit
    code, out, err = _cli(capsys, ["fit", path, "--params", "device.gap", "--scene", "paper_case_a",
                                   "--json"])
    assert code == 0, err
    assert len(err) == 1 and "--scene paper_case_a replaces its device and effect parameters" in err[0]
    assert f"device.gap {truth:g} -> {start:g}" in err[0] and "0 commands" in err[0], err
    report = json.loads(out, parse_constant=_refuse)
    gap = report["parameters"]["device.gap"]
    assert abs(gap["fitted"] / truth - 1) < 1e-5, gap
    assert report["converged"] is True and report["status"]["ok"] is True
    assert report["rms_after"] < 0.01 * report["rms_before"]


def test_scene_with_other_effects_is_refused_for_our_recording(tmp_path, capsys):
    """A scene with another set of effects is another model than the one
    that made the readings: refused in one line, nothing fitted."""
    path = tmp_path / "x.mcap"
    assert _cli(capsys, ["run", "paper_case_a", "--duration", "0.1", "--record", path])[0] == 0
    code, out, err = _cli(capsys, ["fit", path, "--params", "device.gap", "--scene",
                                   "hard/breakdown", "--json"])
    assert code == 2 and out == "" and len(err) == 1, err
    assert "--scene replaces only the device and effect parameters" in err[0]
    assert "breakdown" in err[0]


def test_a_fit_on_pure_noise_says_it_did_not_fit(tmp_path, capsys):
    """Readings that are laser noise around the standoff, nothing the device
    did: the fit does not explain them, and says so: exit code 3, each
    problem one warning line, the JSON (strict: no NaN or Infinity) with
    "converged" and the problems."""
    rng = np.random.default_rng(3)
    t = np.arange(1, 1001) * 1e-3
    noise = [0.030 + 5e-6 * rng.standard_normal(len(t)) for _ in range(2)]
    path = tmp_path / "noise.mcap"
    fd.write_foreign_bag(path, [t, t], noise, fd.STEP_COMMANDS)
    code, out, err = _cli(capsys, ["fit", path, "--scene", "paper_case_a", "--params",
                                   "device.gap,effects.viscosity.eta", "--json"])
    report = json.loads(out, parse_constant=_refuse)
    assert code == 3, err
    kinds = {p["kind"] for p in report["status"]["problems"]}
    assert kinds and kinds <= set(status.KINDS), kinds
    assert "residual_too_large" in kinds, report["status"]
    assert "converged" in report and report["status"]["ok"] is False
    assert len(err) == len(report["status"]["problems"])
    assert all(line.startswith("mcdea-sim fit: warning: ") for line in err), err


def test_stiff_damping_recording_fitted_as_case_a_says_it_did_not_fit(tmp_path, capsys):
    """A hard/stiff_damping recording (viscosity 5.5 MPa s) fitted as
    paper_case_a (its viscosity, default bounds up to 3 times it): the
    viscosity ends at its bound with the residual far above the float32
    rounding the recording allows; both are problems, exit code 3."""
    path = tmp_path / "stiff.mcap"
    assert _cli(capsys, ["run", "hard/stiff_damping", "--duration", "0.2", "--record", path])[0] == 0
    code, out, err = _cli(capsys, ["fit", path, "--scene", "paper_case_a", "--params",
                                   "effects.viscosity.eta", "--json"])
    report = json.loads(out, parse_constant=_refuse)
    kinds = [p["kind"] for p in report["status"]["problems"]]
    assert code == 3 and "at_bound" in kinds and "residual_too_large" in kinds, (kinds, err)
    assert report["parameters"]["effects.viscosity.eta"]["at_bound"] is True
    eta = next(e.params.eta for e in scenes.load("paper_case_a").effects if e.name == "viscosity")
    assert err[0].startswith("mcdea-sim fit: ") and f"eta 5.5e+06 -> {eta:g}" in err[0], err


MULTIARRAY_DEF = """std_msgs/MultiArrayLayout layout
float64[] data
================================================================================
MSG: std_msgs/MultiArrayLayout
std_msgs/MultiArrayDimension[] dim
uint32 data_offset
================================================================================
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
"""


def _range_message(t_ns: int) -> dict:
    return {"header": {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": "x"},
            "radiation_type": 1, "field_of_view": 0.0, "min_range": 0.0, "max_range": 1.0,
            "range": 0.03}


@pytest.mark.parametrize("topic, schema, named", [
    ("/laser_II/range", "std_msgs/msg/Float64", "laser_II needs sensor_msgs/msg/Range"),
    ("/membrane_I/voltage", "sensor_msgs/msg/Range", "membrane_I needs std_msgs/msg/Float64"),
    ("/mcdea/applied_command", "std_msgs/msg/Float64", "must carry std_msgs/msg/Float64MultiArray"),
    ("/mcdea/applied_command", "std_msgs/msg/Float64MultiArray", "has 3 values"),
])
def test_a_topic_of_another_type_is_one_line(tmp_path, capsys, topic, schema, named):
    """A bag (mcap_ros2's writer) whose device topic carries another message
    type than ours: one line naming the topic, exit code 2."""
    from mcap_ros2.writer import Writer
    path = tmp_path / "wrong.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        range_schema = writer.register_msgdef("sensor_msgs/msg/Range", fd.RANGE_DEF)
        definition = {"std_msgs/msg/Float64": fd.FLOAT64_DEF, "sensor_msgs/msg/Range": fd.RANGE_DEF,
                      "std_msgs/msg/Float64MultiArray": MULTIARRAY_DEF}[schema]
        other = writer.register_msgdef(schema, definition)
        value = {"std_msgs/msg/Float64": lambda t: {"data": 1.0},
                 "sensor_msgs/msg/Range": _range_message,
                 "std_msgs/msg/Float64MultiArray": lambda t: {"layout": {"dim": [], "data_offset": 0},
                                                              "data": [1.0, 2.0, 3.0]}}[schema]
        for i in range(50):
            t = 1_700_000_000_000_000_000 + i * 1_000_000
            writer.write_message("/laser_I/range", range_schema, _range_message(t), log_time=t,
                                 publish_time=t)
            writer.write_message(topic, other, value(t), log_time=t, publish_time=t)
        writer.finish()
    code, _, err = _cli(capsys, ["fit", path, "--scene", "paper_case_a", "--params", "device.gap"])
    assert code == 2 and len(err) == 1 and named in err[0] and topic in err[0], err
