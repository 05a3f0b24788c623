name: minimal
description: >-
  Minimal: only membrane elasticity and magnet repulsion (no voltage, no
  damping): a conservative oscillator, released from a displaced state.
device: {}
effects: {gent: {}, magnets: {}}
integrator: {method: dop853, rtol: 1.0e-9, atol: 1.0e-11, max_step: 2.0e-3}   # see README "Accuracy and cost"
initial: {d_I: 0.0022, d_II: -0.0019}
run: {duration: 1.0, sample_rate: 2000.0}
