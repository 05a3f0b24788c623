name: hard/one_hour
description: >-
  One hour of simulated time: case (a) at its 63 Hz primary resonance with the
  published damping, 3600 s. Energy balance: the work of the Maxwell stress
  equals the viscous dissipation plus the change of kinetic, elastic and
  magnetic energy (tests/test_hard_scenes.py checks it).
device: {}
effects:
  gent: {}
  viscosity: {}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
integrator: {method: rk4, step: 1.0e-4}
initial: drive_equilibrium
run: {duration: 3600.0, sample_rate: 100.0}
