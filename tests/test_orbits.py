"""Periodic orbits (mcdea_sim.studies.orbits): monodromy against exp(J T) and
against the variational equations solved by scipy, branch amplitudes
against long fixed-frequency runs of the scene's own integrator, folds
against the jumps of brute-force sweeps, a period doubling against a
seeded brute-force run, two-parameter curves against one-parameter
continuations, the command line's JSON, plot and Rerun file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import integrate, linalg

from mcdea_sim import analysis, cli
from mcdea_sim.integrators import stability
from mcdea_sim.simulator import Simulator
from mcdea_sim.studies import experiments, orbits

FREQ = "drive.freq"


@pytest.fixture(scope="module")
def case_a():
    """Case (a), 75 -> 100 Hz: peak 4 with its two folds."""
    space = orbits.ParameterSpace("paper_case_a")
    return space, orbits.compute(space, FREQ, 75.0, 100.0, orbits.ContinuationOptions(switch=False))


@pytest.fixture(scope="module")
def case_c():
    """Case (c) at theta = 0, 118 -> 130 Hz: the period doublings of peak 5."""
    space = orbits.ParameterSpace("paper_case_c", {"drive.II.phase": 0.0})
    return space, orbits.compute(space, FREQ, 118.0, 130.0, orbits.ContinuationOptions(switch=False))


def _problem(space, p_range=(75.0, 100.0)):
    problem = orbits.ShootingProblem(space, FREQ, abs(p_range[1] - p_range[0]))
    problem.steps_per_period = orbits.steps_per_period(space, FREQ, p_range, {})
    return problem


def _variational_reference(setup, y0, duration):
    """Monodromy from the variational equations dPhi/dt = J(t, y) Phi, with
    J by central differences of the right-hand side (stability.jacobian),
    solved by scipy's DOP853 at rtol 1e-12."""
    model, u = setup.model, setup.inputs
    n = model.n_states

    def rhs(t, z):
        y = z[:n]
        dy, _ = model.derivative(t, y, u)
        jac = stability.jacobian(model, t, y, u)
        return np.concatenate([dy, (jac @ z[n:].reshape(n, n)).ravel()])

    z0 = np.concatenate([y0, np.eye(n).ravel()])
    sol = integrate.solve_ivp(rhs, (0.0, duration), z0, method="DOP853", rtol=1e-12, atol=1e-15)
    assert sol.success
    return sol.y[:n, -1], sol.y[n:, -1].reshape(n, n)


def test_multipliers_at_rest_are_the_eigenvalues_of_exp_JT():
    """DC only: the orbit is the static equilibrium and its monodromy over
    any period is exp(J T) of the linearised device."""
    space = orbits.ParameterSpace("paper_case_a", {"drive.I.ac": 0.0})
    setup = space.setup({})
    model = setup.model
    rest = model.equilibrium((1740.0, 0.0))
    for duration in (setup.period, 3.7e-3):
        steps = max(orbits.MIN_STEPS_PER_PERIOD, math.ceil(duration / orbits.MAX_STEP))
        flow = orbits.period_map(setup, rest, 0.0, duration, steps)
        np.testing.assert_allclose(flow.y_end, rest, rtol=0, atol=1e-13)
        jac = stability.jacobian(model, 0.0, rest, setup.inputs)
        expected = linalg.expm(jac * duration)
        scale = orbits.X_SCALE * model.state_scale
        error = (flow.monodromy - expected) * scale[None, :] / scale[:, None]
        assert np.max(np.abs(error)) < 1e-8
        mu = orbits.multipliers_of(flow.monodromy)
        ref = orbits.multipliers_of(expected)
        assert np.max(np.abs(np.sort_complex(mu) - np.sort_complex(ref))) < 1e-8
        # the damped linear modes: every multiplier inside the unit circle
        assert np.all(np.abs(mu) < 1.0)


