"""Studies built on the core: what the paper's results are made of.

Sweeps (:mod:`.experiments`), periodic orbits and their bifurcations
(:mod:`.orbits`), parameter campaigns on Dask (:mod:`.campaign`), fits of a
device to a recording (:mod:`.fit`), the calibration against published
targets (:mod:`.targets`, :mod:`.calibrate`) and the digital twin
(:mod:`.twin`, :mod:`.twin_offline`). Each uses the core (scenes,
simulators, ensembles) and nothing above it: the command line, the views
and the ROS nodes use the studies.
"""
