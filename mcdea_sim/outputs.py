"""Output files of the command line: where they may go, and the sample files.

Shared by ``mcdea-sim`` (:mod:`mcdea_sim.cli`), its recording subcommands
(:mod:`mcdea_sim.recording.subcommands`) and the device node's
``record_path`` check.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .model import SAMPLE_COLUMNS
from .params import ConfigError

#: the suffixes --out accepts
SAMPLE_SUFFIXES = (".csv", ".npz")


def write_samples(path: Path, samples) -> None:
    """CSV (header line) or NPZ (one array per column) of the sample rows."""
    if path.suffix == ".npz":
        np.savez(path, **{name: samples.data[:, i] for i, name in enumerate(SAMPLE_COLUMNS)},
                 valid=samples.valid)
    elif path.suffix == ".csv":
        np.savetxt(path, samples.data, delimiter=",", header=",".join(SAMPLE_COLUMNS),
                   comments="", fmt="%.17g")
    else:
        raise ConfigError(f"--out {path}: allowed suffixes are .csv, .npz")


def check_output_path(option: str, path: str | Path, suffixes: tuple[str, ...] = ()) -> Path:
    """An output path checked before any work starts: the suffix, an existing
    writable directory to put it in, and not a directory itself."""
    out = Path(path)
    if suffixes and out.suffix not in suffixes:
        raise ConfigError(f"{option} {path}: allowed suffixes are {', '.join(suffixes)}")
    if out.is_dir():
        raise ConfigError(f"{option} {path}: is a directory; give a file name")
    parent = out.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: directory {parent} is not writable")
    return out
