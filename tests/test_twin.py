"""The digital twin (``mcdea_sim.studies.twin``) and ``mcdea-sim twin``.

References: the Kalman filter written out from the textbook (for the
filter's algebra, for the asynchronous update of a window and for the
innovation statistics on a linear model), the simulator with known
parameters (and the true values a recording carries), Rerun's own reader."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import threadpoolctl

from mcdea_sim import cli, scenes
from mcdea_sim.params import ConfigError
from mcdea_sim.sensor import displacement_to_range
from mcdea_sim.signals import U_ENABLED, U_FLAGS, U_SIDE, Piecewise
from mcdea_sim.studies.twin import (
    JUMP_S,
    Twin,
    TwinSettings,
    chi2_bound,
    etkf,
    hermite,
    share_signal,
)

NOISE = 2e-6
#: the truth: the shipped case (a) device's gap and viscosity (the readings are its)
_CASE_A = scenes.load("paper_case_a")
GAP = _CASE_A.device.gap
ETA = next(e.params.eta for e in _CASE_A.effects if e.name == "viscosity")
KEYS = ["device.gap", "effects.viscosity.eta"]
#: 10 % off, as the goals say
START = {"device.gap": GAP * 1.1, "effects.viscosity.eta": ETA * 0.9}


# ---- the filter's algebra against the textbook Kalman filter ---------------------------
def kalman_update(mean, cov, H, R, y):
    """The textbook Kalman update (and the NIS of its innovation)."""
    S = H @ cov @ H.T + R
    K = np.linalg.solve(S, H @ cov).T
    d = y - H @ mean
    return mean + K @ d, (np.eye(len(mean)) - K @ H) @ cov, float(d @ np.linalg.solve(S, d))


@pytest.mark.parametrize("inflation", [1.0, 1.3])
def test_etkf_is_the_kalman_update_of_its_ensemble(inflation):
    """Given the ensemble's mean and (inflated) covariance, the ETKF's
    analysis mean and covariance are the Kalman filter's, exactly."""
    rng = np.random.default_rng(3)
    n, N, p = 3, 40, 5
    X = rng.normal(size=(n, 1)) + rng.normal(size=(n, n)) @ rng.normal(size=(n, N))
    H = rng.normal(size=(p, n))
    r = rng.uniform(0.5, 2.0, size=p)
    y = rng.normal(size=p)
    result = etkf(X, H @ X, y, r, inflation)
    mean = X.mean(axis=1)
    cov = inflation * np.cov(X)
    want_mean, want_cov, want_nis = kalman_update(mean, cov, H, np.diag(r), y)
    np.testing.assert_allclose(result.ensemble.mean(axis=1), want_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.cov(result.ensemble), want_cov, rtol=1e-9, atol=1e-12)
    assert result.nis == pytest.approx(want_nis, rel=1e-9)
    assert result.dof == p


def _oscillator(dt=0.01, omega=2 * math.pi * 3.0, zeta=0.05):
    """A damped linear oscillator (position, velocity), exactly discretised."""
    from scipy.linalg import expm
    A = np.array([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]])
    return expm(A * dt)


def _filter_windows(N, windows=40, seed=0):
    """An ETKF whose members are propagated through windows of four steps,
    with observations of the position at three times inside each window (as
    the twin assimilates a window's readings at its end), against the
    Kalman filter of the same model (process noise at the window start)."""
    rng = np.random.default_rng(seed)
    F = _oscillator()
    Q = np.diag([1e-6, 1e-4])
    H = np.array([[1.0, 0.0]])
    r = 1e-4
    obs_steps = (1, 2, 4)
    truth = np.array([1.0, 0.0])
    mean, cov = np.array([0.8, 0.5]), np.diag([0.04, 0.25])
    members = rng.multivariate_normal(mean, cov, size=N).T
    for _ in range(windows):
        truth = truth + rng.multivariate_normal(np.zeros(2), Q)
        path, ys = truth.copy(), []
        for step in range(1, 5):
            path = F @ path
            if step in obs_steps:
                ys.append(float((H @ path)[0]) + rng.normal(0, math.sqrt(r)))
        truth = path
        y = np.array(ys)
        # Kalman: the joint Gaussian of (end state, observations) given the start
        prior = cov + Q
        M = {j: np.linalg.matrix_power(F, j) for j in range(5)}
        G = np.vstack([H @ M[j] for j in obs_steps])
        end = M[4] @ mean
        P_end = M[4] @ prior @ M[4].T
        C = M[4] @ prior @ G.T
        S = G @ prior @ G.T + r * np.eye(len(y))
        K = np.linalg.solve(S, C.T).T
        mean = end + K @ (y - G @ mean)
        cov = P_end - K @ C.T
        # the ensemble: the members' trajectories give the predicted observations
        members = members + rng.multivariate_normal(np.zeros(2), Q, size=N).T
        predicted = np.vstack([H @ M[j] @ members for j in obs_steps])
        members = etkf(M[4] @ members, predicted, y, r).ensemble
    return members, mean, cov


