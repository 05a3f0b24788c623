# Every number the paper publishes about its model's response, with how we
# measure it. `mcdea-sim calibrate paper` measures them all at the scenes'
# values; `mcdea-sim calibrate paper --fit` fits the parameters below to them.
# Tolerances are the goals of the calibration; a residual is (ours - published)
# / tolerance. docs/calibration.md has the table and what the fit found.
name: paper
description: >-
  The published model results of the MCDEA: case (a) sweep peaks and
  bifurcations, case (b) thresholds in the AC/DC ratio, case (c) period
  doublings at theta = 0 and the onset of the subharmonic from rest (Fig. 15).
reference: >-
  C.-J. Cao, T. L. Hill, A. T. Conn, B. Li, X. Gao, "Nonlinear Dynamics of a
  Magnetically Coupled Dielectric Elastomer Actuator", Phys. Rev. Applied 12,
  044033 (2019)

parameters:
  device.gap:
    low: 0.8e-3
    high: 2.5e-3
    why: >-
      Not published. The frames are 2 mm apart and the magnets 0.5 mm thick:
      1.0 mm between the magnets' facing faces when they sit on the inner
      faces of flat membranes, 1.5-2.5 mm between their centres depending on
      the side they are bonded to; 0.8 mm leaves room for the force law's fit,
      whose distance the paper does not define.
  device.mass:
    low: 0.6e-3
    high: 1.6e-3
    why: >-
      "Two disk magnets ... weight 1.35 g": one NdFeB disk of 7.5 mm radius and
      0.5 mm weighs about 0.66 g, so 0.675 g per side if 1.35 g is the pair,
      1.35 g if it is one side's assembly; up to 1.6 g with glue, electrode and
      the membrane's moving share. Both readings lie inside the bounds.
  effects.viscosity.eta:
    low: 100.0
    high: 1500.0
    why: >-
      Fitted by the paper (550 Pa s) on another sample (free oscillation of a
      4-mm disk on a 50-um membrane); Kelvin-Voigt viscosities of silicone
      membranes are of the order of 10^2-10^3 Pa s.
  effects.magnets.k:
    low: 2.25e-3
    high: 2.75e-3
    fit: false
    why: >-
      A power-law fit of the measured magnet force (0.0025 N m^0.93); the
      paper gives no uncertainty: +-10 %.
  effects.magnets.z:
    low: 0.84
    high: 1.02
    fit: false
    why: The exponent of the same fit (0.93); +-10 %.

starts:
  - {device.gap: 1.35e-3, device.mass: 1.35e-3, effects.viscosity.eta: 550.0}
  - {device.gap: 1.0e-3, device.mass: 1.40e-3, effects.viscosity.eta: 450.0}
  - {device.gap: 1.0e-3, device.mass: 1.42e-3, effects.viscosity.eta: 380.0}
  - {device.gap: 2.0e-3, device.mass: 1.30e-3, effects.viscosity.eta: 420.0}

