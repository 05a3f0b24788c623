name: hard/period_doubling
description: >-
  Period doubling: case (a) driven at 126 Hz, about twice the in-phase mode
  (64 Hz), where the field modulates the stiffness (parametric excitation).
  With the published damping (550 Pa s) a subharmonic dies out; at 300 Pa s
  the start transient (released at the t=0 equilibrium into the AC drive)
  seeds it and it grows within 3 s to a 63-Hz in-phase oscillation of 1.5 mm
  amplitude: two points in the Poincare section (period two).
device: {}
effects:
  gent: {}
  viscosity: {eta: 300.0}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 126.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
integrator: {method: rk4, step: 1.0e-4}
initial: drive_equilibrium
run: {duration: 8.0, sample_rate: 4000.0}
