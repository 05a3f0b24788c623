"""Hard scenes (scenes/hard/): each runs to the end with finite states, the
guard it is about shows in the events, and where a reference makes sense the
trajectory matches an independent tight-tolerance solve of the same
right-hand side (scipy's Radau where the scene is stiff, DOP853 elsewhere).

Physical checks use docs/model.md's formulas restated here, not the simulator's.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mcdea_sim import analysis, scenes
from mcdea_sim import codes as guards
from mcdea_sim.signals import Constant
from mcdea_sim.simulator import Simulator

EPS0 = 8.8541878128e-12


# ---- references ----------------------------------------------------------------
def reference(scene, t_eval, y0=None, drive=None, t0=0.0, method="DOP853", rtol=1e-10,
              atol=1e-12):
    """scipy solve of the scene's right-hand side (``model.derivative``); a
    state past a physical limit gives NaN derivatives, so the solver shrinks."""
    model = scene.model()
    u = model.make_inputs(drive or scene.drive)
    y0 = scene.initial_state(model) if y0 is None else y0

    def f(t, y):
        dy, status = model.derivative(t, y, u)
        if status != guards.OK:
            dy[:] = np.nan
        return dy

    sol = solve_ivp(f, (t0, t_eval[-1]), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol)
    assert sol.status == 0, sol.message
    return sol.y.T


def run(name, duration=None, overrides=None, **kw):
    scene = scenes.load(name, overrides)
    sim = scene.simulator(**kw)
    samples = sim.run(scene.run.duration if duration is None else duration)
    return scene, sim, samples


def unguarded(scene):
    """The scene's simulator without the stability guard."""
    model = scene.model()
    return Simulator(model, scene.integrator, scene.drive, sample_period=1.0 / scene.run.sample_rate,
                     y0=scene.initial_state(model), stability_guard=False)


def kinds(sim):
    return [e.kind for e in sim.events]


def assert_finite(sim, samples):
    assert np.isfinite(sim.y).all()
    valid = samples.valid
    assert np.isfinite(samples.data[valid]).all()
    # REP 117: an invalid reading has NaN voltages but a held, finite position
    assert np.isfinite(samples.data[:, :5]).all()


def stretch(d, lp=1.2, L=7.5e-3):
    return lp * np.sqrt(d * d + L * L) / L


def locking_margin(d, lp, J=11.35, L=7.5e-3):
    l1 = stretch(d, lp, L)
    i1 = l1**2 + lp**2 + 1.0 / (l1**2 * lp**2)
    return 1.0 - (i1 - 3.0) / J


# ---- magnets in contact ---------------------------------------------------------
def test_magnets_contact_bounce_and_match_implicit_reference():
    scene, sim, s = run("hard/magnets_contact", duration=0.05)
    assert_finite(sim, s)
    assert s.valid.all()
    k = kinds(sim)
    assert "contact" in k and "separated" in k
    # they alternate, starting with a contact
    pairs = [e for e in k if e in ("contact", "separated")]
    assert pairs[0] == "contact"
    assert all(a != b for a, b in itertools.pairwise(pairs))
    gap = scene.device.gap + s.column("d_I") - s.column("d_II")
    contact = scene.source["effects"]["contact"]["contact_distance"]
    assert 0.0 < gap.min() < contact        # they touched, and did not pass through
    ref = reference(scene, s.t, method="Radau", rtol=1e-8)
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 1e-7   # m, of a 6 mm motion
    # the bounce loses energy: the magnets come back slower than they hit
    first = next(e.time for e in sim.events if e.kind == "separated")
    after = s.t > first
    assert np.abs(s.column("v_I")[after]).max() < 2.5


def test_magnets_collide_last_resort_holds_state_and_restarts():
    _scene, sim, s = run("hard/magnets_collide")
    failed = [e for e in sim.events if e.kind == "step_failed"]
    assert len(failed) == 1
    event = failed[0]
    assert 0.0 < event.time < 0.002
    assert f"t={event.time:.9g}" in event.detail and "magnet_distance_m" in event.detail
    bad = ~s.valid
    assert bad.any() and s.valid[s.t < event.time].all()
    assert np.isnan(s.data[bad, 5:]).all()                  # REP 117: invalid -> NaN
    held = s.data[bad, 1:5]
    assert np.isfinite(held).all() and (held == held[0]).all()  # the last valid state
    assert_finite(sim, s)
    # the device restarted from rest and serves valid readings again
    rest = sim.rest_state()
    np.testing.assert_allclose(sim.y[:4], rest[:4], atol=1e-12)
    more = sim.advance(sim.t + 0.01)
    assert len(more) and more.valid.all()
    np.testing.assert_allclose(more.column("d_I"), rest[0], atol=1e-9)


