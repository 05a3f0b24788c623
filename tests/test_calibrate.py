"""Calibration targets and ``mcdea-sim calibrate``.

Each kind of target is measured and checked against a measurement that does
not use it: a sweep peak against steady runs at fixed frequencies, a fold
against the jump of a slow sweep, a period doubling and a stable
period-two branch against brute-force runs seeded off the symmetric orbit,
a threshold in a second parameter against one-parameter continuations on
either side of it, an onset's growth rate against the orbit's Floquet
multiplier and its time against the run's own envelope. A synthetic
calibration (targets computed at known values) is recovered within its
stated uncertainty; bad target files are one line and exit code 2."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from mcdea_sim import cli, scenes
from mcdea_sim.ensemble import Ensemble
from mcdea_sim.simulator import Simulator
from mcdea_sim.studies import calibrate, experiments, orbits, targets

PAPER = targets.load("paper")


def _target(name: str, **changes) -> targets.Target:
    import dataclasses
    target = PAPER.target(name)
    if "measure" in changes:
        options = dataclasses.replace(target.measure, **changes.pop("measure"))
        changes["measure"] = options
    return dataclasses.replace(target, **changes)


def _in_phase_ptp(scene: scenes.Scene, duration: float, seed_m: float) -> tuple[float, float]:
    """Peak-to-peak of the in-phase coordinate (d_I + d_II)/2 over the
    second and the last second of a run from the scene's start with d_I
    moved by ``seed_m`` (the symmetric period-one orbit has none)."""
    model = scene.model()
    y0 = scene.initial_state(model).copy()
    y0[0] += seed_m
    sim = Simulator(model, scene.integrator, scene.drive, sample_period=2.5e-4, y0=y0)
    rows = sim.advance(duration, exact=True)
    t, inph = rows.t, 0.5 * (rows.column("d_I") + rows.column("d_II"))
    early = np.ptp(inph[(t >= 1.0) & (t < 2.0)])
    late = np.ptp(inph[t >= duration - 1.0])
    return float(early), float(late)


# ---- the paper's file -------------------------------------------------------------------
def test_the_paper_file_has_every_published_number():
    by_name = {t.name: t for t in PAPER.targets}
    assert [by_name[f"peak_{i}"].value for i in (1, 2, 3, 4)] == [31.0, 41.8, 62.3, 87.0]
    assert [by_name[f"peak_{i}"].measured for i in (1, 2, 3, 4)] == [32.5, 43.5, 63.3, 87.8]
    assert by_name["peak_1"].tolerance == pytest.approx(0.62)        # 2 %
    assert (by_name["fold_A"].value, by_name["fold_A"].tolerance) == (87.1, 1.0)
    assert by_name["peak_5_a"].value == 124.0
    assert (by_name["fold_cusp_b"].value, by_name["period_doubling_b"].value) == (0.3, 0.8)
    assert (by_name["period_doubling_c5"].value, by_name["period_doubling_c6"].value) == (120.5, 165)
    assert by_name["onset_fig15"].value == 8.0
    assert {t.kind for t in PAPER.targets} == set(targets.KINDS)
    assert all(t.source for t in PAPER.targets)
    bounds = {p.key: (p.low, p.high) for p in PAPER.parameters}
    assert bounds["device.mass"][0] < 0.675e-3 and bounds["device.mass"][1] > 1.35e-3


#: the targets the shipped paper scenes meet (docs/calibration.md, README)
MET_BY_THE_SHIPPED_SCENES = {"peak_1", "peak_3", "peak_4", "peak_5_a", "fold_cusp_b",
                             "period_doubling_c5"}


@pytest.mark.slow
def test_the_shipped_scenes_meet_what_the_docs_say():
    """Every target of the paper at the shipped values: met exactly where
    docs/calibration.md says, and the previous values (published_g1.35)
    meet only peak 4 and the cusp."""
    found = calibrate.Evaluator(PAPER, workers=0).evaluate([{}])[0]
    met = {t.name for t in PAPER.targets if t.weight > 0 and targets.met(t, found[t.name])}
    assert met == MET_BY_THE_SHIPPED_SCENES
    before = calibrate.Evaluator(PAPER, {"device.gap": 1.35e-3, "device.mass": 1.35e-3,
                                         "effects.viscosity.eta": 550.0}, workers=0)
    found = before.evaluate([{}])[0]
    assert {t.name for t in PAPER.targets if t.weight > 0
            and targets.met(t, found[t.name])} == {"peak_4", "fold_cusp_b"}


# ---- each kind against an independent measurement -------------------------------------
def test_sweep_peak_against_steady_runs():
    """The primary in-phase peak of the 1 Hz/s sweep lies just above (the
    sweep's lag) the largest steady amplitude of fixed-frequency runs."""
    m = targets.Evaluation().measure(PAPER.target("peak_3"))
    assert m.exists
    freqs = np.arange(62.5, 65.01, 0.25)
    scene = scenes.load("paper_case_a")
    lanes = [scenes.with_overrides(scene, {"drive.freq": float(f)}).simulator(2.5e-4)
             for f in freqs]
    amplitudes = []
    for samples in Ensemble(lanes).run(4.0):
        d = samples.column("d_I")[samples.t >= 3.0]
        amplitudes.append(0.5 * np.ptp(d))
    steady_peak = float(freqs[int(np.argmax(amplitudes))])
    assert steady_peak - 0.25 <= m.value <= steady_peak + 0.6


def test_fold_against_the_jump_of_a_slow_forward_sweep():
    """A forward sweep at 0.2 Hz/s falls off peak 4 just past fold A."""
    m = targets.Evaluation().measure(PAPER.target("fold_A"))
    assert m.exists and len(m.detail["folds"]) == 2
    swept = experiments.sweep(scenes.load("paper_case_a"), 80.0, 90.0, 0.2)
    from mcdea_sim.analysis import sweep_envelope
    _, freq, amp = sweep_envelope(swept.samples.t, swept.samples.column("d_I"),
                                  swept.drive_hz, 0.5)
    jump = float(freq[int(np.argmin(np.diff(amp))) + 1])
    assert m.value < jump < m.value + 0.7


def test_period_doubling_against_seeded_brute_force_runs():
    """Case (c), theta = 0: 0.3 Hz past the located period doubling a 1 nm
    asymmetry grows into the in-phase subharmonic; 0.3 Hz before it, it
    dies out (runs of the scene's own integrator, no orbit code)."""
    m = targets.Evaluation().measure(PAPER.target("period_doubling_c5"))
    assert m.exists
    for offset, grows in ((0.3, True), (-0.3, False)):
        scene = scenes.load("paper_case_c", {"drive.II.phase": 0.0, "drive.freq": m.value + offset})
        early, late = _in_phase_ptp(scene, 8.0, 1e-9)
        assert (late > 10 * early) if grows else (late < early / 10), (offset, early, late)


def _case_c_branch_target(value: float) -> targets.Target:
    """A stable period-two branch of case (c) at theta = 0 (peak 5, deep:
    its subharmonic grows by a factor 10 within about a second)."""
    import dataclasses
    target = _target("peak_5_a", value=value, scene="paper_case_c",
                     set=(("drive.II.phase", 0.0),))
    return dataclasses.replace(target, measure=dataclasses.replace(
        target.measure, start=115.0, end=135.0, max_step=0.02))


def test_period_doubled_branch_against_brute_force_runs():
    """Case (c), theta = 0: inside the stable period-two interval a seeded
    run settles to two alternating Poincare points; 0.5 Hz below it, the
    seed dies out; the measurement gives the interval's end there."""
    ev = targets.Evaluation()
    m = ev.measure(_case_c_branch_target(124.0))
    (lo, hi), = m.detail["stable_period_two"]
    assert m.exists and lo < 124.0 < hi and m.value == 124.0
    below_target = _case_c_branch_target(lo - 0.5)
    below = ev.measure(below_target)
    assert below.value == pytest.approx(lo)
    assert targets.residuals(below_target, below)[0] == pytest.approx(0.5)
    for freq, doubled in ((124.0, True), (lo - 0.5, False)):
        scene = scenes.load("paper_case_c", {"drive.II.phase": 0.0, "drive.freq": freq})
        sim = scene.simulator(sample_period=0.0)
        y = sim.y.copy()
        y[0] += 1e-7
        sim.integrator.reset(0.0, y)
        period = 1.0 / freq
        sim.advance(round(15.0 / period) * period, exact=True)
        points = []
        for _ in range(4):
            sim.advance(sim.t + period, exact=True)
            points.append(sim.y[:2].copy())
        one = np.max(np.abs(points[1] - points[0]))
        two = np.max(np.abs(points[2] - points[0]))
        if doubled:
            assert one > 1e-4 and two < 0.01 * one, (freq, one, two)
        else:
            assert one < 1e-9, (freq, one)


def test_threshold_against_one_parameter_continuations():
    """Case (b) at 400 Pa s: the period-doubling curve in (frequency, AC/DC
    ratio) turns at the threshold; frequency continuations 0.03 above it
    find two period doublings, 0.03 below none."""
    ev = targets.Evaluation({"effects.viscosity.eta": 400.0})
    m = ev.measure(PAPER.target("period_doubling_b"))
    assert m.exists and m.detail["turned"]
    assert 0.6 < m.value < 0.95
    for ratio, count in ((m.value + 0.03, 2), (m.value - 0.03, 0)):
        space = orbits.ParameterSpace("paper_case_b", {"drive.I.ratio": ratio,
                                                       "effects.viscosity.eta": 400.0})
        result = orbits.compute(space, "drive.freq", 118.0, 132.0,
                                orbits.ContinuationOptions(switch=False, ds_max=0.01))
        assert len([b for b in result.bifurcations if b.kind == "period_doubling"]) == count


def test_onset_against_the_floquet_growth_rate_and_the_runs_envelope():
    """Case (c) at 124 Hz from the scene's start with a 1 pm asymmetry (the
    shipped start is exactly symmetric: nothing would grow): the
    subharmonic's growth rate in the run equals f ln|mu| of the period-one
    orbit's multiplier within 1 %, the onset is where the in-phase envelope
    of the run itself reaches half its settled size, and ten times the seed
    sets in ln(10) / rate earlier."""
    seed = 1e-12
    target = _target("onset_fig15", measure={"seed_m": seed})
    m = targets.Evaluation().measure(target)
    assert m.exists and m.detail["settled"]
    rate = m.detail["growth_per_s_floquet"]
    assert m.detail["growth_per_s"] == pytest.approx(rate, rel=0.01)
    larger = targets.Evaluation().measure(_target("onset_fig15", measure={"seed_m": 10 * seed}))
    assert m.value - larger.value == pytest.approx(math.log(10) / rate, rel=0.05)
    scene = scenes.load("paper_case_c", target.overrides)
    sim = scene.simulator(sample_period=2.5e-4)
    y = sim.y.copy()
    y[0] += seed
    sim.integrator.reset(0.0, y)
    rows = sim.advance(target.measure.duration, exact=True)
    inph = 0.5 * (rows.column("d_I") + rows.column("d_II"))
    n = 1000                      # 0.25 s windows
    env = 0.5 * np.ptp(inph[:len(inph) // n * n].reshape(-1, n), axis=1)
    centre = rows.t[:len(inph) // n * n].reshape(-1, n).mean(axis=1)
    crossing = centre[int(np.argmax(env >= 0.5 * np.median(env[-4:])))]
    assert m.value == pytest.approx(crossing, abs=0.3)


# ---- a synthetic calibration ------------------------------------------------------------
#: a narrower continuation for the period doubling of peak 5 (cheaper tests)
NARROW_C5 = {"start": 118.0, "end": 128.0, "max_step": 0.05}


def _small_file(tmp_path, names, keys, measure=None, name="small.yaml"):
    """The paper's file with only the targets ``names`` and parameters
    ``keys`` (its first start), the ``measure`` options of some targets changed."""
    data = yaml.safe_load(PAPER.path.read_text())
    data["targets"] = [t for t in data["targets"] if t["name"] in names]
    for t in data["targets"]:
        t["measure"].update((measure or {}).get(t["name"], {}))
    data["parameters"] = {k: v for k, v in data["parameters"].items() if k in keys}
    data["starts"] = [{k: v for k, v in s.items() if k in keys} for s in data["starts"][:1]]
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return targets.load(path)


def _synthetic_file(tmp_path, names, truth, keys, tolerances, measure=None):
    """A target file whose values are our measurements at ``truth``."""
    small = _small_file(tmp_path, names, keys, measure, "measured.yaml")
    ev = targets.Evaluation(truth)
    data = yaml.safe_load(small.path.read_text())
    for t in data["targets"]:
        m = ev.measure(small.target(t["name"]))
        assert m.exists
        t["value"] = float(m.value)
        t["tolerance"] = tolerances[t["name"]]
    path = tmp_path / "synthetic.yaml"
    path.write_text(yaml.safe_dump(data))
    return targets.load(path)


def _recovered(tfile, keys, truth, max_evaluations):
    evaluator = calibrate.Evaluator(tfile, workers=0)
    result = calibrate.fit(tfile, keys, evaluator, refine=1, max_evaluations=max_evaluations)
    assert result.converged
    for k in keys:
        error = abs(result.best[k] - truth[k])
        sigma = result.analysis["stderr"][k]
        assert error <= sigma, (k, result.best[k], truth[k], sigma)
        assert 0 < sigma < 0.05 * truth[k]
    return result


def test_synthetic_calibration_of_the_mass(tmp_path):
    """Targets computed at m = 1.38 g come back from the shipped 1.35 g
    within the stated standard error (each tolerance one standard deviation)."""
    truth = {"device.mass": 1.38e-3}
    tfile = _synthetic_file(tmp_path, ["period_doubling_c5"], truth, ["device.mass"],
                            {"period_doubling_c5": 0.2}, {"period_doubling_c5": NARROW_C5})
    result = _recovered(tfile, ["device.mass"], truth, 10)
    # one target, one parameter: the standard error is the tolerance over the slope
    slope = result.jacobian[0, 0] * 0.2 / truth["device.mass"]     # Hz per kg
    assert result.analysis["stderr"]["device.mass"] == pytest.approx(0.2 / abs(slope), rel=1e-6)


@pytest.mark.slow
def test_synthetic_calibration_of_gap_mass_and_viscosity(tmp_path):
    """Three parameters from a sweep peak, a fold and two period doublings."""
    truth = {"device.gap": 1.2e-3, "device.mass": 1.38e-3, "effects.viscosity.eta": 480.0}
    names = ["peak_2", "peak_3", "fold_A", "period_doubling_c5", "period_doubling_c6"]
    tol = {"peak_2": 0.1, "peak_3": 0.1, "fold_A": 0.1, "period_doubling_c5": 0.1,
           "period_doubling_c6": 0.3}
    tfile = _synthetic_file(tmp_path, names, {**truth, "effects.viscosity.eta": 480.0},
                            list(truth), tol)
    _recovered(tfile, list(truth), truth, 25)


# ---- the engine -------------------------------------------------------------------------
def test_worker_processes_and_the_cache_give_the_same_measurements(tmp_path):
    tfile = _small_file(tmp_path, ["period_doubling_c5"], ["device.mass"],
                        {"period_doubling_c5": NARROW_C5})
    cache = tmp_path / "points.jsonl"
    point = {"device.mass": 1.37e-3}
    workers = calibrate.Evaluator(tfile, workers=1, cache=cache)
    try:
        (in_worker,) = workers.evaluate([point])
    finally:
        workers.close()
    here = calibrate.Evaluator(tfile, workers=0).evaluate([point])[0]
    assert in_worker["period_doubling_c5"].value == here["period_doubling_c5"].value
    again = calibrate.Evaluator(tfile, workers=0, cache=cache)
    assert again.evaluate([point])[0]["period_doubling_c5"].value == in_worker[
        "period_doubling_c5"].value
    assert (again.computed, again.reused) == (0, 1)
    # another file (or code) is another fingerprint: nothing reused
    other = calibrate.Evaluator(PAPER.subset(["period_doubling_c5"]), workers=0, cache=cache)
    assert other.known == {}


def test_cli_json_and_the_printed_command_measures_the_same(capsys):
    code = cli.main(["calibrate", "paper", "--only", "period_doubling_c5", "--json"])
    assert code == 0
    row, = json.loads(capsys.readouterr().out)["rows"]
    assert row["name"] == "period_doubling_c5" and row["exists"]
    assert row["met"] == (abs(row["ours"] - 120.5) <= 1.5)
    assert row["residual"] == pytest.approx((row["ours"] - 120.5) / 1.5)
    argv = row["command"].split()[1:] + ["--json"]
    assert cli.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    pds = [b["param"] for b in report["bifurcations"] if b["kind"] == "period_doubling"]
    assert min(pds) == pytest.approx(row["ours"], abs=1e-6)


def test_a_fit_that_does_not_converge_says_so(tmp_path, capsys):
    """Exit 3, a warning line and the status in the strict JSON; the report
    file is the printed one; an existing report is not replaced (exit 2)."""
    out = tmp_path / "result.json"
    argv = ["calibrate", "paper", "--fit", "--params", "device.mass", "--only",
            "period_doubling_c5", "--starts", "1", "--refine", "1", "--max-evaluations", "1",
            "--workers", "0", "--json", "--out", str(out)]
    assert cli.main(argv) == 3
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["converged"] is False
    assert [p["kind"] for p in report["status"]["problems"]] == ["not_converged"]
    assert "mcdea-sim calibrate: warning: the fit did not converge" in captured.err
    assert json.loads(out.read_text()) == report
    assert (tmp_path / "result.json.evaluations.jsonl").exists()
    assert cli.main(argv) == 2
    assert "exists; add --force" in capsys.readouterr().err


# ---- bad input ---------------------------------------------------------------------------
GOOD = {
    "name": "t",
    "parameters": {"device.mass": {"low": 1e-3, "high": 2e-3, "why": "x"}},
    "targets": [{"name": "a", "kind": "period_doubling", "source": "Fig. 1", "value": 120.0,
                 "tolerance": 1.0, "scene": "paper_case_c", "set": {"drive.II.phase": 0.0},
                 "measure": {"param": "drive.freq", "start": 115, "end": 130}}],
}


def _mutated(path: str, value):
    data = json.loads(json.dumps(GOOD))
    node = data
    parts = path.split("/")
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    last = parts[-1]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return data


BAD = [
    (_mutated("targets/0/kind", "fol"), "targets[0] (a).kind", "sweep_peak"),
    (_mutated("targets/0/tolerance", KeyError), "targets[0] (a).tolerance", "missing"),
    (_mutated("targets/0/tolerance", "two%"), "targets[0] (a).tolerance", "number"),
    (_mutated("targets/0/tolerance", -1.0), "targets[0] (a).tolerance", "out of range"),
    (_mutated("targets/0/colour", "red"), "targets[0].colour", "allowed"),
    (_mutated("targets/0/measure/pick", "middle"), "measure.pick", "highest"),
    (_mutated("targets/0/measure/max_step", 2.0), "measure.max_step", "out of range"),
    (_mutated("targets/0/measure/bins", 3), "measure.bins", "allowed"),
    (_mutated("targets/0/measure/param", "drive.speed"), "drive.speed", "drive.freq"),
    (_mutated("targets/0/scene", "paper_case_z"), "paper_case_z", "shipped"),
    (_mutated("parameters/device.mass/low", 3e-3), "parameters.device.mass", "below"),
    (_mutated("parameters/device.mass/high", KeyError), "parameters.device.mass.high", "missing"),
    (_mutated("parameters/device.mas", {"low": 1, "high": 2}), "device.mas", "mass"),
    (_mutated("starts", [{"device.mass": 5e-3}]), "starts[0].device.mass", "out of range"),
    (_mutated("targets", []), "targets", "non-empty list"),
    (_mutated("goals", 1), "goals", "allowed: name"),
    ({**GOOD, "targets": [GOOD["targets"][0], GOOD["targets"][0]]}, "(a).name", "twice"),
]


@pytest.mark.parametrize("data, field, allowed", BAD, ids=[b[1] + "-" + b[2] for b in BAD])
def test_bad_target_files_are_one_line_errors(tmp_path, capsys, data, field, allowed):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    assert cli.main(["calibrate", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and allowed in err[0], err


@pytest.mark.parametrize("argv, needle", [
    (["--only", "peak_9"], "--only peak_9: no such target"),
    (["--fit", "--params", "device.colour"], "--params device.colour"),
    (["--fit", "--workers", "-1"], "--workers = -1"),
    (["--fit", "--max-evaluations", "nan"], "--max-evaluations"),
    (["--out", "/proc/x.json"], "--out /proc/x.json"),
    (["--fit", "--params", "device.mass", "--set", "device.mass=1e-3"], "also given with --set"),
    (["--set", "device.gap=-1"], "device.gap"),
    (["--fit", "--params", "device.mass", "--start", "device.mass=x"], "not a number"),
], ids=lambda v: v if isinstance(v, str) else " ".join(v))
def test_bad_options_are_one_line_errors(capsys, argv, needle):
    assert cli.main(["calibrate", "paper", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_not_yaml_and_not_a_mapping(tmp_path, capsys):
    for text, needle in (("targets: [\n", "not valid YAML"), ("- 1\n", "expected a mapping")):
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        assert cli.main(["calibrate", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


def test_a_measurement_that_cannot_run_is_refused_when_read(tmp_path, capsys):
    """A sweep target at 1e-9 Hz/s (120 s of sweep become 1.2e11 s): refused
    when the file is read, one line naming the field, exit 2 (before, the
    run reported status ok with the row's ours null)."""
    data = yaml.safe_load(PAPER.path.read_text())
    peak = next(t for t in data["targets"] if t["name"] == "peak_1")
    peak["measure"]["rate"] = 1e-9
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(data))
    assert cli.main(["calibrate", str(path), "--only", "peak_1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "peak_1.measure.rate/sample_rate" in err[0], err


def test_a_row_that_could_not_be_measured_makes_the_run_not_a_result():
    rows = [{"name": "peak_1", "failure": ""}, {"name": "fold_A", "failure": "no orbit at 80 Hz"}]
    found = calibrate.rows_status(rows)
    assert not found.ok and found.exit_code == 3
    assert [p.kind for p in found.problems] == ["not_measured"]
    assert "fold_A" in found.problems[0].message and "no orbit" in found.problems[0].message
    assert calibrate.rows_status(rows[:1]).ok
