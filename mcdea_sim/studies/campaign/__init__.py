"""Parameter campaigns: a grid of scene overrides, one experiment per point,
results in an xarray Dataset stored in zarr, computed on Dask.

A :class:`Campaign` is a scene (with fixed overrides), grid axes (each a
dotted scene key and its values, as ``--set`` takes them; ``drive.freq``
moves every AC-driven membrane together) and an experiment:

``steady``
    a fixed drive, ``settle`` s of settling, then over ``window`` s per
    membrane the amplitude (half peak to peak), the dominant response
    frequency, the harmonic and mode (as ``sweep --json`` names them,
    :func:`mcdea_sim.analysis.classify`) and the period seen in the
    Poincare section (1, 2, ..., 0 for not periodic).
``sweep``
    a chirp per point and its peaks (:func:`mcdea_sim.studies.experiments.sweep`).

The grid is cut into blocks (one zarr chunk each); a block is one
:class:`~mcdea_sim.ensemble.Ensemble` call (lanes are bit for bit single
runs, so the result does not depend on how the grid is cut or where a
block runs). Blocks are computed in this process (``workers=0``), on a
LocalCluster of worker processes or on an existing Dask cluster; the client
writes each finished block into the store, data first and its ``done``
flags last (zarr writes each chunk file atomically), so a killed run loses
at most the blocks in flight and the same campaign run again computes only
the blocks not yet done. A block whose worker dies is run again by Dask on
another worker; every start is logged as a Dask event and the extra starts
are counted in the ``retries`` attribute.

The package: :mod:`~mcdea_sim.studies.campaign.spec` (what a campaign is and its
checks), :mod:`~mcdea_sim.studies.campaign.store` (the zarr store) and
:mod:`~mcdea_sim.studies.campaign.runner` (the blocks, here or on Dask); the
command line is :mod:`mcdea_sim.commands.campaign`.
"""

from __future__ import annotations

from .runner import RunReport, compute_block, connect, probe_scheduler, run
from .spec import (
    EXPERIMENTS,
    OPTION_ALIASES,
    Axis,
    Campaign,
    SteadyOptions,
    SweepOptions,
    axis_from_value,
    build,
    check_budget,
    check_installed,
    experiment_options,
    is_spec,
    load_spec,
    parse_grid,
    result_variables,
    samples_per_point,
)
from .store import Store, blocks, check_output, create_store, open_result, points_failed

__all__ = [
    "EXPERIMENTS",
    "OPTION_ALIASES",
    "Axis",
    "Campaign",
    "RunReport",
    "SteadyOptions",
    "Store",
    "SweepOptions",
    "axis_from_value",
    "blocks",
    "build",
    "check_budget",
    "check_installed",
    "check_output",
    "compute_block",
    "connect",
    "create_store",
    "experiment_options",
    "is_spec",
    "load_spec",
    "open_result",
    "parse_grid",
    "points_failed",
    "probe_scheduler",
    "result_variables",
    "run",
    "samples_per_point",
]
