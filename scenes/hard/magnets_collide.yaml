name: hard/magnets_collide
description: >-
  Last resort: the same knock, harder (4 m/s each) and without the contact
  effect, so nothing stops the magnets and their centre distance would reach
  zero. The integrator rejects every step that gets there, cannot complete one,
  and reports step_failed with the reason and the time; the state is held,
  the readings are invalid (NaN voltages, valid = false), then the device
  restarts from rest.
device: {}
effects:
  gent: {}
  viscosity: {}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: constant, value: 0.0}
  II: {kind: constant, value: 0.0}
integrator: {method: dopri5}
initial: {d_I: 1.85e-3, d_II: -1.85e-3, v_I: -4.0, v_II: 4.0}
run: {duration: 0.05, sample_rate: 20000.0}