def test_monodromy_of_a_large_orbit_matches_the_variational_equations(case_a):
    """On the upper branch of peak 4 (1.6 mm, strongly nonlinear) the
    central-difference monodromy of the compiled fixed-step map equals the
    variational equations solved by scipy at rtol 1e-12."""
    space, result = case_a
    point = max(result.branches[0].points, key=lambda p: p.amplitude_m[0])
    setup = space.setup({FREQ: point.param})
    problem = _problem(space)
    flow = orbits.period_map(setup, point.state, 0.0, setup.period, problem.steps_per_period)
    y_ref, m_ref = _variational_reference(setup, point.state, setup.period)
    scale = orbits.X_SCALE * setup.model.state_scale
    assert np.max(np.abs(flow.y_end - y_ref) / scale) < 1e-9    # on the orbit: 1e-12 m
    assert np.max(np.abs(flow.y_end - point.state) / scale) < 1e-8
    err = (flow.monodromy - m_ref) * scale[None, :] / scale[:, None]
    assert np.max(np.abs(err)) < 1e-7
    mu = orbits.multipliers_of(flow.monodromy)
    ref = orbits.multipliers_of(m_ref)
    assert np.max(np.abs(np.sort_complex(mu) - np.sort_complex(ref))) < 1e-7


def test_stable_branch_amplitudes_equal_long_fixed_frequency_runs(case_a):
    """Six frequencies outside the hysteresis interval (one stable orbit
    there): the amplitude of a 6 s run of the scene's own adaptive
    integrator at that frequency, over its last 20 periods, equals the
    branch's within 0.5 % (in fact far closer)."""
    space, result = case_a
    folds = sorted(b.param for b in result.bifurcations if b.kind == "fold")
    points = [p for p in result.branches[0].points if p.stable and not p.special
              and not folds[0] - 0.5 <= p.param <= folds[1] + 0.5]
    chosen = [min(points, key=lambda p, f=f: abs(p.param - f)) for f in (76, 79, 81, 88, 93, 99)]
    assert len({p.param for p in chosen}) == 6
    for point in chosen:
        scene = space.scene_at({FREQ: point.param})
        period = 1.0 / point.param
        sim = scene.simulator(sample_period=0.0)
        sim.advance(round(6.0 / period) * period, exact=True)
        sim.integrator.set_sample_period(period / 400)
        rows = sim.advance(sim.t + 20 * period, exact=True)
        for side, column in enumerate(("d_I", "d_II")):
            brute = 0.5 * np.ptp(rows.column(column))
            assert brute == pytest.approx(point.amplitude_m[side], rel=5e-3)
            assert brute == pytest.approx(point.amplitude_m[side], rel=1e-4)


def test_continuation_turns_back_through_both_folds_and_keeps_going(case_a):
    _, result = case_a
    branch = result.branches[0]
    p = np.array([pt.param for pt in branch.points])
    turns = np.sum(np.diff(np.sign(np.diff(p))) != 0)
    assert turns == 2
    assert p.max() >= 100.0 and p[0] == 75.0          # on to the end of the range
    folds = [b for b in result.bifurcations if b.kind == "fold"]
    assert len(folds) == 2
    upper, lower = sorted(folds, key=lambda b: -b.param)
    assert upper.amplitude_m[0] > lower.amplitude_m[0]
    # a multiplier sits at +1 at each fold
    for fold in folds:
        assert np.min(np.abs(fold.multipliers - 1.0)) < 1e-4
    # between the folds: the middle branch is a saddle (a real multiplier > 1)
    i_up = next(i for i, pt in enumerate(branch.points) if pt.special == "fold")
    middle = branch.points[i_up + 2:i_up + 20]
    assert all(not pt.stable and np.max(np.abs(pt.multipliers)) > 1.0 for pt in middle)
    assert all(np.any((pt.multipliers.real > 1.0) & (np.abs(pt.multipliers.imag) < 1e-9))
               for pt in middle)


#: envelope window of the sweeps, Hz of drive change: the jump is located to this
JUMP_WINDOW_HZ = 0.1