def test_the_ensemble_filter_converges_to_the_kalman_filter():
    """Mean and covariance within a tenth of the Kalman filter's standard
    deviations with 300 members, closer than with 20 (median of 3 seeds)."""
    errors = {}
    with threadpoolctl.threadpool_limits(1, "blas"):
        for N in (20, 300):
            runs = []
            for seed in range(3):
                members, mean, cov = _filter_windows(N, seed=seed)
                std = np.sqrt(np.diag(cov))
                runs.append((np.max(np.abs(members.mean(axis=1) - mean) / std),
                             np.max(np.abs(np.cov(members) - cov) / np.outer(std, std))))
            errors[N] = np.median(np.array(runs), axis=0)
    assert errors[300][0] < 0.1 and errors[300][1] < 0.15, errors
    assert errors[300][0] < errors[20][0] and errors[300][1] < errors[20][1], errors


def test_normalised_innovations_are_chi_square_on_a_right_model():
    """On a linear Gaussian model, the NIS has the mean of its degrees of
    freedom and exceeds its 1 - alpha bound about alpha of the time."""
    rng = np.random.default_rng(7)
    n, N, p, trials = 2, 100, 3, 1500
    H = rng.normal(size=(p, n))
    r = 0.3
    nis, over = [], 0
    limit = threadpoolctl.threadpool_limits(1, "blas")
    for _ in range(trials):
        mean = rng.normal(size=n)
        std = rng.uniform(0.7, 1.2, size=n)
        truth = mean + std * rng.standard_normal(n)
        X = mean[:, None] + std[:, None] * rng.standard_normal((n, N))
        y = H @ truth + rng.normal(0, math.sqrt(r), size=p)
        result = etkf(X, H @ X, y, r)
        nis.append(result.nis)
        over += result.nis > chi2_bound(p, 0.05)
    limit.unregister()
    assert np.mean(nis) == pytest.approx(p, abs=4 * math.sqrt(2 * p / trials) + 0.05)
    assert over / trials == pytest.approx(0.05, abs=0.015)


def test_hermite_is_exact_for_a_cubic():
    t = np.array([0.0, 0.3, 0.7, 1.0])
    d = 2 - t + 0.5 * t ** 2 - 3 * t ** 3
    v = -1 + t - 9 * t ** 2
    at = np.linspace(0, 1, 17)
    np.testing.assert_allclose(hermite(t, d, v, at), 2 - at + 0.5 * at ** 2 - 3 * at ** 3, atol=1e-13)


def test_settings_are_checked():
    with pytest.raises(ConfigError, match=r"twin.members = 1.*\[2, 4096\]"):
        TwinSettings(members=1)
    with pytest.raises(ConfigError, match="whole number"):
        TwinSettings(members=2.5)
    with pytest.raises(ConfigError, match="unknown parameter"):
        TwinSettings.from_mapping({"walks": 1.0})


# ---- the twin on the device model ------------------------------------------------------
def device_readings(scene, duration, seed=5):
    sim = scene.simulator(1e-3)
    samples = sim.advance(duration, exact=True)
    rng = np.random.default_rng(seed)
    return samples.t, [displacement_to_range(samples.data[:, 1 + k], k, scene.sensor,
                                             samples.valid, rng) for k in (0, 1)]


def follow(twin, t, readings, duration, period):
    updates = []
    fed = 0.0
    for k in range(round(duration / period)):
        t_end = (k + 1) * period
        if t_end > fed:
            lo, hi = np.searchsorted(t, [fed, fed + 0.5], side="right")
            for side in (0, 1):
                twin.add_readings(t[lo:hi], side, readings[side][lo:hi])
            fed += 0.5
        updates.append(twin.update(t_end))
    return updates