# ---- Gent locking ---------------------------------------------------------------
def test_gent_locking_approached_not_crossed():
    scene, sim, s = run("hard/gent_locking")
    assert_finite(sim, s)
    assert s.valid.all()
    assert "near_lock" in kinds(sim)
    lp = scene.device.prestretch
    margin = locking_margin(s.column("d_I"), lp)
    assert 0.0 < margin.min() < 0.05
    ref = reference(scene, s.t, method="Radau", rtol=1e-8)
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 1e-7


# ---- breakdown ---------------------------------------------------------------
def test_breakdown_latches_and_device_rings_down_to_rest():
    scene, sim, s = run("hard/breakdown")
    assert_finite(sim, s)
    events = [e for e in sim.events if e.kind == "breakdown"]
    assert len(events) == 1 and events[0].side == "I"
    t_b = events[0].time
    assert sim.faults() == (True, False)
    # independent: the field phi/H of the no-fault trajectory first passes
    # 90 V/um within the step before the event
    before = s.t <= t_b
    ref = reference(scene, s.t[before])
    d = ref[:, 0]
    H = scene.device.thickness / (stretch(d) * 1.2)
    field = scene.drive[0].at(s.t[before]) / H
    assert field[:-1].max() <= 90e6 * 1.001
    assert np.max(np.abs(ref[:, :2] - s.data[before, 1:3])) < 1e-8
    # latched: no field after the event although the command goes on
    assert (s.column("phi_I")[s.t > t_b + 1e-9] == 0.0).all()
    # after it: the no-voltage dynamics from the state at the event
    sim2 = scene.simulator()
    sim2.advance(t_b, exact=True)
    y_b = sim2.y.copy()
    after = s.t > t_b + 1e-9
    ref_after = reference(scene, s.t[after], y0=y_b, drive=(Constant(), Constant()), t0=t_b)
    assert np.max(np.abs(ref_after[:, :2] - s.data[after, 1:3])) < 1e-6
    rest = scene.model().equilibrium((0.0, 0.0))
    assert abs(s.column("d_I")[-1] - rest[0]) < 0.1 * abs(s.column("d_I")[after][0] - rest[0])


# ---- loss of tension ------------------------------------------------------------
def test_loss_of_tension_goes_slack_and_taut():
    scene, sim, s = run("hard/loss_of_tension")
    assert_finite(sim, s)
    k = kinds(sim)
    assert "slack" in k and "taut" in k
    slack = next(e for e in sim.events if e.kind == "slack")
    assert slack.side == "I"
    assert abs(slack.time - 0.05) < 2e-4          # the step makes it compressive at once
    # independent: at the step the Maxwell stress exceeds the elastic one
    i = int(np.searchsorted(s.t, slack.time))
    d = s.column("d_I")[i]
    l1 = stretch(d)
    elastic = 431.5e3 * (l1**2 - 1 / (l1**2 * 1.44)) / locking_margin(d, 1.2)
    H = scene.device.thickness / (l1 * 1.2)
    assert EPS0 * 2.8 * (10e3 / H) ** 2 > elastic
    ref = reference(scene, s.t)
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 1e-7


# ---- stiff damping: the default integrator must cope --------------------------
def test_stiff_damping_default_integrator_matches_implicit_reference():
    """No integrator block: the default (adaptive dop853, the shipped
    scenes' choice) stays stable by its error control, which shrinks the
    step, and matches the implicit reference."""
    scene = scenes.load("hard/stiff_damping")
    assert "integrator" not in scene.source       # the default integrator
    assert scene.integrator.method == "dop853" and scene.integrator.is_adaptive
    # the shipped scenes' choice: they carry no block either, and get the same
    assert "integrator" not in scenes.load("paper_case_a").source
    assert scenes.load("paper_case_a").integrator == scene.integrator
    assert (scene.integrator.rtol, scene.integrator.atol, scene.integrator.max_step) == (
        5e-10, 5e-12, 2e-3)
    sim = scene.simulator()
    s = sim.run(0.2)
    assert_finite(sim, s)
    ref = reference(scene, s.t, method="Radau", rtol=1e-10, atol=1e-15)
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 1e-6 * np.ptp(ref[:, 0]) + 1e-13


