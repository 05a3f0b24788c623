name: paper_case_c
description: >-
  Paper case (c): both membranes at 1.74 kV DC + 1.74 kV AC at the same
  frequency, membrane II shifted by theta (here pi/2); tune theta from 0 to
  2 pi with --set drive.II.phase=...
# g, m and eta calibrated as in paper_case_a (docs/calibration.md)
device: {gap: 1.11e-3, mass: 1.41e-3}
effects: {gent: {}, viscosity: {eta: 420.0}, maxwell: {}, magnets: {}}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 1.5707963267948966}
initial: drive_equilibrium
run: {duration: 5.0, sample_rate: 2000.0}
