name: published_g1.35/paper_case_c
description: >-
  Paper case (c) with the values shipped before the joint calibration
  (g = 1.35 mm from the sweep peaks alone; m = 1.35 g and eta = 550 Pa s as
  published). Paper case (c): both membranes at 1.74 kV DC + 1.74 kV AC at the same
  frequency, membrane II shifted by theta (here pi/2); tune theta from 0 to
  2 pi with --set drive.II.phase=...
device: {gap: 1.35e-3, mass: 1.35e-3}   # before the joint calibration (docs/calibration.md)
effects: {gent: {}, viscosity: {eta: 550.0}, maxwell: {}, magnets: {}}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 1.5707963267948966}
initial: drive_equilibrium
run: {duration: 5.0, sample_rate: 2000.0}
