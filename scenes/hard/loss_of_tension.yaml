name: hard/loss_of_tension
description: >-
  Maxwell stress larger than the elastic stress: a 10 kV step on membrane I
  (137 V/um would balance the elastic stress at rest) makes the total stress
  compressive. A membrane cannot carry compression: with tension_only it goes
  slack (no force on its magnet), the repulsion throws the magnet out until
  the stretch makes it taut again (events slack / taut). Breakdown is not
  enabled, so this is the membrane's mechanics alone.
device: {}
effects:
  gent: {}
  viscosity: {}
  maxwell: {}
  magnets: {}
  tension_only: {}
drive:
  I: {kind: step, before: 0.0, after: 10000.0, time: 0.05}
  II: {kind: constant, value: 0.0}
integrator: {method: dopri5}     # the stress has a kink at zero: adaptive steps
initial: rest
run: {duration: 0.3, sample_rate: 10000.0}