def test_the_twin_finds_gap_and_viscosity_from_ten_percent_off():
    """Case (a) at 63 Hz, 2 um laser noise: within 1 % (gap) and 5 %
    (viscosity) of the truth, the truth within the band (3 std)."""
    scene = scenes.load("paper_case_a", {"sensor.noise_std": NOISE})
    t, readings = device_readings(scene, 2.6)
    twin = Twin(scene, KEYS, TwinSettings(update_period=0.02), start=START, sample_period=1e-3)
    last = follow(twin, t, readings, 2.5, 0.02)[-1]
    assert abs(last.mean[0] / GAP - 1) < 0.01
    assert abs(last.mean[1] / ETA - 1) < 0.05
    assert abs(last.mean[0] - GAP) < 3 * last.std[0]
    assert abs(last.mean[1] - ETA) < 3 * last.std[1]
    assert last.level == 0
    assert twin.counts["readings_used"] == twin.counts["readings_received"] == 5000
    # the innovations are consistent: about one per degree of freedom
    assert 0.5 < last.nis / last.dof < 2.0
    # predicted readings: the last reading of each laser, within a few noise std
    for side in (0, 1):
        _, predicted, _ = last.predicted[side]
        assert abs(predicted - last.measured[side][1]) < 5 * NOISE


@pytest.mark.parametrize("method, scene, overrides, want", [
    ("auto", "paper_case_a", {}, "taylor"),                 # smooth effects, dop853: taylor
    ("taylor", "paper_case_a", {}, "taylor"),
    ("dop853", "paper_case_a", {}, "dop853"),
    ("scene", "paper_case_a", {}, "dop853"),                # the scene's default integrator
    ("auto", "paper_case_a", {"integrator.method": "dopri5"}, "dopri5"),   # the scene's choice
    ("auto", "hard/magnets_contact", {"integrator.method": "dop853"}, "dop853"),   # contact
    ("dop853", "hard/magnets_contact", {}, "dop853"),
])
def test_the_members_integrate_with_the_method_the_setting_says(method, scene, overrides, want):
    twin = Twin(scenes.load(scene, overrides), ["device.gap"], TwinSettings(members=4, method=method))
    for lane in twin.ensemble.lanes:
        assert lane.integrator.method.name == want
        assert lane.integrator.controller.rtol == 1e-6 and lane.integrator.controller.atol == 1e-9
    if want == "taylor":   # the twin's order unless the scene sets one
        assert lane.integrator.controller.order == 12
        ordered = Twin(scenes.load(scene, {"integrator.order": 9}), ["device.gap"],
                       TwinSettings(members=4, method=method))
        assert ordered.ensemble.lanes[0].integrator.controller.order == 9


def test_taylor_members_on_a_scene_with_contact_is_one_line():
    with pytest.raises(ConfigError) as info:
        Twin(scenes.load("hard/magnets_contact"), ["device.gap"], TwinSettings(members=4, method="taylor"))
    message = str(info.value)
    assert message.startswith("twin.method = 'taylor'") and "contact" in message
    assert "dop853" in message and "\n" not in message
    with pytest.raises(ConfigError, match="twin.method = 'rk45': allowed values are auto, taylor"):
        TwinSettings(method="rk45")


def test_taylor_and_dop853_members_give_the_same_estimates():
    """The same filter (seed, readings) with members on taylor and on dop853:
    the estimates agree within their standard deviations (the integration
    errors of both are far below the laser noise)."""
    scene = scenes.load("paper_case_a", {"sensor.noise_std": NOISE})
    t, readings = device_readings(scene, 1.6)
    last = {}
    for method in ("taylor", "dop853"):
        twin = Twin(scene, KEYS, TwinSettings(update_period=0.05, method=method), start=START,
                    sample_period=1e-3)
        assert twin.ensemble.lanes[0].integrator.method.name == method
        last[method] = follow(twin, t, readings, 1.5, 0.05)[-1]
    a, b = last["taylor"], last["dop853"]
    assert np.all(np.abs(a.mean - b.mean) < np.minimum(a.std, b.std))
    # and both found the device
    for u in (a, b):
        assert abs(u.mean[0] / GAP - 1) < 0.01 and abs(u.mean[1] / ETA - 1) < 0.05


