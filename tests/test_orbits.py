"""Periodic orbits (mcdea_sim.orbits): monodromy against exp(J T) and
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

from mcdea_sim import analysis, cli, experiments, orbits, stability

FREQ = "drive.freq"


@pytest.fixture(scope="module")
def case_a():
    """Case (a), 75 -> 100 Hz: peak 4 with its two folds."""
    space = orbits.ParameterSpace("paper_case_a")
    return space, orbits.compute(space, FREQ, 75.0, 100.0, orbits.Options(switch=False))


@pytest.fixture(scope="module")
def case_c():
    """Case (c) at theta = 0, 118 -> 130 Hz: the period doublings of peak 5."""
    space = orbits.ParameterSpace("paper_case_c", {"drive.II.phase": 0.0})
    return space, orbits.compute(space, FREQ, 118.0, 130.0, orbits.Options(switch=False))


def _problem(space, p_range=(75.0, 100.0)):
    problem = orbits.Problem(space, FREQ, abs(p_range[1] - p_range[0]))
    problem.steps_per_period = orbits._steps_per_period(space, FREQ, p_range, {})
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
        scaled = lambda m: m * scale[None, :] / scale[:, None]   # noqa: E731
        assert np.max(np.abs(scaled(flow.monodromy) - scaled(expected))) < 1e-8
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