def _jump(rate: float, f_from: float, f_to: float) -> float:
    """Drive frequency of the largest amplitude jump of a brute-force sweep
    (between two envelope windows of JUMP_WINDOW_HZ)."""
    space = orbits.ParameterSpace("paper_case_a")
    swept = experiments.sweep(space.scene, f_from, f_to, rate)
    centre, freq, amp = analysis.sweep_envelope(swept.samples.t, swept.samples.column("d_I"),
                                                swept.drive_hz, JUMP_WINDOW_HZ / rate)
    keep = centre > 2.0
    freq, amp = freq[keep], amp[keep]
    i = int(np.argmax(np.abs(np.diff(amp))))
    return 0.5 * (freq[i] + freq[i + 1])


def test_the_two_folds_of_peak_4_bracket_the_sweep_jumps(case_a):
    """A forward sweep falls off the upper branch just past fold A, a
    backward sweep jumps up just past fold B (late by the sweep's lag:
    less at a slower rate), within the envelope's resolution."""
    _, result = case_a
    lower, upper = sorted(b.param for b in result.bifurcations if b.kind == "fold")
    for rate, lag in ((1.0, 1.5), (0.2, 0.5)):
        forward = _jump(rate, 78.0, 92.0)
        backward = _jump(rate, 92.0, 78.0)
        w = JUMP_WINDOW_HZ
        assert upper - w <= forward <= upper + lag
        assert lower - lag <= backward <= lower + w
        print(f"rate {rate}: folds {lower:.3f} {upper:.3f}, jumps backward {backward:.3f} "
              f"forward {forward:.3f} Hz")



def _poincare_spread(space, freq, y0, periods):
    """Largest distance between successive Poincare points (scaled), over
    the first and the last 8 periods of a run of the scene's own adaptive
    integrator from ``y0`` at drive frequency ``freq``."""
    scene = space.scene_at({FREQ: freq})
    model = scene.model()
    sim = Simulator(model, scene.integrator, scene.drive, sample_period=0.0, y0=y0)
    period = 1.0 / freq
    scale = orbits.X_SCALE * model.state_scale
    pts = []
    for k in range(1, periods + 1):
        sim.advance(k * period, exact=True)
        pts.append(sim.y / scale)
    pts = np.array(pts)
    step = np.max(np.abs(np.diff(pts, axis=0)), axis=1)
    return float(step[:8].max()), float(step[-8:].max()), pts


def test_period_doubling_agrees_with_a_seeded_brute_force_run(case_c):
    """Case (c), theta = 0: past the first period doubling the period-one
    orbit, seeded with a small kick along the eigenvector of the multiplier
    -1, grows a subharmonic (alternating Poincare points, period two); just
    before it the same kick dies out."""
    space, result = case_c
    pds = sorted(b.param for b in result.bifurcations if b.kind == "period_doubling")
    assert len(pds) == 2
    f_pd = pds[0]
    problem = _problem(space, (118.0, 130.0))
    for offset, grows in ((-0.3, False), (0.3, True)):
        f = f_pd + offset
        start = orbits.start_orbit(problem, f, 4.0)
        assert problem.multiple == 1
        M = orbits.monodromy_of(problem.residual(start.X, f, True)[2])
        mu, vecs = np.linalg.eig(M)
        i = int(np.argmin(np.abs(mu + 1.0)))
        assert mu[i].real < 0 and abs(mu[i].imag) < 1e-12
        assert (abs(mu[i]) > 1.0) == grows
        kick = vecs[:, i].real / np.max(np.abs(vecs[:2, i].real)) * 1e-6   # 1 um
        early, late, pts = _poincare_spread(space, f, start.state + kick, 600)
        if grows:
            assert late > 30 * early
            # period two: every second point repeats, successive ones do not
            assert np.max(np.abs(pts[-1] - pts[-3])) < 0.05 * np.max(np.abs(pts[-1] - pts[-2]))
        else:
            assert late < early / 30


