name: hard/breakdown
description: >-
  Field above breakdown: case (a) at 3 kV DC + 3 kV AC, 63 Hz. At the first
  peak the field in membrane I passes 90 V/um; the breakdown effect removes
  the field for good (a latched fault: the electrodes short) and the device
  rings down to its no-voltage rest state while the command goes on.
device: {}
effects:
  gent: {}
  viscosity: {}
  maxwell: {}
  magnets: {}
  breakdown: {field: 90.0e+6}
drive:
  I: {kind: cosine, dc: 3000.0, ac: 3000.0, freq: 63.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
integrator: {method: rk4, step: 1.0e-4}
initial: rest
run: {duration: 1.0, sample_rate: 2000.0}