def test_commands_out_of_order_leave_no_knots_closer_than_a_jump():
    """Commands of a 1 kHz stream with jittered times (out of order: each put
    just after the last knot): the command model's knots stay at least
    ``JUMP_S`` apart, and ``taylor`` members follow it as ``dop853`` ones do
    (a knot a few ulp after the last with another voltage was a slope of
    1e20 V/s: every taylor member's step failed)."""
    scene = scenes.load("paper_case_a", {"sensor.noise_std": NOISE,
                                         "drive.I": {"kind": "constant", "value": 0.0}})
    rng = np.random.default_rng(0)
    times = np.arange(0.001, 0.06, 0.001)
    jittered = times + rng.normal(0.0, 3e-4, len(times))
    volts = 1740.0 + 1740.0 * np.cos(2 * np.pi * 63.0 * times)
    ends = {}
    for method in ("taylor", "dop853"):
        twin = Twin(scene, KEYS, TwinSettings(members=4, update_period=0.05, method=method))
        for t, v in zip(jittered, volts):
            twin.add_command(float(t), 0, float(v))
        knots = np.array([k[0] for k in twin._knots[0]])
        assert np.diff(knots).min() >= JUMP_S * (1 - 1e-6)
        twin.update(0.05)
        assert twin.event_counts.get("step_failed", 0) == 0 and twin.counts["member_resets"] == 0
        ends[method] = twin.states
    np.testing.assert_allclose(ends["taylor"][:2], ends["dop853"][:2], atol=1e-7)


def test_a_shared_command_table_is_each_lanes_own_set_signal():
    """The command model given to all members at once (encoded once) leaves
    every lane's inputs bit for bit as its own ``set_signal`` would, its own
    parameters and latched flags kept."""
    scene = scenes.load("paper_case_a", {"effects.breakdown": {}})
    shared = [scene.simulator(1e-3) for _ in range(3)]
    alone = [scene.simulator(1e-3) for _ in range(3)]
    rng = np.random.default_rng(1)
    for a, b in zip(shared, alone):
        own = np.array([1.0, 2.0]) + rng.random()
        for lane in (a, b):   # each pair its own parameter values
            lane.set_parameter_values(np.array([0, 1]), own)
    for lane in (shared[1], alone[1]):   # membrane I's field removed, a flag of II latched
        lane.inputs[U_ENABLED] = 0.0
        lane.inputs[U_SIDE + U_FLAGS] = 1.0
    table = Piecewise(times=(0.0, 0.001, 0.002, 0.003), values=(0.0, 100.0, 50.0, 75.0), hold=False)
    for side in (0, 1):
        share_signal(shared, side, table)
        for lane in alone:
            lane.set_signal(side, table)
        for a, b in zip(shared, alone):
            np.testing.assert_array_equal(a.inputs, b.inputs)
            assert a.signals[side] is table
    assert not np.array_equal(shared[0].inputs, shared[1].inputs)


def test_bad_readings_are_counted_and_dropped():
    scene = scenes.load("paper_case_a", {"sensor.noise_std": NOISE})
    t, readings = device_readings(scene, 0.5)
    twin = Twin(scene, KEYS, TwinSettings(update_period=0.02), sample_period=1e-3)
    bad = readings[0].copy()
    bad[10:20] = np.nan
    bad[20:25] = np.inf
    twin.add_readings(t[:100], 0, bad[:100])
    twin.add_readings(t[:100][::-1], 1, readings[1][:100][::-1])   # out of order
    twin.add_readings(t[50:60], 1, readings[1][50:60])             # duplicates
    for k in range(5):
        twin.update((k + 1) * 0.02)
    twin.add_readings(t[:5], 0, readings[0][:5])                   # late
    twin.add_readings(t[200:300:2], 0, readings[0][200:300:2])     # every other one missing
    for k in range(5, 16):
        twin.update((k + 1) * 0.02)
    c = twin.counts
    assert c["readings_nan"] == 10 and c["readings_out_of_range"] == 5
    assert c["readings_out_of_order"] >= 99 and c["readings_duplicate"] == 10
    assert c["readings_late"] == 5
    assert c["readings_missing"] >= 49
    assert np.all(np.isfinite(twin.last.mean))


def test_a_parameter_that_is_not_a_field_is_one_line():
    scene = scenes.load("paper_case_a")
    for key, words in (("device.gapp", ["--params.device.gapp", "allowed"]),
                       ("effects.contact.stiffness", ["does not enable"]),
                       ("sensor.noise_std", ["only device.FIELD"])):
        with pytest.raises(ConfigError) as info:
            Twin(scene, [key])
        assert all(w in str(info.value) for w in words) and "\n" not in str(info.value)