def test_multiple_shooting_finds_the_same_orbit(case_a):
    space, result = case_a
    point = max(result.branches[0].points, key=lambda p: p.amplitude_m[0])
    problem = _problem(space)
    R, _J, mats, _ = problem.residual(point.X, point.param, True)
    assert np.max(np.abs(R)) < 1e-8
    for segments in (2, 3):
        problem.segments = segments
        X = orbits.resegment(problem, point.X, segments, point.param)
        X2, _, mats, _setup = orbits.newton(problem, X + 1e-4, point.param)
        assert np.max(np.abs(X2[:4] - point.X[:4])) < 1e-7
        mu = orbits.multipliers_of(orbits.monodromy_of(mats))
        np.testing.assert_allclose(np.sort_complex(mu), np.sort_complex(point.multipliers), atol=1e-7)


def test_cli_json_plot_and_rerun(tmp_path, capsys):
    from PIL import Image
    from rrd import Rrd

    png, rrd = tmp_path / "o.png", tmp_path / "o.rrd"
    code = cli.main(["orbits", "paper_case_a", "--param", FREQ, "--from", "80", "--to", "90",
                     "--json", "--plot", str(png), "--rerun", str(rrd), "--sweep-rate", "2"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    branch = report["branches"][0]
    assert branch["period_multiple"] == 1 and branch["id"] == 0
    for point in branch["points"]:
        assert set(point) >= {"param", "amplitude_m", "stable", "multipliers"}
        assert len(point["amplitude_m"]) == 2 and len(point["multipliers"]) == 4
        # stable: every multiplier inside the unit circle by the margin (a point
        # located at a fold has one at 1 within round-off)
        largest = max(math.hypot(*m) for m in point["multipliers"])
        assert point["stable"] == (largest < 1.0 - orbits.STABILITY_MARGIN)
    kinds = [b["kind"] for b in report["bifurcations"]]
    assert kinds.count("fold") == 2
    for bif in report["bifurcations"]:
        assert set(bif) >= {"kind", "param", "branch", "amplitude_m"}
    assert report["failures"] == []
    with Image.open(png) as image:
        assert image.size[0] > 500
    rec = Rrd(rrd)
    assert "/orbits/branch0/stable/d_I" in rec.entities
    _steps, values = rec.scalars("/orbits/branch0/stable/d_I", index="param_step")
    amps = sorted(p["amplitude_m"][0] * 1e3 for p in branch["points"] if p["stable"])
    np.testing.assert_allclose(np.sort(values), amps, rtol=1e-12)
    assert any(e.startswith("/orbits/bifurcations/") for e in rec.entities)
    assert any(e.startswith("/orbits/sweep/forward") for e in rec.entities)


def test_failure_to_converge_is_reported_and_the_branch_kept(monkeypatch, capsys):
    """A corrector that cannot converge past 82 Hz (stubbed):
    the command reports the reason and where on one line, no traceback,
    and keeps what it found (the start orbit)."""
    original = orbits.shooting.corrector

    def stubborn(problem, z_pred, tangent, chord=None):
        if z_pred[-1] * problem.p_scale > 82.0:
            raise orbits.OrbitFailure("corrector did not converge (test)", z_pred[-1] * problem.p_scale)
        return original(problem, z_pred, tangent, chord)

    monkeypatch.setattr(orbits.shooting, "corrector", stubborn)
    code = cli.main(["orbits", "paper_case_a", "--from", "80", "--to", "90", "--json"])
    captured = capsys.readouterr()
    assert code == 3        # a branch that stopped early: not all of the result asked for
    report = json.loads(captured.out)
    assert report["branches"][0]["points"]
    assert max(p["param"] for p in report["branches"][0]["points"]) <= 82.0
    (failure,) = report["failures"]
    assert "corrector did not converge (test)" in failure["reason"]
    assert 81.0 < failure["param"] <= 82.5
    assert report["status"]["ok"] is False
    assert [p["kind"] for p in report["status"]["problems"]] == ["branch_stopped"]
    assert "Traceback" not in captured.err
    assert "mcdea-sim orbits: warning: branch 0 stopped at drive.freq = " in captured.err


@pytest.mark.parametrize("argv, needle", [
    (["--param", "drive.II.phase"], "drive.II is a constant signal"),
    (["--param", "device.nonsense"], "no such device field"),
    (["--param", "effects.amplifier.tau"], "no effect 'amplifier'"),
    (["--follow", "fold"], "--follow needs --param2"),
    (["--plot", "x.jpg"], "must end in .png"),
])
def test_bad_options_are_one_line_errors(argv, needle, capsys):
    code = cli.main(["orbits", "paper_case_a", "--from", "80", "--to", "90", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err and len(err.strip().splitlines()) == 1


def test_a_scene_without_ac_drive_is_refused(capsys):
    code = cli.main(["orbits", "free_oscillation", "--from", "80", "--to", "90"])
    assert code == 2
    assert "no AC drive" in capsys.readouterr().err


def _fold_curve(to2: float):
    space = orbits.ParameterSpace("paper_case_b", {"drive.I.ratio": 1.0})
    result = orbits.compute(space, FREQ, 80.0, 92.0, orbits.ContinuationOptions(switch=False))
    upper = max((b for b in result.bifurcations if b.kind == "fold"), key=lambda b: b.param)
    problem = _problem(space, (80.0, 92.0))
    return orbits.follow_curve(problem, upper, "drive.I.ratio", to2,
                               orbits.ContinuationOptions()).as_dict()


def _folds_at_ratio(ratio: float) -> list[float]:
    space = orbits.ParameterSpace("paper_case_b", {"drive.I.ratio": ratio})
    result = orbits.compute(space, FREQ, 78.0, 92.0, orbits.ContinuationOptions(switch=False))
    return sorted(b.param for b in result.bifurcations if b.kind == "fold")


def test_fold_curve_passes_through_the_folds_of_a_one_parameter_continuation():
    """Fold A of peak 4 (case b, ratio 1) followed in (frequency, ratio) to
    ratio 0.6 lands on fold A of a frequency continuation at ratio 0.6."""
    curve = _fold_curve(0.6)
    assert curve["stopped"].startswith("drive.I.ratio left the range")
    p1 = np.array([pt["param"] for pt in curve["points"]])
    p2 = np.array([pt["param2"] for pt in curve["points"]])
    assert np.all(np.diff(p2) < 0)          # straight down in ratio, no cusp above 0.6
    on_curve = float(np.interp(0.6, p2[::-1], p1[::-1]))
    _lower, upper = _folds_at_ratio(0.6)
    assert on_curve == pytest.approx(upper, abs=0.02)
    # on the curve one multiplier stays at +1
    for pt in curve["points"]:
        mu = np.array([complex(*m) for m in pt["multipliers"]])
        assert np.min(np.abs(mu - 1.0)) < 1e-5


@pytest.mark.slow
def test_fold_curve_turns_at_the_cusp_below_which_peak_4_has_no_fold():
    """Followed to ratio 0, the fold curve turns back at a cusp (the two
    folds meet there, fold B is the curve's other half): below the cusp's
    ratio the frequency continuation has no fold, above it two."""
    curve = _fold_curve(0.0)
    cusp = curve["param2_min"]
    assert 0.2 < cusp < 0.45
    assert curve["points"][-1]["param2"] > cusp + 0.2      # came back up as fold B
    assert _folds_at_ratio(cusp - 0.03) == []
    assert len(_folds_at_ratio(cusp + 0.03)) == 2


@pytest.mark.slow
def test_period_doubling_curve_in_frequency_and_phase_closes(case_c):
    """Case (c): the period doubling at the root of peak 5 followed in theta
    reaches a largest theta and comes back to theta = 0 at the other
    period doubling; beyond that theta the period-one branch has none."""
    space, result = case_c
    pds = sorted((b for b in result.bifurcations if b.kind == "period_doubling"),
                 key=lambda b: b.param)
    problem = _problem(space, (118.0, 130.0))
    curve = orbits.follow_curve(problem, pds[0], "drive.II.phase", math.pi,
                                orbits.ContinuationOptions()).as_dict()
    theta_max = curve["param2_max"]
    assert 0.5 < theta_max < math.pi
    end, before_end = curve["points"][-1], curve["points"][-2]
    assert end["param2"] <= 0.0 < before_end["param2"]     # back through theta = 0 ...
    w = before_end["param2"] / (before_end["param2"] - end["param2"])
    crossing = before_end["param"] + w * (end["param"] - before_end["param"])
    assert crossing == pytest.approx(pds[1].param, abs=0.02)   # ... at the other one
    beyond = orbits.ParameterSpace("paper_case_c", {"drive.II.phase": theta_max + 0.05})
    after = orbits.compute(beyond, FREQ, 118.0, 130.0, orbits.ContinuationOptions(switch=False))
    assert not [b for b in after.bifurcations if b.kind == "period_doubling"]
    within = orbits.ParameterSpace("paper_case_c", {"drive.II.phase": theta_max - 0.05})
    before = orbits.compute(within, FREQ, 118.0, 130.0, orbits.ContinuationOptions(switch=False))
    assert len([b for b in before.bifurcations if b.kind == "period_doubling"]) == 2


@pytest.mark.parametrize("key, start, end", [("device.gap", 1.35e-3, 1.45e-3),
                                               ("effects.viscosity.eta", 550.0, 450.0)])
def test_device_and_effect_parameters_are_continued_too(key, start, end):
    """Continuation in a device or an effect parameter (runtime data: no
    compile): at the end the orbit equals a long run of the scene's own
    integrator at that value within 0.5 %."""
    space = orbits.ParameterSpace("paper_case_a", {"drive.I.freq": 90.0})
    result = orbits.compute(space, key, start, end, orbits.ContinuationOptions(switch=False))
    branch = result.branches[0]
    assert result.failures == [] and len(branch.points) > 5
    last = min(branch.points, key=lambda p: abs(p.param - end))
    assert last.param == pytest.approx(end, rel=0.02)
    scene = space.scene_at({key: last.param})
    period = 1.0 / 90.0
    sim = scene.simulator(sample_period=0.0)
    sim.advance(round(6.0 / period) * period, exact=True)
    sim.integrator.set_sample_period(period / 400)
    rows = sim.advance(sim.t + 20 * period, exact=True)
    assert 0.5 * np.ptp(rows.column("d_I")) == pytest.approx(last.amplitude_m[0], rel=5e-3)
    assert 0.5 * np.ptp(rows.column("d_I")) == pytest.approx(last.amplitude_m[0], rel=1e-4)


def _point(multipliers, tangent_p=1.0):
    return orbits.OrbitPoint(param=0.0, X=np.zeros(4), state=np.zeros(4),
                        multipliers=np.array(multipliers, dtype=complex), amplitude_m=(0.0, 0.0),
                        period_s=0.01, tangent=np.array([0.0, 0.0, 0.0, 0.0, tangent_p]))


@pytest.mark.parametrize("before, after, tangent_after, kinds", [
    ([0.9, 0.5, 0.3j, -0.3j], [1.1, 0.5, 0.3j, -0.3j], -1.0, ["fold"]),
    ([-0.9, 0.5, 0.3j, -0.3j], [-1.1, 0.5, 0.3j, -0.3j], 1.0, ["period_doubling"]),
    ([0.6 + 0.7j, 0.6 - 0.7j, 0.5, 0.2], [0.7 + 0.8j, 0.7 - 0.8j, 0.5, 0.2], 1.0, ["neimark_sacker"]),
    # a real pair whose product passes 1 (a neutral saddle) is no Neimark-Sacker point
    ([2.0, 0.45, 0.1, 0.2], [2.0, 0.55, 0.1, 0.2], 1.0, []),
    ([0.9, 0.5, 0.3j, -0.3j], [0.95, 0.4, 0.3j, -0.3j], 1.0, []),
])
def test_test_functions_tell_the_kinds_apart(before, after, tangent_after, kinds):
    assert orbits.crossed(_point(before), _point(after, tangent_after)) == kinds


def test_follow_in_the_command_line_and_a_bad_second_parameter(capsys):
    code = cli.main(["orbits", "paper_case_b", "--set", "drive.I.ratio=1", "--from", "80", "--to", "90",
                     "--no-switch", "--follow", "fold", "--param2", "drive.I.ratio", "--to2", "0.9",
                     "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    folds = sorted(b["param"] for b in report["bifurcations"] if b["kind"] == "fold")
    assert len(report["curves"]) == 2
    for curve in report["curves"]:
        assert curve["kind"] == "fold" and curve["params"] == [FREQ, "drive.I.ratio"]
        assert curve["start"]["branch"] == 0 and curve["stopped"].startswith("drive.I.ratio left")
        first = curve["points"][0]
        assert first["param2"] == pytest.approx(1.0, abs=1e-9)
        assert min(abs(first["param"] - f) for f in folds) < 1e-4
    code = cli.main(["orbits", "paper_case_b", "--from", "84", "--to", "87", "--follow", "fold",
                     "--param2", "drive.I.nonsense", "--to2", "0"])
    assert code == 2
    err = capsys.readouterr().err
    assert "numeric fields are" in err and err.startswith("mcdea-sim: error: --param2 drive.I.nonsense")


def _bifurcations(scene: str, overrides: dict, p_from: float, p_to: float, **options):
    space = orbits.ParameterSpace(scene, overrides)
    result = orbits.compute(space, FREQ, p_from, p_to, orbits.ContinuationOptions(**options))
    return space, result, sorted((b.kind, b.param, b.branch) for b in result.bifurcations)


def test_the_default_step_does_not_step_over_peak_5():
    """Case (a), 110 -> 135 Hz with the default options: the multipliers
    bound the step, so the narrow period-two window of peak 5 (0.5 Hz of a
    25 Hz range; the largest step is 1.25 Hz) is found, both ends; checked
    by brute force (the scene's own integrator from its initial state,
    2000 drive periods, no shooting): inside the window the Poincare points
    alternate (period two), 0.3 Hz outside either end they do not."""
    space, _, found = _bifurcations("paper_case_a", {}, 110.0, 135.0)
    pds = [p for kind, p, branch in found if kind == "period_doubling" and branch == 0]
    assert len(pds) == 2 and pds[1] - pds[0] < 1.0, found
    for f, period_two in ((pds[0] - 0.3, False), (0.5 * (pds[0] + pds[1]), True),
                          (pds[1] + 0.3, False)):
        scene = space.scene_at({FREQ: f})
        _, _, pts = _poincare_spread(space, f, scene.initial_state(scene.model()), 2000)
        alternation = np.max(np.abs(pts[-1] - pts[-2]))
        assert (alternation > 1e-2) == period_two and (alternation < 1e-3) != period_two, (f, alternation)


@pytest.mark.slow
@pytest.mark.parametrize(("scene", "overrides", "p_from", "p_to"), [
    ("paper_case_a", {}, 75.0, 135.0),
    ("paper_case_c", {"drive.II.phase": 0.0}, 110.0, 175.0),
])
def test_the_default_finds_what_a_step_of_0_01_hz_finds(scene, overrides, p_from, p_to):
    """Every fold and period doubling of a continuation whose largest step
    is 0.01 Hz (scaled: 0.01 Hz over the range) is in the default's, at the
    same place to 1 mHz."""
    _, _, default = _bifurcations(scene, overrides, p_from, p_to)
    _, _, fine = _bifurcations(scene, overrides, p_from, p_to,
                               ds_max=0.01 / (p_to - p_from), max_points=100000)
    # where a period-two branch rejoins period one, the fine steps see its
    # turning point several times within 0.1 mHz: one place, counted once
    assert _distinct(default) == pytest.approx(_distinct(fine), abs=1e-3), (default, fine)


def _distinct(found) -> dict[str, list[float]]:
    """Per kind, the places of the bifurcations, those within 1 mHz as one."""
    out: dict[str, list[float]] = {}
    for kind, param, _ in sorted(found, key=lambda b: (b[0], b[1])):
        places = out.setdefault(kind, [])
        if not places or param - places[-1] > 1e-3:
            places.append(float(param))
    return out
