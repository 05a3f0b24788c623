name: minimal
description: >-
  Minimal: only membrane elasticity and magnet repulsion (no voltage, no
  damping): a conservative oscillator, released from a displaced state.
device: {}
effects: {gent: {}, magnets: {}}
initial: {d_I: 0.0022, d_II: -0.0019}
run: {duration: 1.0, sample_rate: 2000.0}
