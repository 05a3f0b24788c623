"""Drive signals: the compiled evaluation used in the right-hand side agrees
with each signal's closed form, and a chirp's frequency is its phase rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcdea_sim import signals as sg

PIECEWISE_TIMES = (0.0, 0.5, 1.0, 2.0)
PIECEWISE_VALUES = (0.0, 1000.0, -200.0, 50.0)
CASES = [
    sg.Constant(value=1234.5),
    sg.Cosine(dc=1740, ac=1740, freq=63, phase=0.3),
    sg.FixedPower(rms=2131.1, ratio=0.4, freq=50),
    sg.Chirp(dc=1000, ac=500, f_start=10, f_end=90, duration=2.0, start=0.5, phase=0.1),
    sg.Chirp(dc=0, ac=1, f_start=120, f_end=0, duration=3.0),
    sg.Step(before=100, after=2000, time=0.7),
    sg.Ramp(start_v=0, end_v=3000, t_start=0.2, t_end=1.2),
    sg.Piecewise(times=PIECEWISE_TIMES, values=PIECEWISE_VALUES),
    sg.Piecewise(times=PIECEWISE_TIMES, values=PIECEWISE_VALUES, hold=True),
]


def closed_form(signal, t):
    if isinstance(signal, sg.Constant):
        return np.full_like(t, signal.value)
    if isinstance(signal, sg.Cosine):
        return signal.dc + signal.ac * np.cos(2 * np.pi * signal.freq * t + signal.phase)
    if isinstance(signal, sg.FixedPower):
        dc = signal.rms / math.sqrt(1 + signal.ratio**2 / 2)
        return dc + signal.ratio * dc * np.cos(2 * np.pi * signal.freq * t + signal.phase)
    if isinstance(signal, sg.Chirp):
        f = signal.frequency(t)
        phase = np.zeros_like(t)
        # integrate the instantaneous frequency numerically (independent of the closed form)
        fine = np.linspace(0, t.max(), 400001)
        ff = signal.frequency(fine)
        ff = np.where(fine < signal.start, signal.f_start, ff)
        cum = np.concatenate([[0], np.cumsum(0.5 * (ff[1:] + ff[:-1]) * np.diff(fine))])
        phase = 2 * np.pi * (np.interp(t, fine, cum) - signal.f_start * signal.start)
        del f
        return signal.dc + signal.ac * np.cos(phase + signal.phase)
    if isinstance(signal, sg.Step):
        return np.where(t >= signal.time, signal.after, signal.before)
    if isinstance(signal, sg.Ramp):
        return np.clip(signal.start_v + (signal.end_v - signal.start_v) * (t - signal.t_start)
                       / (signal.t_end - signal.t_start), min(signal.start_v, signal.end_v),
                       max(signal.start_v, signal.end_v))
    if isinstance(signal, sg.Piecewise):
        # the samples of CASES written out by hand (t >= 0): linear, ramps of 2000, -2400
        # and 250 V/s between them, then the last value; held, each value from its time on
        assert signal.times == PIECEWISE_TIMES and signal.values == PIECEWISE_VALUES
        before = [t < 0.5, t < 1.0, t < 2.0]
        if signal.hold:
            return np.select(before, [np.full_like(t, 0.0), np.full_like(t, 1000.0),
                                      np.full_like(t, -200.0)], 50.0)
        return np.select(before, [2000.0 * t, 1000.0 - 2400.0 * (t - 0.5),
                                  -200.0 + 250.0 * (t - 1.0)], 50.0)
    raise AssertionError(signal)


@pytest.mark.parametrize("signal", CASES, ids=lambda s: s.kind)
def test_compiled_signal_matches_closed_form(signal):
    u = sg.make_input_array([signal, sg.Constant()])
    t = np.linspace(0.0, 2.5, 2001)
    compiled = np.array([sg.signal_value(x, u, 0) for x in t])
    expected = closed_form(signal, t)
    tol = 1e-6 * (abs(getattr(signal, "ac", 0)) + 1) if isinstance(signal, sg.Chirp) else 1e-9
    np.testing.assert_allclose(compiled, expected, atol=tol, rtol=1e-9)
    np.testing.assert_allclose(signal.at(t), compiled, atol=1e-9, rtol=1e-12)
    # the second membrane's block is untouched
    assert sg.signal_value(1.0, u, 1) == 0.0


def test_two_piecewise_signals_share_the_input_array():
    a = sg.Piecewise(times=(0.0, 1.0), values=(0.0, 10.0))
    b = sg.Piecewise(times=(0.0, 1.0, 2.0), values=(5.0, 5.0, -5.0))
    u = sg.make_input_array([a, b])
    assert sg.signal_value(0.5, u, 0) == pytest.approx(5.0)
    assert sg.signal_value(1.5, u, 1) == pytest.approx(0.0)


def test_bad_signal_fields_are_named():
    from mcdea_sim.params import ConfigError
    with pytest.raises(ConfigError, match="drive.I.times"):
        sg.signal_from_mapping({"kind": "piecewise", "times": [0, 0], "values": [1, 2]}, "drive.I")
    with pytest.raises(ConfigError, match="drive.II.ac"):
        sg.signal_from_mapping({"kind": "cosine", "ac": -3}, "drive.II")


def test_ac_frequency_is_the_one_frequency_of_a_periodic_drive():
    """What a campaign's steady state is measured over: the drive frequency of
    the periodic kinds with an AC part, nothing for the others."""
    expected = {"cosine": 63.0, "fixed_power": 50.0}
    for signal in CASES:
        assert signal.ac_frequency() == expected.get(signal.kind), signal
    assert sg.Cosine(dc=1000, ac=0, freq=63).ac_frequency() is None
    assert sg.FixedPower(rms=2000, ratio=0, freq=50).ac_frequency() is None
    assert sg.Cosine(dc=0, ac=100, freq=0).ac_frequency() is None
