name: hard/magnets_contact
description: >-
  Magnets driven into each other: the device is knocked so that both magnets
  move towards each other at 2.5 m/s (as a sharp tap on the frame would do).
  The repulsion alone cannot stop them; the contact effect makes them touch at
  a centre distance of 0.5 mm and bounce (events contact / separated).
device: {}
effects:
  gent: {}
  viscosity: {}
  maxwell: {}
  magnets: {}
  contact: {contact_distance: 0.5e-3}   # the magnet thickness (not published)
drive:
  I: {kind: constant, value: 0.0}
  II: {kind: constant, value: 0.0}
integrator: {method: dopri5}           # a contact lasts ~0.1 ms: adaptive steps
initial: {d_I: 1.85e-3, d_II: -1.85e-3, v_I: -2.5, v_II: 2.5}
run: {duration: 0.2, sample_rate: 20000.0}
