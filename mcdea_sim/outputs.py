"""Output files of the command line: where they may go, and the sample files.

Shared by ``mcdea-sim`` (:mod:`mcdea_sim.cli`), its recording subcommands
(:mod:`mcdea_sim.recording.subcommands`) and the device node's
``record_path`` check.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterator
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


@contextlib.contextmanager
def replacing(path: str | Path, *, force: bool = False, option: str = "output") -> Iterator[Path]:
    """Write ``path`` whole or not at all: the body writes the temporary path
    it is given (beside ``path``, same suffix, hidden: ``.NAME.partial-XXXX.SUFFIX``),
    which is renamed to ``path`` when the body ends and removed if it raises,
    so ``path`` is never a partial file. An existing ``path`` is refused
    (:class:`ConfigError` naming ``option`` and ``--force``) unless ``force``.
    A directory written at the temporary path is moved into place too (an
    existing one is replaced only if ``force``)."""
    out = Path(path)
    if out.exists() and not force:
        raise ConfigError(f"{option} {out}: exists; give --force to replace it")
    partial = out.with_name(f".{out.stem}.partial-{uuid.uuid4().hex[:8]}{out.suffix}")
    try:
        yield partial
        if partial.is_dir() and out.is_dir():
            shutil.rmtree(out)
        os.replace(partial, out)
    except BaseException:
        if partial.is_dir():
            shutil.rmtree(partial, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                partial.unlink()
        raise
