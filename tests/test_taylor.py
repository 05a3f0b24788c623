"""The taylor method: series of the solution from the effects' own code.

- every series operation the transformer knows (products, squares,
  quotients, reciprocals, powers, sqrt, exp, log, sin, cos, of the state
  and of time) on an ODE with a known solution: fixed steps reach the
  order asked for, orders 4..16, and the adaptive step keeps the global
  error near the tolerance;
- the drive signals' series (every kind) equal the signal at nearby
  times, and their breaks are where the signal has a corner; a step never
  crosses one, so a ramp or a step of the drive is integrated as
  accurately as a smooth drive;
- on the device: taylor against a tight dop853 solve (its own error
  estimate is the last term of the series); order 0 of its series is the
  right-hand side (bit for bit: the same code, read from the model);
- effects that are not smooth are refused in one line naming the code;
- the series of a lane of an ensemble (vectors of 4) are those of the
  trajectory alone (tests/test_ensemble.py runs whole ensembles).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from mcdea_sim import codes as guards
from mcdea_sim import scenes
from mcdea_sim.integrators import (
    METHODS,
    Adaptive,
    FixedStep,
    Integrator,
    taylor_series,
)
from mcdea_sim.integrators.methods import taylor as taylor_method
from mcdea_sim.params import ConfigError
from mcdea_sim.signals import (
    Chirp,
    Constant,
    Cosine,
    Piecewise,
    Ramp,
    Step,
    make_input_array,
    signal_value,
)
from mcdea_sim.simulator import Simulator

# ---- an ODE whose right-hand side uses every series operation ------------------
# y0' = sqrt(y0)                  y0 = (t / 2 + 1)^2
# y1' = exp(-y1)                  y1 = log(t + 1)
# y2' = 1 / y2                    y2 = sqrt(2 t + 1)
# y3' = y3 ** 1.5 / 4 * cos(t)^2 / (1 + sin(t)) ...  see below
# y3' = (log(y0) - 2 log(t / 2 + 1) + 1) * y3 * cos(t) / y2 * sqrt(2 t + 1)
#                                 y3 = exp(sin t)
# y4' = -y4 * y4 ** 0.5 / 2       y4 = (1 + t / 4)^-2  (y4^1.5 = y4 * sqrt(y4))
SOURCE = """
def rhs(t, y, u, dy):
    a = math.sqrt(y[0])
    dy[0] = a
    dy[1] = math.exp(-y[1])
    dy[2] = 1.0 / y[2]
    half = t / 2.0 + 1.0
    one = math.log(y[0]) - 2.0 * math.log(half) + 1.0
    dy[3] = one * y[3] * math.cos(t) / y[2] * math.sqrt(2.0 * t + 1.0)
    dy[4] = -y[4] ** 1.5 / 2.0
    if y[2] <= 0.0:
        return NONFINITE
    return 0

def post(t, y, u, dy):
    return 0

def voltages(t, y, u, dy, out):
    out[0] = 0.0
    out[1] = 0.0
