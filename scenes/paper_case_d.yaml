name: paper_case_d
description: >-
  Paper case (d): both membranes driven at 1.74 kV DC + 1.74 kV AC at different
  frequencies (31 and 32 Hz, near the in-phase superharmonic): beats at 2 Hz in
  the response (the response is at twice the drive).
# g, m and eta calibrated as in paper_case_a (docs/calibration.md)
device: {gap: 1.11e-3, mass: 1.41e-3}
effects: {gent: {}, viscosity: {eta: 420.0}, maxwell: {}, magnets: {}}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 31.0}
  II: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 32.0}
initial: drive_equilibrium
run: {duration: 6.0, sample_rate: 2000.0}
