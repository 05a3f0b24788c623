"""Integrators against known solutions, and the stepping semantics.

- every registered method reaches its order on an ODE with a known
  solution (fixed steps, end-point error at two step sizes), and its dense
  output converges at its stated order between step ends;
- the adaptive error estimate is honest: one step from the exact solution,
  the true local error (scaled as the controller scales it) is at most the
  reported estimate;
- advance() without ``exact`` does not depend on how the run is split,
  with ``exact`` lands on the time asked, and samples lie on the global grid;
- ``benchmarks/bench_accuracy.py --quick --json`` runs, its errors fall as
  tolerances tighten, and its fixed-step errors are the ones this test
  measures itself against a tight solve_ivp.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit
from scipy.integrate import solve_ivp

from mcdea_sim import codes as guards
from mcdea_sim import scenes
from mcdea_sim.codes import SAMPLE_COLUMNS
from mcdea_sim.integrators import (
    METHODS,
    Adaptive,
    FixedStep,
    Integrator,
    IntegratorSpec,
    stability,
)
from mcdea_sim.simulator import Simulator

# ---- an ODE with a known solution ------------------------------------------
# y0'' = -W^2 y0 + cos(OMEGA t)   (y2 = y0'), forced linear oscillator
# y1'  = -y1^2                    y1 = 1 / (1 + t)
# y3'  = y3 cos t                 y3 = exp(sin t)
W, OMEGA = 3.0, 2.0
KNOWN_SOURCE = f"""
def rhs(t, y, u, dy):
    dy[0] = y[2]
    dy[1] = -y[1] * y[1]
    dy[2] = -{W * W!r} * y[0] + math.cos({OMEGA!r} * t)
    dy[3] = y[3] * math.cos(t)
    return 0

def post(t, y, u, dy):
    return 0

def voltages(t, y, u, dy, out):
    out[0] = 0.0
    out[1] = 0.0
