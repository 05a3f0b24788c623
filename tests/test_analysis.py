"""Analysis functions against signals with known answers, and on real runs."""

from __future__ import annotations

import numpy as np
import pytest

from mcdea_sim import analysis, scenes

T = np.arange(0, 4.0, 1e-4)


def test_spectrum_reads_amplitudes_of_lines():
    x = 3e-3 * np.cos(2 * np.pi * 50 * T) + 1e-3 * np.sin(2 * np.pi * 120 * T) + 0.7
    f, a = analysis.spectrum(T, x)
    assert a[np.argmin(abs(f - 50))] == pytest.approx(3e-3, rel=1e-3)
    assert a[np.argmin(abs(f - 120))] == pytest.approx(1e-3, rel=1e-3)
    assert analysis.dominant_frequency(T, x)[0] == pytest.approx(50.0, abs=0.01)


def test_beat_of_two_close_tones():
    x = np.cos(2 * np.pi * 62 * T) + np.cos(2 * np.pi * 64.5 * T)
    f_beat, env = analysis.beat(T, x)
    assert f_beat == pytest.approx(2.5, rel=1e-3)
    mid = slice(len(T) // 4, 3 * len(T) // 4)
    np.testing.assert_allclose(env[mid], np.abs(2 * np.cos(np.pi * 2.5 * T[mid])), atol=0.02)


@pytest.mark.parametrize("ratio, name", [(2.0, "super"), (1.0, "primary"), (0.5, "sub")])
@pytest.mark.parametrize("sign, mode", [(1, "in-phase"), (-1, "antiphase")])
def test_classify_harmonic_and_mode(ratio, name, sign, mode):
    drive = 40.0
    d1 = 1e-3 * np.cos(2 * np.pi * ratio * drive * T + 0.3) + 2e-4 * np.cos(2 * np.pi * drive * T)
    d2 = sign * 0.5e-3 * np.cos(2 * np.pi * ratio * drive * T + 0.5)
    f, harmonic, got_mode = analysis.classify(T, d1, d2, drive)
    assert f == pytest.approx(ratio * drive, rel=1e-3)
    assert harmonic == name
    assert got_mode == mode


def test_poincare_counts_period_one_and_two():
    drive = 25.0
    x1 = np.cos(2 * np.pi * drive * T)
    v1 = -np.sin(2 * np.pi * drive * T)
    x2 = x1 + 0.5 * np.cos(np.pi * drive * T)        # period doubled
    v2 = v1 - 0.5 * np.sin(np.pi * drive * T)
    assert analysis.period_multiple(T, x1, v1, drive) == 1
    assert analysis.period_multiple(T, x2, v2, drive) == 2


def test_poincare_section_of_a_period_two_signal_is_its_two_known_points():
    """x = A cos(w t + a) + B cos(w t / 2 + b) and its derivative v, on a grid
    that does not hold the strobe times: by the clock (t_k = k / f) the
    section is x_k = A cos a + (-1)^k B cos b, v_k = -w (A sin a + (-1)^k
    (B / 2) sin b); strobed by a drive V0 + V1 cos(w t + c), whose upward
    crossings of V0 are at w t_k + c = 3 pi / 2 + 2 pi k, it is the signal
    at those t_k."""
    f, amp, a, sub, b, c = 23.7, 1.3e-3, 0.4, 0.5e-3, -1.1, 0.9
    w = 2 * np.pi * f
    t = np.arange(0.0, 2.0, 1.3e-5)

    def state(time):
        x = amp * np.cos(w * time + a) + sub * np.cos(w * time / 2 + b)
        v = -w * (amp * np.sin(w * time + a) + 0.5 * sub * np.sin(w * time / 2 + b))
        return x, v

    x, v = state(t)
    # linear interpolation is within h^2 / 8 of the largest second derivative
    h = t[1] - t[0]
    x_tol = h ** 2 / 8 * w ** 2 * (amp + sub / 4)
    v_tol = h ** 2 / 8 * w ** 3 * (amp + sub / 8)
    skip = 0.3
    times, points = analysis.poincare(t, x, v, f, skip_s=skip)
    k = np.arange(np.ceil(skip * f), np.ceil(t[-1] * f))          # k / f in [skip, t[-1])
    np.testing.assert_allclose(times, k / f, rtol=0, atol=1e-12)
    sign = (-1.0) ** k
    expected = np.column_stack([amp * np.cos(a) + sign * sub * np.cos(b),
                                -w * (amp * np.sin(a) + sign * 0.5 * sub * np.sin(b))])
    np.testing.assert_allclose(points[:, 0], expected[:, 0], rtol=0, atol=x_tol)
    np.testing.assert_allclose(points[:, 1], expected[:, 1], rtol=0, atol=v_tol)

    phi = 1500.0 + 900.0 * np.cos(w * t + c)
    times, points = analysis.poincare(t, x, v, phi=phi, level=1500.0, skip_s=skip)
    first = np.ceil((skip * w + c - 1.5 * np.pi) / (2 * np.pi))
    k = np.arange(first, np.floor((t[-1] * w + c - 1.5 * np.pi) / (2 * np.pi)) + 1)
    crossings = (1.5 * np.pi + 2 * np.pi * k - c) / w
    np.testing.assert_allclose(times, crossings, rtol=0, atol=1e-9)
    x_k, v_k = state(crossings)
    np.testing.assert_allclose(points[:, 0], x_k, rtol=0, atol=x_tol)
    np.testing.assert_allclose(points[:, 1], v_k, rtol=0, atol=v_tol)


def test_case_d_beats_at_twice_the_frequency_difference():
    """Case d drives at 31 and 32 Hz; the superharmonic responses at 62 and 64
    Hz beat at 2 Hz."""
    scene = scenes.load("paper_case_d")
    sim = scene.simulator()
    sim.run(2.0)
    samples = sim.run(6.0)
    f_beat, _ = analysis.beat(samples.t, samples.column("d_I"))
    assert f_beat == pytest.approx(2.0, rel=0.02)


def test_case_a_steady_response_is_periodic():
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1e-4)
    sim.run(3.0)
    s = sim.run(1.0)
    assert analysis.period_multiple(s.t, s.column("d_I"), s.column("v_I"), 63.0) == 1


def test_peaks_and_analytic_signal_match_scipy():
    """Our copies of scipy.signal's find_peaks (prominence) and hilbert
    (written to keep scipy.signal out of start-up) agree with scipy's."""
    from scipy import signal as sps

    from mcdea_sim.analysis import analytic_signal, prominent_peaks
    rng = np.random.default_rng(3)
    for trial in range(200):
        n = int(rng.integers(3, 400))
        x = rng.normal(size=n).cumsum()
        if trial % 3 == 0:
            x = np.round(x)                       # plateaus
        for fraction in (0.0, 0.05, 0.3):
            threshold = fraction * (np.ptp(x) or 1.0)
            want, _ = sps.find_peaks(x, prominence=threshold)
            np.testing.assert_array_equal(prominent_peaks(x, threshold), want)
        np.testing.assert_allclose(analytic_signal(x), sps.hilbert(x), rtol=1e-12, atol=1e-12)
