name: drift_gap
description: >-
  Paper case (a) with a magnet gap that drifts: the flat-state magnet
  distance grows linearly from 1.11 to 1.25 mm over 60 s (a ramp in steps of
  10 ms), which weakens the magnetic stiffness and moves the primary
  in-phase resonance near 62 Hz. Track it with
  `mcdea-sim control drift_gap --controller resonance --duration 60`.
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
  - {at: 0.0, ramp: {to: 60.0, set: {device.gap: 1.25e-3}, step: 0.01}}
run: {duration: 60.0, sample_rate: 2000.0}