"""


def exact(t: float) -> np.ndarray:
    forced = 1.0 / (W * W - OMEGA * OMEGA)
    a = 1.0 - forced
    return np.array([a * math.cos(W * t) + forced * math.cos(OMEGA * t),
                     1.0 / (1.0 + t),
                     -a * W * math.sin(W * t) - forced * OMEGA * math.sin(OMEGA * t),
                     math.exp(math.sin(t))])


class KnownModel:
    """The few attributes of :class:`mcdea_sim.model.Model` the integrator uses."""

    n_states = 4
    source = KNOWN_SOURCE

    def __init__(self) -> None:
        namespace = {"math": math}
        exec(compile(KNOWN_SOURCE, "<known ode>", "exec"), namespace)  # noqa: S102
        self.rhs = njit(error_model="numpy")(namespace["rhs"])
        self.post = njit(namespace["post"])
        self.voltages = njit(namespace["voltages"])
        self.state_scale = np.ones(4)


MODEL = KnownModel()
INPUTS = np.zeros(32)
T_END = 2.0
#: step pairs for the order check, by order (errors well above round-off)
ORDER_STEPS = {2: 0.02, 4: 0.05, 5: 0.05, 8: 0.2}


def integrate(method: str, controller, t_end: float = T_END, sample_period: float = 0.0,
              y0=None) -> tuple[Integrator, np.ndarray]:
    integ = Integrator(MODEL, method, controller, 0.0, exact(0.0) if y0 is None else y0)
    integ.set_sample_period(sample_period)
    out = integ.sample_buffer(t_end)
    result = integ.run_kernel(t_end, INPUTS, True, out)
    assert result.status == guards.DONE
    return integ, out[:result.rows]


@pytest.mark.parametrize("name", sorted(METHODS))
def test_method_reaches_its_order(name):
    method = METHODS[name]
    h = ORDER_STEPS[min(ORDER_STEPS, key=lambda p: abs(p - method.order))]
    errors = []
    for step in (h, h / 2):
        integ, _ = integrate(name, FixedStep(step=step))
        assert integ.t == pytest.approx(T_END, abs=1e-12)
        assert integ.steps == round(T_END / step)
        errors.append(np.max(np.abs(integ.y - exact(T_END))))
    observed = math.log2(errors[0] / errors[1])
    assert errors[1] > 1e-13, "step too small to see the order above round-off"
    assert observed == pytest.approx(method.order, abs=0.35), (name, errors)


EXPLICIT = sorted(m for m in METHODS if METHODS[m].tableau and not METHODS[m].stiff)


@pytest.mark.parametrize("name", EXPLICIT)
def test_stability_polynomial_matches_exp_to_the_order(name):
    """A method of order p has R(z) = exp(z) + O(z^(p+1)): the coefficients
    of z^0 .. z^p are 1/k! (and DOPRI5's z^6 is 1/600, Hairer and Wanner)."""
    method = METHODS[name]
    low_first = stability.stability_polynomial(method)[::-1]
    expected = [1.0 / math.factorial(k) for k in range(method.order + 1)]
    np.testing.assert_allclose(low_first[:method.order + 1], expected, rtol=1e-12)
    if name == "dopri5":
        assert low_first[6] == pytest.approx(1.0 / 600.0, rel=1e-12)
        assert np.all(low_first[7:] == 0.0)   # the FSAL stage carries no weight


def test_substeps_needed_keeps_rk4_inside_its_real_stability_interval():
    """RK4's stability interval on the negative real axis ends at
    -2.785293563405282: a decaying eigenvalue needs the first n on the
    search grid with 1.5 h |lambda| / n inside it, and no resolution limit."""
    boundary = 2.785293563405282
    step, lam = 1e-3, -1.0e5
    n = stability.substeps_needed(METHODS["rk4"], step, np.array([lam + 0j]))
    assert stability.STABILITY_MARGIN * step * abs(lam) / n <= boundary
    smaller = n - 1 if n <= 8 else math.floor(n / 1.25)
    assert stability.STABILITY_MARGIN * step * abs(lam) / smaller > boundary
    # an undamped oscillation at omega is resolved: h omega <= RESOLVE
    omega = 2.0e4
    n = stability.substeps_needed(METHODS["rk4"], step, np.array([1j * omega, -1j * omega]))
    assert n == math.ceil(step * omega / stability.RESOLVE)


@pytest.mark.parametrize("name", sorted(m for m in METHODS if METHODS[m].has_dense))
def test_dense_output_converges_at_its_order(name):
    method = METHODS[name]
    h = ORDER_STEPS[min(ORDER_STEPS, key=lambda p: abs(p - method.order))]
    errors = []
    for step in (h, h / 2):
        # samples every 0.37 steps: almost all fall inside steps
        _, rows = integrate(name, FixedStep(step=step), sample_period=0.37 * h)
        inside = [r for r in rows if abs(r[0] / step - round(r[0] / step)) > 1e-6]
        assert len(inside) > 0.8 * len(rows)
        errors.append(max(np.max(np.abs(r[1:5] - exact(r[0])[[0, 1, 2, 3]])) for r in rows))
    observed = math.log2(errors[0] / errors[1])
    assert observed >= method.dense_order - 0.35, (name, errors)


#: round-off of one step on this problem (|y| about 1), absolute
ROUND_OFF = 50 * np.finfo(float).eps


@pytest.mark.parametrize("name", sorted(m for m in METHODS if METHODS[m].adaptive_capable))
@pytest.mark.parametrize("rtol", [1e-4, 1e-7])
def test_adaptive_error_estimate_bounds_true_local_error(name, rtol):
    atol = rtol
    integ = Integrator(MODEL, name, Adaptive(rtol=rtol, atol=atol, first_step=1e-3,
                                             max_step=1e-2), 0.0, exact(0.0))
    checked = 0
    t = 0.0
    while t < T_END:
        y_start = exact(t)
        integ.reset(t, y_start)
        result = integ.step(INPUTS)
        assert result.status == guards.MAX_STEPS
        t_new = integ.t
        true = integ.y - exact(t_new)
        tol = atol * MODEL.state_scale + rtol * np.maximum(np.abs(y_start), np.abs(integ.y))
        true_norm = math.sqrt(np.mean((true / tol) ** 2))
        reported = integ.last_error_norm
        assert reported <= 1.0
        # The estimate bounds the error of the solution carried on: with
        # local extrapolation (dopri5, dop853) by far; rosenbrock23 estimates
        # the error of the solution it keeps, so up to higher-order terms
        # (10 %). Below ROUND_OFF / rtol the true error is round-off.
        assert true_norm <= 1.1 * reported + ROUND_OFF / rtol, (t, true_norm, reported)
        checked += 1
        t = t_new
    assert checked > 5


@pytest.mark.parametrize("name", sorted(m for m in METHODS if METHODS[m].adaptive_capable))
def test_adaptive_global_error_follows_tolerance(name):
    """1000 times tighter tolerances: at least 10 times smaller global error
    (the tolerance bounds the error per step, not the global error)."""
    errors = []
    for rtol in (1e-5, 1e-8):
        integ, _ = integrate(name, Adaptive(rtol=rtol, atol=rtol, first_step=1e-3, max_step=1.0))
        errors.append(np.max(np.abs(integ.y - exact(T_END))))
    assert errors[1] < errors[0] / 10, (name, errors)
    assert errors[0] < 1e4 * 1e-5, (name, errors)


# ---- stepping semantics on the real model --------------------------------------
SPECS = [("rk4", FixedStep(step=2e-4)),
         ("dopri5", Adaptive(rtol=1e-8, atol=1e-10, max_step=1e-2)),
         ("dop853", Adaptive(rtol=1e-8, atol=1e-10, max_step=1e-2)),
         ("dop853", FixedStep(step=1e-3)),
         ("rosenbrock23", Adaptive(rtol=1e-5, atol=1e-7, max_step=1e-2)),
         ("taylor", Adaptive(rtol=1e-9, atol=1e-11, max_step=1e-2)),
         ("taylor", FixedStep(step=1e-3))]


@pytest.fixture(scope="module")
def case_a():
    scene = scenes.load("paper_case_a")
    model = scene.model()
    return model, scene.initial_state(model), model.make_inputs(scene.drive)


def _run_chunks(model, y0, inputs, method, controller, cuts, exact_last=False, period=1e-3):
    integ = Integrator(model, method, controller, 0.0, y0)
    integ.set_sample_period(period)
    rows = []
    for i, t_end in enumerate(cuts):
        out = integ.sample_buffer(t_end)
        result = integ.run_kernel(t_end, inputs, exact_last and i == len(cuts) - 1, out)
        assert result.status == guards.DONE
        rows.append(out[:result.rows])
    return integ, np.concatenate(rows)


@pytest.mark.parametrize("method,controller", SPECS, ids=[f"{m}-{type(c).__name__}" for m, c in SPECS])
def test_non_exact_advance_does_not_depend_on_chunks(case_a, method, controller):
    model, y0, inputs = case_a
    rng = np.random.default_rng(7)
    cuts = np.sort(rng.uniform(0.0, 0.1, 23)).tolist() + [0.1]
    one, rows_one = _run_chunks(model, y0, inputs, method, controller, [0.1])
    many, rows_many = _run_chunks(model, y0, inputs, method, controller, cuts)
    assert many.steps == one.steps
    assert many.t == one.t
    assert np.array_equal(many.y, one.y)
    assert np.array_equal(rows_many, rows_one)
    assert one.t <= 0.1


@pytest.mark.parametrize("method,controller", SPECS, ids=[f"{m}-{type(c).__name__}" for m, c in SPECS])
def test_exact_advance_lands_and_samples_sit_on_the_grid(case_a, method, controller):
    model, y0, inputs = case_a
    period = 1e-3
    integ, rows = _run_chunks(model, y0, inputs, method, controller,
                              [0.0123456, 0.05], exact_last=True, period=period)
    assert integ.t == 0.05
    k = np.round(rows[:, 0] / period)
    assert np.array_equal(k, np.arange(1, 51))
    assert np.allclose(rows[:, 0], k * period, rtol=0, atol=1e-15)
    assert np.isfinite(rows).all() and rows.shape[1] == len(SAMPLE_COLUMNS)
    # samples agree with a single tight run (dense output or cut steps)
    _, tight_rows = _run_chunks(model, y0, inputs, "dop853",
                                Adaptive(rtol=1e-12, atol=1e-14, max_step=1e-2),
                                [0.05], exact_last=True, period=period)
    tol = {"rosenbrock23": 5e-5}.get(method, 1e-8)
    if method == "taylor" and isinstance(controller, FixedStep):
        tol = 1e-7       # order 8 at 1 ms
    assert np.max(np.abs(rows[:, 1:3] - tight_rows[:, 1:3])) < tol


def test_fixed_step_grid_resumes_after_an_exact_landing(case_a):
    model, y0, inputs = case_a
    h = 2e-4
    integ = Integrator(model, "rk4", FixedStep(step=h), 0.0, y0)
    integ.set_sample_period(0.0)
    out = integ.sample_buffer(math.inf)
    integ.run_kernel(0.01234, inputs, True, out)
    assert integ.t == 0.01234
    ends = []
    for _ in range(3):
        result = integ.step(inputs)
        assert result.status == guards.MAX_STEPS
        ends.append(integ.t)
    # first step only to the next grid point, then whole steps on the grid
    assert ends[0] == pytest.approx(math.ceil(0.01234 / h) * h, abs=1e-15)
    assert np.allclose(np.diff(ends), h, rtol=0, atol=1e-15)


def test_step_takes_exactly_one_step(case_a):
    model, y0, inputs = case_a
    integ = Integrator(model, "dop853", Adaptive(rtol=1e-9, atol=1e-11, max_step=1e-2), 0.0, y0)
    for i in range(1, 4):
        t_before = integ.t
        integ.step(inputs)
        assert integ.steps == i
        assert integ.t > t_before


# ---- the benchmark's smoke run ----------------------------------------------------
def test_bench_accuracy_quick_json():
    env = os.environ.copy()
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_accuracy.py"
    proc = subprocess.run([sys.executable, str(script), "--quick", "--json"], check=False,
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    rows = result["rows"]
    for row in rows:
        assert {"method", "setting", "error_m", "wall_s_per_sim_s", "realtime_factor"} <= set(row)
        assert row["wall_s_per_sim_s"] > 0
        assert row["realtime_factor"] == pytest.approx(1.0 / row["wall_s_per_sim_s"], rel=1e-9)
    assert any(r["method"].startswith("scipy") for r in rows)
    assert any(not r["method"].startswith("scipy") for r in rows)
    floor = 10 * result["reference"]["reference_agreement_m"]
    groups: dict = {}
    for row in rows:
        key = (row["method"], row["setting_kind"], row["stability_guard"], row["batch"],
               row["cores"], row["order"], json.dumps(row["options"]))
        groups.setdefault(key, []).append((row["setting_value"], row["error_m"]))
    for (method, key, *_), entries in groups.items():
        entries.sort(reverse=True)             # loosest first
        errors = [e for _, e in entries]
        for loose, tight in itertools.pairwise(errors):
            assert tight < loose or tight <= floor, (method, key, errors)
    assert result["cost_by_scene"]
    for row in result["cost_by_scene"]:
        assert row["wall_s_per_sim_s"] > 0
    # the error column against a reference of this test's own (not the
    # benchmark's functions): the fixed-step rows rerun through the public
    # API, compared with solve_ivp at a tight tolerance on the scene's model
    scene = scenes.load(result["scene"])
    model = scene.model()
    y0 = scene.initial_state(model)
    duration, period = result["duration_s"], result["sample_period_s"]
    grid = np.arange(1, math.floor(duration / period + 1e-9) + 1) * period
    inputs = model.make_inputs(scene.drive)
    ref = solve_ivp(lambda t, y: model.derivative(t, y, inputs)[0], (0.0, duration), y0,
                    method="DOP853", rtol=1e-13, atol=1e-16 * model.state_scale, t_eval=grid)
    assert ref.status == 0
    fixed = [r for r in rows if r["kind"] == "ours" and r["setting_kind"] == "h"
             and r["batch"] == 1]
    assert {r["method"] for r in fixed} == {"rk4", "dop853"}
    for row in fixed:
        spec = IntegratorSpec(method=row["method"], adaptive=False, step=row["setting_value"])
        sim = Simulator(model, spec, scene.drive, sample_period=period, y0=y0,
                        stability_guard=row["stability_guard"])
        samples = sim.advance(duration, exact=True)
        assert np.allclose(samples.t, grid, rtol=0, atol=1e-12)
        error = np.max(np.abs(samples.data[:, 1:3] - ref.y[0:2].T))
        # (the two references agree to some 4e-14 m)
        assert row["error_m"] == pytest.approx(error, rel=1e-3, abs=1e-13), row


def test_dop853_table_is_scipys():
    """Our copy of the DOP853 coefficients equals scipy's (private) module."""
    from scipy.integrate._ivp import dop853_coefficients as theirs

    from mcdea_sim.integrators import dop853_table as ours
    for name in ("N_STAGES", "N_STAGES_EXTENDED", "INTERPOLATOR_POWER"):
        assert getattr(ours, name) == getattr(theirs, name)
    for name in ("C", "A", "B", "E3", "E5", "D"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name))