def test_stiff_damping_fixed_step_rk4_is_split_by_the_guard():
    """Fixed-step rk4 at h = 0.1 ms: the stability guard sees the fast
    eigenvalue and splits the step (step_reduced); the result matches the
    implicit reference, and the same step without the guard does not."""
    scene, sim, s = run("hard/stiff_damping", overrides={"integrator.method": "rk4"})
    assert scene.integrator.step == 1e-4 and not scene.integrator.is_adaptive
    assert_finite(sim, s)
    assert "step_reduced" in kinds(sim)
    ref = reference(scene, s.t, method="Radau", rtol=1e-9, atol=1e-14)
    motion = np.ptp(ref[:, 0])
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 1e-6 * motion + 1e-13
    # without the guard the same step is unstable: far off, or it fails
    raw = unguarded(scene)
    bad = raw.run(0.05)
    n = len(bad)
    off = np.nanmax(np.abs(bad.data[:, 1] - ref[:n, 0]))
    assert "step_failed" in kinds(raw) or not off < 100 * motion


def test_stiff_scene_with_a_huge_step_switches_to_implicit():
    scene = scenes.load("hard/stiff_damping", overrides={"integrator.method": "rk4",
                                                         "integrator.step": 5e-3})
    sim = scene.simulator()
    s = sim.run(0.2)
    assert "stiff_switch" in kinds(sim)
    assert sim.integrator.method.name == "rosenbrock23"
    ref = reference(scene, s.t, method="Radau", rtol=1e-9, atol=1e-14)
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 1e-5 * np.ptp(ref[:, 0]) + 1e-13


# ---- a fixed step far too large --------------------------------------------------
def test_step_too_large_is_split_and_matches_reference():
    scene, sim, s = run("hard/step_too_large")
    assert_finite(sim, s)
    reduced = [e for e in sim.events if e.kind == "step_reduced"]
    assert reduced and reduced[0].time == 0.0
    assert sim.substeps > 1
    np.testing.assert_allclose(s.t, np.arange(1, len(s) + 1) * 0.01, rtol=0, atol=1e-12)
    ref = reference(scene, s.t)
    assert np.max(np.abs(ref[:, :2] - s.data[:, 1:3])) < 2e-3 * np.ptp(ref[:, 0])
    # the scene's step as it stands is unstable
    raw = unguarded(scene)
    bad = raw.run(1.0)
    off = np.nanmax(np.abs(bad.data[:, 1] - ref[:len(bad), 0]))
    assert "step_failed" in kinds(raw) or not off < 0.1 * np.ptp(ref[:, 0])


# ---- period doubling -------------------------------------------------------------
def subharmonic(t, x, drive_hz):
    freqs, amp = analysis.spectrum(t, x)
    return amp[np.argmin(np.abs(freqs - drive_hz / 2))]


def test_period_doubling_subharmonic_grows():
    scene, sim, s = run("hard/period_doubling")
    assert_finite(sim, s)
    f = scene.drive[0].freq
    tail = s.t > 5.0
    t, d1, d2 = s.t[tail], s.column("d_I")[tail], s.column("d_II")[tail]
    f_resp, harmonic, mode = analysis.classify(t, d1, d2, f)
    assert harmonic == "sub" and abs(f_resp - f / 2) < 0.5 and mode == "in-phase"
    assert analysis.period_multiple(s.t, s.column("d_I"), s.column("v_I"), f, skip_s=5.0) == 2
    amplitude = subharmonic(t, d1, f)
    assert amplitude > 1e-4                       # m: a grown oscillation, not a seed
    # the independent solve reaches the same period-two orbit
    ref = reference(scene, s.t[::4], rtol=1e-9)
    t_ref = s.t[::4]
    keep = t_ref > 5.0
    assert abs(subharmonic(t_ref[keep], ref[keep, 0], f) - amplitude) < 0.02 * amplitude
    # with the published damping the same seed dies out
    damped = scenes.load("hard/period_doubling", overrides={"effects.viscosity.eta": 550.0})
    sim2 = damped.simulator()
    s2 = sim2.run(8.0)
    tail2 = s2.t > 5.0
    assert subharmonic(s2.t[tail2], s2.column("d_I")[tail2], f) < 1e-3 * amplitude
    assert analysis.period_multiple(s2.t, s2.column("d_I"), s2.column("v_I"), f, skip_s=5.0) == 1


