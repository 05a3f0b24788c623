name: hard/stiff_damping
description: >-
  Very stiff damping: viscosity 10^4 times the published one (5.5 MPa s). The
  device is overdamped; its fast eigenvalue (about -1e5 1/s) would make
  fixed-step RK4 at h = 0.1 ms unstable. No integrator block: the default
  integrator (adaptive dop853) must cope, and does, by its error control.
  With --set integrator.method=rk4 the stability guard splits the step into
  substeps (event step_reduced); with a step too large even for that
  (integrator.step=5e-3) it switches to rosenbrock23 (event stiff_switch).
device: {}
effects:
  gent: {}
  viscosity: {eta: 5.5e+6}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: cosine, dc: 1740.0, ac: 1740.0, freq: 63.0, phase: 0.0}
  II: {kind: constant, value: 0.0}
initial: rest
run: {duration: 0.5, sample_rate: 2000.0}
