name: hard/gent_locking
description: >-
  Gent locking approached: a thin membrane (20 um) at a high prestretch (2.5)
  is already at 84 % of its locking invariant when flat; a 4 kV step on both
  membranes lets the magnets fling them out to within 2 % of the locking
  stretch, where the Gent stress is some 50 times the neo-Hookean one. Steps
  that would cross the locking stretch are rejected (guard gent_lock);
  near_lock events report each approach within 5 %. (The field here is far
  above any real breakdown strength: breakdown is deliberately not enabled.)
device: {thickness: 20.0e-6, prestretch: 2.5}
effects:
  gent: {lock_warning: 0.05}
  viscosity: {}
  maxwell: {}
  magnets: {}
drive:
  I: {kind: step, before: 0.0, after: 4000.0, time: 0.01}
  II: {kind: step, before: 0.0, after: 4000.0, time: 0.01}
integrator: {method: dopri5}
initial: rest
run: {duration: 0.1, sample_rate: 20000.0}
