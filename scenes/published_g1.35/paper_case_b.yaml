name: published_g1.35/paper_case_b
description: >-
  Paper case (b) with the values shipped before the joint calibration
  (g = 1.35 mm from the sweep peaks alone; m = 1.35 g and eta = 550 Pa s as
  published). Paper case (b): membrane I at a fixed mean square voltage Ea = dc^2 + ac^2/2
  (that of case a, sqrt(Ea) = 2131 V) with AC/DC ratio 0.5; vary the ratio from
  0 to 1 with --set drive.I.ratio=...
device: {gap: 1.35e-3, mass: 1.35e-3}   # before the joint calibration (docs/calibration.md)
effects: {gent: {}, viscosity: {eta: 550.0}, maxwell: {}, magnets: {}}
drive:
  I: {kind: fixed_power, rms: 2131.1, ratio: 0.5, freq: 63.0}
  II: {kind: constant, value: 0.0}
initial: drive_equilibrium
run: {duration: 5.0, sample_rate: 2000.0}
