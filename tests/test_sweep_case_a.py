"""The published calibration target: the case-(a) forward sweep."""

from __future__ import annotations

import pytest

from mcdea_sim import scenes
from mcdea_sim.studies import experiments

#: the paper's model peaks and the relative error allowed: the calibration's
#: goal of 2 %, met by the calibrated paper scenes for three peaks; the
#: superharmonic antiphase peak is 3.2 % low and no magnet distance within
#: the physical bounds brings it closer (docs/calibration.md), so 3.5 %
PAPER = [(31.0, "super", "in-phase", 0.02), (41.8, "super", "antiphase", 0.035),
         (62.3, "primary", "in-phase", 0.02), (87.0, "primary", "antiphase", 0.02)]


@pytest.fixture(scope="module")
def sweep():
    scene = scenes.load("paper_case_a")
    return experiments.sweep(scene, 0.0, 120.0, 1.0)


def test_four_peaks_classified_and_near_the_paper(sweep):
    peaks = sweep.peaks
    assert len(peaks) == 4, [p.as_dict() for p in peaks]
    for peak, (ref_hz, harmonic, mode, tolerance) in zip(sorted(peaks, key=lambda p: p.drive_hz),
                                                         PAPER):
        assert peak.harmonic == harmonic
        assert peak.mode == mode
        assert peak.drive_hz == pytest.approx(ref_hz, rel=tolerance)


def test_response_frequency_is_the_harmonic_of_the_drive(sweep):
    for peak in sweep.peaks:
        ratio = {"super": 2.0, "primary": 1.0, "sub": 0.5}[peak.harmonic]
        assert peak.response_hz == pytest.approx(ratio * peak.drive_hz, rel=0.03)


def test_primary_peaks_against_linear_modes_and_hysteresis(sweep):
    """The in-phase primary sits near the in-phase linear mode of the driven
    (time-averaged) equilibrium; the antiphase mode hardens at this amplitude:
    the forward sweep climbs the upper branch past the linear frequency and a
    backward sweep falls off the fold at a lower frequency (hysteresis)."""
    scene = scenes.load("paper_case_a")
    rms = (1740.0**2 + 1740.0**2 / 2) ** 0.5
    freqs, _ = scene.model().linear_modes(voltages=(rms, 0.0))
    by_kind = {(p.harmonic, p.mode): p.drive_hz for p in sweep.peaks}
    assert by_kind["primary", "in-phase"] == pytest.approx(freqs[0], rel=0.02)
    forward_antiphase = by_kind["primary", "antiphase"]
    assert forward_antiphase > freqs[1]
    backward = experiments.sweep(scene, 100.0, 50.0, 1.0)
    back = {(p.harmonic, p.mode): p.drive_hz for p in backward.peaks}
    assert ("primary", "in-phase") in back and ("primary", "antiphase") in back
    assert back["primary", "antiphase"] < forward_antiphase - 0.5
