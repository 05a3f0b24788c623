name: paper_case_a
description: >-
  Paper case (a): membrane I driven at 1.74 kV DC + 1.74 kV AC, membrane II
  grounded; 63 Hz is the primary in-phase resonance. Sweep it with
  `mcdea-sim sweep paper_case_a --from 0 --to 120 --rate 1`.
# g, m and eta calibrated on the paper's published results (docs/calibration.md;
# the values before: scenes/published_g1.35/)
device: {gap: 1.11e-3, mass: 1.41e-3}
effects:
  gent: {}            # mu 431.5 kPa, J 11.35
  viscosity: {eta: 420.0}   # published 550 Pa s, fitted on another sample
  maxwell: {}         # eps_r 2.8
  magnets: {}         # k 0.0025 N m^0.93, z 0.93
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
initial: drive_equilibrium
run: {duration: 5.0, sample_rate: 2000.0}