@pytest.mark.slow
def test_a_viscosity_step_is_flagged_and_tracked():
    """A 15 % step of the viscosity at 4 s: WARN within 2 s, the estimate
    within 5 % of the new value within 5 s, OK again after it."""
    at, new = 4.0, ETA * 1.15
    scene = scenes.load("paper_case_a", {"sensor.noise_std": NOISE,
                                         "changes": [{"at": at, "set": {"effects.viscosity.eta": new}}]})
    t, readings = device_readings(scene, 12.1)
    twin = Twin(scene, KEYS, TwinSettings(update_period=0.02), start=START, sample_period=1e-3)
    updates = follow(twin, t, readings, 12.0, 0.02)
    before = [u for u in updates if u.t < at]
    assert all(u.level == 0 for u in before if u.t > 1.0)
    first_warn = next(u for u in updates if u.t >= at and u.level == 1)
    assert first_warn.t - at < 2.0
    assert "effects.viscosity.eta moved from" in first_warn.message
    tracked = next(u for u in updates if u.t >= at + 5.0)
    assert abs(tracked.mean[1] / new - 1) < 0.05
    assert updates[-1].level == 0 and abs(updates[-1].mean[1] / new - 1) < 0.01


@pytest.mark.slow
def test_no_warning_in_ten_minutes_of_an_unchanged_device():
    scene = scenes.load("paper_case_a", {"sensor.noise_std": NOISE})
    sim = scene.simulator(1e-3)
    rng = np.random.default_rng(11)
    twin = Twin(scene, KEYS, TwinSettings(update_period=0.02), start=START, sample_period=1e-3)
    levels, worst = [], 0.0
    for chunk in range(600):
        samples = sim.advance(chunk + 1.0 + 0.1, exact=False)
        for side in (0, 1):
            twin.add_readings(samples.t, side, displacement_to_range(
                samples.data[:, 1 + side], side, scene.sensor, samples.valid, rng))
        for k in range(50):
            u = twin.update(chunk + (k + 1) * 0.02)
            levels.append(u.level)
            if u.t > 2.0:
                worst = max(worst, u.window_ratio)
    assert max(levels) == 0, f"a WARN in 10 minutes (largest innovation ratio {worst:.2f})"
    assert abs(u.mean[0] / GAP - 1) < 0.01 and abs(u.mean[1] / ETA - 1) < 0.05


# ---- mcdea-sim twin over recordings ------------------------------------------------------
def record(tmp_path, duration=4.0, changes=None, name="dev.mcap"):
    overrides = {"sensor.noise_std": NOISE}
    if changes:
        overrides["changes"] = changes
    path = tmp_path / name
    args = ["run", "paper_case_a", "--duration", str(duration), "--record", str(path)]
    for key, value in overrides.items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    assert cli.main(args) == 0
    return path