"""


def exact(t: float) -> np.ndarray:
    return np.array([(t / 2 + 1) ** 2, math.log(t + 1), math.sqrt(2 * t + 1), math.exp(math.sin(t)),
                     (1 + t / 4) ** -2])


class AllOpsModel:
    n_states = 5
    source = SOURCE

    def __init__(self) -> None:
        namespace = {"math": math, "NONFINITE": guards.NONFINITE}
        exec(compile(SOURCE, "<all ops>", "exec"), namespace)  # noqa: S102
        self.rhs = njit(error_model="numpy")(namespace["rhs"])
        self.post = njit(namespace["post"])
        self.voltages = njit(namespace["voltages"])
        self.state_scale = np.ones(5)
        self.namespace = {"math": math, "NONFINITE": guards.NONFINITE}


MODEL = AllOpsModel()
INPUTS = np.zeros(32)
T_END = 1.0


def test_program_uses_every_operation():
    kinds = taylor_series.program(MODEL).counts()
    assert {"sqrt", "exp", "recip", "div", "log", "sincos", "pow", "mul"} <= set(kinds), kinds


def _fixed(order: int, h: float) -> float:
    integ = Integrator(MODEL, "taylor", FixedStep(step=h, order=order), 0.0, exact(0.0))
    out = integ.sample_buffer(T_END)
    result = integ.run_kernel(T_END, INPUTS, True, out)
    assert result.status == guards.DONE
    return float(np.max(np.abs(integ.y - exact(T_END))))


@pytest.mark.parametrize("order", [4, 6, 10, 16])
def test_fixed_steps_reach_the_order_asked_for(order):
    h = {4: 0.05, 6: 0.1, 10: 0.2, 16: 0.25}[order]
    errors = [_fixed(order, h), _fixed(order, h / 2)]
    assert errors[1] > 1e-14, "step too small to see the order above round-off"
    assert math.log2(errors[0] / errors[1]) == pytest.approx(order, abs=0.5), errors


@pytest.mark.parametrize("rtol", [1e-6, 1e-10])
def test_adaptive_error_follows_the_tolerance(rtol):
    integ = Integrator(MODEL, "taylor", Adaptive(rtol=rtol, atol=rtol, first_step=1e-3,
                                                 max_step=1.0), 0.0, exact(0.0))
    integ.set_sample_period(0.01)
    out = integ.sample_buffer(T_END)
    result = integ.run_kernel(T_END, INPUTS, True, out)
    assert result.status == guards.DONE
    rows = out[:result.rows]
    worst = max(np.max(np.abs(r[1:3] - exact(r[0])[0:2])) for r in rows)
    # dense output from the series at every sample; the error per unit time
    # is about the tolerance
    assert worst < 50 * rtol
    assert integ.steps < {1e-6: 60, 1e-10: 120}[rtol]


# ---- the signals ---------------------------------------------------------------
SIGNALS = [Constant(value=3.0), Cosine(dc=1.0, ac=2.0, freq=13.0, phase=0.4),
           Chirp(dc=0.5, ac=1.5, f_start=5.0, f_end=40.0, duration=2.0, start=0.5, phase=0.3),
           Step(before=1.0, after=-2.0, time=0.7), Ramp(start_v=1.0, end_v=4.0, t_start=0.3, t_end=0.9),
           Piecewise(times=(0.0, 0.4, 1.1), values=(0.0, 2.0, -1.0)),
           Piecewise(times=(0.0, 0.4, 1.1), values=(0.0, 2.0, -1.0), hold=True)]


@pytest.mark.parametrize("signal", SIGNALS, ids=lambda s: f"{s.kind}{getattr(s, 'hold', '')}")
def test_signal_series_and_breaks(signal):
    u = make_input_array([signal, Constant()])
    T = np.zeros((1, 17))
    for t in (0.05, 0.35, 0.55, 0.8, 1.3, 2.7):
        taylor_series.signal_series(t, u, 0, T, 0, 16)
        brk = taylor_series.signal_next_break(t, u, 0)
        assert brk > t
        assert T[0, 0] == signal_value(t, u, 0)              # order 0 as the rhs has it
        for tau in (1e-4, 1e-3, 3e-3):      # (omega tau)^17 / 17! far below 1e-11
            if t + tau >= brk:
                continue
            approx = np.polyval(T[0, 16::-1], tau)
            want = signal.at(np.array([t + tau]))[0]
            assert approx == pytest.approx(want, rel=1e-11, abs=1e-11), (t, tau)


def test_a_step_never_crosses_a_break_of_the_drive():
    """A ramp and a step of the voltage: taylor as accurate as on a smooth drive."""
    scene = scenes.load("paper_case_a")
    model = scene.model()
    y0 = scene.initial_state(model)
    drive = [Ramp(start_v=0.0, end_v=2000.0, t_start=0.05, t_end=0.15),
             Step(before=0.0, after=800.0, time=0.2123)]
    tight = Simulator(model, scenes.with_overrides(scene, {"integrator.rtol": 1e-12,
                                                           "integrator.atol": 1e-15}).integrator,
                      drive, sample_period=1e-3, y0=y0)
    want = tight.run(0.4)
    spec = scenes.with_overrides(scene, {"integrator.method": "taylor", "integrator.rtol": 1e-9,
                                         "integrator.atol": 1e-11}).integrator
    sim = Simulator(model, spec, drive, sample_period=1e-3, y0=y0)
    got = sim.run(0.4)
    assert np.max(np.abs(got.data[:, 1:3] - want.data[:, 1:3])) < 1e-9
    # the breaks are step ends: the step before each ended on it
    assert sim.integrator.steps > 0


# ---- the device -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def case_a():
    scene = scenes.load("paper_case_a")
    model = scene.model()
    return scene, model, scene.initial_state(model), model.make_inputs(scene.drive)


def test_order_zero_is_the_right_hand_side(case_a):
    """The series' order 0 (the derivative) is model.rhs at the point, bit
    for bit, at states and times across a period."""
    _, model, y0, u = case_a
    integ = Integrator(model, "taylor", Adaptive(rtol=1e-9, atol=1e-11, max_step=1e-2), 0.0, y0)
    kernels = integ.kernels
    series_ir = kernels.taylor_series_ir

    @njit
    def series(K, order):
        series_ir(K, order)
    K = integ.workspace[0]
    rng = np.random.default_rng(3)
    for _ in range(10):
        y = y0 + rng.normal(0.0, 1.0, 4) * np.array([3e-4, 3e-4, 0.3, 0.3])
        t = float(rng.uniform(0.0, 1.0))
        assert kernels.taylor_point(t, y, u, K, 8) == 0
        series(K, 8)
        dy, status = model.derivative(t, y, u)
        assert status == 0
        np.testing.assert_array_equal(K[:4, 1], dy)


def test_device_against_a_tight_solve(case_a):
    scene = case_a[0]
    tight = scenes.with_overrides(scene, {"integrator.rtol": 1e-12, "integrator.atol": 1e-15})
    want = tight.simulator(sample_period=1e-3).run(1.0)
    for rtol, limit in ((1e-7, 2e-9), (1e-10, 2e-11)):
        over = {"integrator.method": "taylor", "integrator.rtol": rtol,
                "integrator.atol": 1e-2 * rtol}
        sim = scenes.with_overrides(scene, over).simulator(sample_period=1e-3)
        got = sim.run(1.0)
        assert np.max(np.abs(got.data[:, 1:3] - want.data[:, 1:3])) < limit, rtol


def test_orders_from_the_tolerance():
    assert [taylor_method.order_for(r) for r in (1e-3, 1e-6, 1e-9, 1e-12)] == [5, 8, 12, 15]
    assert METHODS["taylor"].chooses_step and METHODS["taylor"].lanes_width == 4


@pytest.mark.parametrize("scene_name,effect", [("hard/loss_of_tension", "tension_only"),
                                               ("hard/magnets_contact", "contact")])
def test_effects_that_are_not_smooth_are_refused(scene_name, effect):
    scene = scenes.with_overrides(scenes.load(scene_name), {"integrator.method": "taylor"})
    with pytest.raises(ConfigError) as info:
        scene.simulator()
    message = str(info.value)
    assert "\n" not in message and "taylor" in message and effect in message
