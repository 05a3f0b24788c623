name: published_g1.35/paper_case_d
description: >-
  Paper case (d) with the values shipped before the joint calibration
  (g = 1.35 mm from the sweep peaks alone; m = 1.35 g and eta = 550 Pa s as
  published). Paper case (d): both membranes driven at 1.74 kV DC + 1.74 kV AC at different
  frequencies (31 and 32 Hz, near the in-phase superharmonic): beats at 2 Hz in
  the response (the response is at twice the drive).
device: {gap: 1.35e-3, mass: 1.35e-3}   # before the joint calibration (docs/calibration.md)
effects: {gent: {}, viscosity: {eta: 550.0}, maxwell: {}, magnets: {}}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 31.0}
  II: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 32.0}
initial: drive_equilibrium
run: {duration: 6.0, sample_rate: 2000.0}
