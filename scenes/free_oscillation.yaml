name: free_oscillation
description: >-
  Passive free oscillation: no voltage, magnet I released 0.3 mm above its rest
  position; decays through both modes.
device: {}
effects: {gent: {}, viscosity: {}, magnets: {}}
drive: {I: {kind: constant, value: 0.0}, II: {kind: constant, value: 0.0}}
initial: {d_I: 0.0022, d_II: -0.0019, v_I: 0.0, v_II: 0.0}
run: {duration: 2.0, sample_rate: 2000.0}