# ---- energy balance, a short check and the one-hour run -------------------------
class EnergyBalance:
    """Work-energy balance of a run with gent, viscosity, maxwell and magnets,
    from docs/model.md's formulas: d/dt (kinetic + elastic + magnetic) = power of
    the Maxwell stress + power of the viscous stress.

    The membrane force ``-2 pi a H sig d / r`` with ``H = H0 / (l1 lp)`` is the
    gradient of ``U = V W(l1, lp)`` with ``V = 2 pi a L H0 / lp^2`` and
    ``W`` the Gent strain energy, so the elastic energy is that ``U``.
    """

    def __init__(self, scene) -> None:
        dev = scene.device
        self.a, self.L, self.H0 = dev.magnet_radius, dev.frame_radius - dev.magnet_radius, dev.thickness
        self.lp, self.m, self.gap = dev.prestretch, dev.mass, dev.gap
        eff = scene.source["effects"]
        self.mu, self.J = 431.5e3, 11.35
        self.eta = (eff.get("viscosity") or {}).get("eta", 550.0)
        self.eps = EPS0 * 2.8
        self.k, self.z = 0.0025, 0.93
        self.volume = 2 * math.pi * self.a * self.L * self.H0 / self.lp**2
        self.work_in = 0.0
        self.dissipated = 0.0
        self._last = None

    def energy(self, d1, d2, v1, v2):
        total = 0.5 * self.m * (v1**2 + v2**2)
        for d in (d1, d2):
            l1 = stretch(d, self.lp, self.L)
            i1 = l1**2 + self.lp**2 + 1 / (l1**2 * self.lp**2)
            total = total - 0.5 * self.mu * self.J * np.log(1 - (i1 - 3) / self.J) * self.volume
        s = self.gap + d1 - d2
        return total - self.k * s ** (1 - self.z) / (1 - self.z)

    def powers(self, d, v, phi):
        r = np.sqrt(d * d + self.L**2)
        l1 = self.lp * r / self.L
        H = self.H0 / (l1 * self.lp)
        lever = 2 * math.pi * self.a * H * d / r
        maxwell = lever * self.eps * (phi / H) ** 2 * v
        l1dot = self.lp * d * v / (self.L * r)
        viscous = lever * self.eta * l1dot / l1 * v
        return maxwell, viscous

    def add(self, samples) -> None:
        """Trapezoid integrals of the powers over consecutive samples."""
        t = samples.t
        cols = [samples.column(c) for c in ("d_I", "d_II", "v_I", "v_II", "phi_I", "phi_II")]
        p_in = np.zeros_like(t)
        p_out = np.zeros_like(t)
        for d, v, phi in ((cols[0], cols[2], cols[4]), (cols[1], cols[3], cols[5])):
            mx, vs = self.powers(d, v, phi)
            p_in += mx
            p_out += vs
        if self._last is not None:
            t = np.r_[self._last[0], t]
            p_in = np.r_[self._last[1], p_in]
            p_out = np.r_[self._last[2], p_out]
        self.work_in += np.trapezoid(p_in, t)
        self.dissipated += np.trapezoid(p_out, t)
        self._last = (t[-1], p_in[-1], p_out[-1])


def energy_balance_run(duration, chunk, sample_rate=10000.0):
    scene = scenes.load("hard/one_hour")
    sim = scene.simulator(sample_period=1.0 / sample_rate)
    bal = EnergyBalance(scene)
    start = bal.energy(*sim.y[:4])
    first = sim.advance(0.0, exact=True)    # nothing: the balance starts at t = 0
    assert len(first) == 0
    y0 = sim.y.copy()
    # t = 0 is not on the sample grid written by advance: seed the trapezoid
    phi0 = [s.at(np.array([0.0]))[0] for s in scene.drive]
    p = [bal.powers(y0[k], y0[2 + k], phi0[k]) for k in (0, 1)]
    bal._last = (0.0, p[0][0] + p[1][0], p[0][1] + p[1][1])
    amplitudes = []
    t = 0.0
    while t < duration - 1e-9:
        t = min(duration, t + chunk)
        s = sim.advance(t, exact=True)
        assert s.valid.all() and np.isfinite(s.data).all()
        bal.add(s)
        amplitudes.append(np.ptp(s.column("d_I")[-2000:]))
    end = bal.energy(*sim.y[:4])
    assert sim.events == []
    return start, end, bal, amplitudes


def check_balance(start, end, bal):
    assert bal.work_in > 0 and bal.dissipated > 0
    residual = (end - start) - (bal.work_in - bal.dissipated)
    assert abs(residual) < 1e-6 * bal.dissipated, (residual, bal.dissipated)


def test_energy_balance_short():
    start, end, bal, _ = energy_balance_run(10.0, 2.0)
    check_balance(start, end, bal)


@pytest.mark.slow
def test_one_hour_run_energy_balance_and_steady_amplitude():
    start, end, bal, amplitudes = energy_balance_run(3600.0, 10.0)
    check_balance(start, end, bal)
    # a steady resonance stays steady for the hour
    steady = np.array(amplitudes[2:])
    assert np.ptp(steady) < 1e-6 * steady.mean()