targets:
  # ---- case (a): phi_I = 1.74 kV + 1.74 kV cos(Omega t), phi_II = 0
  - name: peak_1
    kind: sweep_peak
    source: "case (a), 0-120 Hz forward sweep at 1 Hz/s, model (measured 32.5 Hz)"
    value: 31.0
    tolerance: 2%
    measured: 32.5
    scene: paper_case_a
    measure: {start: 0, end: 120, rate: 1, harmonic: super, mode: in-phase}
  - name: peak_2
    kind: sweep_peak
    source: "case (a), 0-120 Hz forward sweep at 1 Hz/s, model (measured 43.5 Hz)"
    value: 41.8
    tolerance: 2%
    measured: 43.5
    scene: paper_case_a
    measure: {start: 0, end: 120, rate: 1, harmonic: super, mode: antiphase}
  - name: peak_3
    kind: sweep_peak
    source: "case (a), 0-120 Hz forward sweep at 1 Hz/s, model (measured 63.3 Hz)"
    value: 62.3
    tolerance: 2%
    measured: 63.3
    scene: paper_case_a
    measure: {start: 0, end: 120, rate: 1, harmonic: primary, mode: in-phase}
  - name: peak_4
    kind: sweep_peak
    source: "case (a), 0-120 Hz forward sweep at 1 Hz/s, model (measured 87.8 Hz)"
    value: 87.0
    tolerance: 2%
    measured: 87.8
    scene: paper_case_a
    measure: {start: 0, end: 120, rate: 1, harmonic: primary, mode: antiphase}
  - name: fold_A
    kind: fold
    source: "case (a), Figs 7-8: peak 4 at 87.1 Hz, bent right; a forward sweep jumps down at fold A"
    value: 87.1
    tolerance: 1.0
    scene: paper_case_a
    measure: {param: drive.freq, start: 75, end: 105, pick: highest, max_step: 0.02}
  - name: peak_5_a
    kind: period_doubled_branch
    source: "case (a), Figs 7-8: peak 5, a stable period-two orbit (two Poincare points) at 124 Hz"
    value: 124.0
    tolerance: 1.0
    scene: paper_case_a
    measure: {param: drive.freq, start: 110, end: 135, max_step: 0.01}

  # ---- case (b): AC/DC ratio from 0 to 1 at the mean-square voltage of case (a)
  - name: fold_cusp_b
    kind: threshold
    source: "case (b), Figs 9-11: peak 4 has no fold below an AC/DC ratio of about 0.3, two above"
    value: 0.3
    tolerance: 0.1
    scene: paper_case_b
    set: {drive.I.ratio: 1.0}
    measure: {bifurcation: fold, param: drive.freq, start: 78, end: 105, pick: highest,
              param2: drive.I.ratio, to2: 0.0, extreme: min, max_step: 0.02}
  - name: period_doubling_b
    kind: threshold
    source: "case (b), Figs 9-11: the subharmonic peak 5 (period doubling) appears above a ratio of about 0.8"
    value: 0.8
    tolerance: 0.1
    scene: paper_case_b
    set: {drive.I.ratio: 1.0}
    measure: {bifurcation: period_doubling, param: drive.freq, start: 110, end: 135,
              pick: lowest, param2: drive.I.ratio, to2: 0.0, extreme: min, max_step: 0.01}

  # ---- case (c): both membranes driven as in (a), relative phase theta = 0
  - name: period_doubling_c5
    kind: period_doubling
    source: "case (c), Figs 12-14: model period doubling at theta = 0, root of peak 5 (measured 120.6 Hz, 0.02 Hz/s)"
    value: 120.5
    tolerance: 1.5
    measured: 120.6
    scene: paper_case_c
    set: {drive.II.phase: 0.0}
    measure: {param: drive.freq, start: 110, end: 180, pick: lowest, window_high: 140,
              max_step: 0.005}
  - name: period_doubling_c6
    kind: period_doubling
    source: "case (c), Figs 12-14: model period doubling at theta = 0, root of peak 6 (measured 164.8 Hz, 0.02 Hz/s)"
    value: 165.0
    tolerance: 3.0
    measured: 164.8
    scene: paper_case_c
    set: {drive.II.phase: 0.0}
    measure: {param: drive.freq, start: 110, end: 180, pick: lowest, window_low: 140,
              max_step: 0.005}
  - name: onset_fig15
    kind: onset_time
    source: "Fig. 15: 124 Hz, theta = 0, from t = 0: the drive frequency until about 8 s, then half of it, settled by about 11 s"
    value: 8.0
    tolerance: 2.0
    weight: 0.0
    scene: paper_case_c
    set: {drive.II.phase: 0.0, drive.freq: 124.0}
    measure: {duration: 30, coordinate: in_phase, window_periods: 16, level: 0.5}
    note: >-
      Measured, not fitted (weight 0). No seed: at theta = 0 the drive and the
      device are symmetric, so the in-phase subharmonic grows only from the
      round-off of the start state (about 1e-19 m, or none at all when the
      rest state comes out exactly symmetric); the onset moves by
      ln(10) / growth rate for every factor 10 of that seed. The measurement
      reports the growth rate from the orbit's Floquet multiplier and the seed
      that would set in at 8 s.
