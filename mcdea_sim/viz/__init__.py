"""Visualisation of MCDEA runs: Rerun recordings (:mod:`.rerun_log`, offline
and live; sweeps :mod:`.sweep_log`) and static matplotlib figures (:mod:`.figures`).

Pure Python, no ROS. Rerun and matplotlib are imported by the submodules
only, so ``import mcdea_sim.viz`` costs nothing.
"""
