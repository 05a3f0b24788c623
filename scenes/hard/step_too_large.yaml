name: hard/step_too_large
description: >-
  A fixed step far too large: case (a) with RK4 at h = 10 ms, where the 81 Hz
  antiphase mode puts h*omega at 5 (RK4 is unstable beyond 2.8) and the
  126 Hz force harmonic is sampled less than once per period. The stability
  guard splits each step into substeps (event step_reduced) that resolve the
  dynamics; the scene's time grid (multiples of 10 ms) is kept.
device: {}
effects:
  gent: {}
  viscosity: {}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
integrator: {method: rk4, step: 1.0e-2}
initial: drive_equilibrium
run: {duration: 1.0, sample_rate: 100.0}