def run_cli(capsys, *args):
    capsys.readouterr()   # what came before (a recording made by `run`)
    code = cli.main(["twin", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_offline_twin_against_the_recordings_truth(tmp_path, capsys):
    """A recording of ours with a viscosity step: the twin's estimates end
    near the recorded truth (the metadata and /mcdea/parameter_change say
    it), which the report shows beside them. The step's WARN is still open
    at the end (it clears after 2 s steady): no result yet, exit 3, one
    warning line saying what moved."""
    path = record(tmp_path, 5.0, [{"at": 2.5, "set": {"effects.viscosity.eta": ETA * 1.15}}])
    code, out, err = run_cli(capsys, path, "--params", ",".join(KEYS), "--json",
                             "--set", f"device.gap={GAP * 1.1}",
                             "--set", f"effects.viscosity.eta={ETA * 0.9}",
                             "--twin", "update_period=0.05")
    assert code == 3, err
    assert err.startswith("mcdea-sim twin: warning: the twin ended in WARN") and \
        err.count("\n") == 1 and "effects.viscosity.eta moved" in err, err
    report = json.loads(out)
    assert [p["kind"] for p in report["status"]["problems"]] == ["health_warn"]
    gap, eta = report["estimates"]["device.gap"], report["estimates"]["effects.viscosity.eta"]
    assert gap["true"] == GAP and eta["true"] == pytest.approx(ETA * 1.15)
    assert abs(gap["relative_error"]) < 0.01 and abs(eta["relative_error"]) < 0.05
    assert gap["start"] == pytest.approx(GAP * 1.1)
    assert report["true_changes"] == [{"time": 2.5, "key": "effects.viscosity.eta",
                                       "value": pytest.approx(ETA * 1.15)}]
    warn = [t for t in report["transitions"] if t["level"] == "WARN"]
    assert warn and 2.5 < warn[0]["t"] < 4.5
    assert report["noise_added_m"] == NOISE


def test_offline_twin_of_a_foreign_bag(tmp_path, capsys):
    """A bag from mcap's ROS 2 writer (steps of voltage, noisy readings,
    a namespace, NaN readings): no truth in it; the test knows it."""
    import fit_data
    truth = {"device.gap": 1.25e-3, "effects.viscosity.eta": 480.0}
    samples = fit_data.simulate(truth, duration=3.0)
    readings = fit_data.laser(samples, NOISE, 0.0)
    readings[0][100:110] = np.nan
    path = tmp_path / "rig.mcap"
    fit_data.write_foreign_bag(path, [samples.t, samples.t], readings, fit_data.STEP_COMMANDS,
                               namespace="/rig7")
    code, out, err = run_cli(capsys, path, "--params", ",".join(KEYS), "--scene", "paper_case_a",
                             "--json", "--twin", "update_period=0.05")
    assert code == 0 and err == "", err        # --scene replaced nothing of a foreign bag
    report = json.loads(out)
    assert "true" not in report["estimates"]["device.gap"]
    assert report["skipped"]["nonfinite_readings"] == 10
    assert report["estimates"]["device.gap"]["mean"] == pytest.approx(1.25e-3, rel=0.01)
    assert report["estimates"]["effects.viscosity.eta"]["mean"] == pytest.approx(480, rel=0.1)


@pytest.mark.parametrize("args, words", [
    (["--params", "device.gapp"], ["--params.device.gapp", "allowed"]),
    (["--params", "device.gap", "--twin", "members=1"], ["--twin.members", "[2, 4096]"]),
    (["--params", "device.gap", "--twin", "memberz=40"], ["--twin.memberz", "unknown parameter"]),
    (["--params", "device.gap,device.gap"], ["named twice"]),
    (["--params", "device.gap", "--walk", "effects.viscosity.eta=0.1"], ["--walk", "one of --params"]),
    (["--params", "device.gap", "--rerun", "out.png"], ["--rerun", ".rrd"]),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, words):
    path = record(tmp_path, 0.2)
    code, out, err = run_cli(capsys, path, *args)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and all(w in err for w in words), err


def test_a_missing_recording_is_one_line(tmp_path, capsys):
    code, _, err = run_cli(capsys, tmp_path / "nothing.mcap", "--params", "device.gap")
    assert code == 2 and err.count("\n") == 1


def test_the_rerun_view_holds_estimates_bands_and_truth(tmp_path, capsys):
    from rrd import Rrd
    path = record(tmp_path, 1.0)
    rrd = tmp_path / "twin.rrd"
    code, _, err = run_cli(capsys, path, "--params", ",".join(KEYS), "--rerun", rrd,
                           "--twin", "update_period=0.05")
    assert code == 0, err
    view = Rrd(rrd)
    times, estimate = view.scalars("/twin/parameters/0/estimate")
    _, upper = view.scalars("/twin/parameters/0/upper")
    _, lower = view.scalars("/twin/parameters/0/lower")
    _, true = view.scalars("/twin/parameters/0/true")
    assert len(times) >= 19 and np.all(np.diff(times) > 0)   # one per update (50 ms)
    assert np.all(lower <= estimate) and np.all(estimate <= upper)
    np.testing.assert_allclose(true, GAP * 1e3)        # mm
    _, ratio = view.scalars("/twin/innovations/ratio")
    assert len(ratio) == len(times)
    _, innovation = view.scalars("/twin/readings/innovation_I")
    assert len(innovation) == len(times) and np.sqrt(np.mean(innovation ** 2)) < 5 * NOISE * 1e6


def test_an_existing_rerun_output_is_replaced_only_with_force(tmp_path, capsys):
    """``twin --rerun`` onto an existing file was written over; refused in
    one line (exit 2) as every other output, replaced with ``--force`` (no
    temporary file left)."""
    from rrd import Rrd
    path = record(tmp_path, 0.3)
    rrd = tmp_path / "out" / "twin.rrd"
    rrd.parent.mkdir()
    rrd.write_text("old")
    args = [path, "--params", "device.gap", "--rerun", rrd, "--twin", "update_period=0.05"]
    code, out, err = run_cli(capsys, *args)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert "--rerun" in err and "--force" in err and rrd.read_text() == "old"
    code, _, err = run_cli(capsys, *args, "--force")
    assert code == 0, err
    assert len(Rrd(rrd).scalars("/twin/parameters/0/estimate")[0]) > 0
    assert sorted(p.name for p in rrd.parent.iterdir()) == ["twin.rrd"]
