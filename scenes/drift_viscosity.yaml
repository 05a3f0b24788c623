name: drift_viscosity
description: >-
  Paper case (a) with a membrane whose viscosity drifts: eta rises linearly
  from 420 to 600 Pa s over 60 s (a ramp in steps of 10 ms), which damps the
  primary in-phase resonance near 62 Hz and shifts it. Track it with
  `mcdea-sim control drift_viscosity --controller resonance --duration 60`.
# the device and drive of paper_case_a (g, m and eta calibrated, docs/calibration.md)
device: {gap: 1.11e-3, mass: 1.41e-3}
effects:
  gent: {}
  viscosity: {eta: 420.0}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
initial: drive_equilibrium
changes:
  - {at: 0.0, ramp: {to: 60.0, set: {effects.viscosity.eta: 600.0}, step: 0.01}}
run: {duration: 60.0, sample_rate: 2000.0}
