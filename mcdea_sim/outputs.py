"""Output files of the command line: where they may go, and the sample files.

Shared by the subcommands of ``mcdea-sim`` (:mod:`mcdea_sim.commands`) and
the device node's ``record_path`` check.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .codes import SAMPLE_COLUMNS
from .params import ConfigError

#: the suffixes --out accepts
SAMPLE_SUFFIXES = (".csv", ".npz")
#: estimated bytes an output takes, per sample (measured on paper_case_a runs,
#: with room: a CSV row of 7 numbers of up to 25 characters; an .npz row of
#: 7 float64 and a flag; a run's .rrd 215 B/sample plus spectra; a
#: recording's MCAP 51 B/sample compressed, twice that for noisy readings)
BYTES_PER_SAMPLE = {".csv": 175, ".npz": 60, ".rrd": 300, ".mcap": 100}
#: fixed part of an output's estimated size, bytes (headers, notes, spectra, a figure)
BYTES_FIXED = 2 << 20
#: outputs whose writer may not report a failed write (Rerun's file sink logs
#: some and goes on): a file system left full after writing one counts as a failure
UNREPORTED_WRITERS = (".rrd",)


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


def check_output_path(option: str, path: str | Path, suffixes: tuple[str, ...] = (),
                      exists: str = "replace") -> Path:
    """The one check of an output path, before any work starts: the suffix,
    not a directory, an existing directory that a file can really be
    created in (a probe file is made and removed: permissions, a read-only
    file system, ``/proc``). ``exists``: what an existing file is to the
    writer: ``"refuse"`` (it is not replaced: ``--force``), ``"replace"``
    or ``"append"`` (it must be writable itself)."""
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
    present = out.exists() or out.is_symlink()
    if present and exists == "refuse":
        raise ConfigError(f"{option} {path}: exists; add --force to replace it")
    if present and exists == "append" and not os.access(out, os.W_OK):
        raise ConfigError(f"{option} {path}: exists and is not writable")
    probe = parent / f".{out.name}.probe-{os.getpid()}"
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"{option} {path}: cannot create a file in {parent} "
                          f"({exc.strerror or type(exc).__name__})") from None
    return out


def free_bytes(directory: Path) -> int:
    """Bytes an unprivileged writer may still use on ``directory``'s file system."""
    st = os.statvfs(directory)
    return int(st.f_bavail * st.f_frsize)


#: the name of an output's temporary file: ``.NAME.partial-PID.SUFFIX`` (:attr:`Output.temporary`)
PARTIAL_NAME = re.compile(r"\.(?P<name>.+)\.partial-(?P<pid>[0-9]+)(?P<suffix>\.[^./]*)?")


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists (another user's counts as alive)."""
    if pid <= 0:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def sweep_partials(directory: Path, stream=None) -> list[Path]:
    """Remove the temporary files of outputs in ``directory`` whose writer
    is gone (killed before it could remove or rename them: a SIGKILLed
    ``run --record`` left a hidden 125 MB ``.partial``); each removed is
    named in a line on ``stream`` (stderr). The files of live processes,
    this one's included, are left alone. Returns what was removed."""
    stream = stream or sys.stderr
    removed = []
    try:
        entries = list(directory.iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = PARTIAL_NAME.fullmatch(entry.name)
        if match is None or _alive(int(match["pid"])) or not (entry.is_file() or entry.is_dir()):
            continue
        try:
            size = (sum(f.stat().st_size for f in entry.rglob("*") if f.is_file())
                    if entry.is_dir() else entry.stat().st_size)
        except OSError:
            size = 0
        remove(entry)
        if not entry.exists():
            from .checks import format_bytes
            removed.append(entry)
            print(f"mcdea-sim: removed {entry} ({format_bytes(size)}): the unfinished output of "
                  f"process {match['pid']}, which ended before it was complete", file=stream)
    return removed


class Output:
    """An output of a command, checked before the work starts and written
    whole or not at all.

    The check: :func:`check_output_path` (the suffix, an existing directory
    that a file can really be created in, no existing output unless
    ``force``) and room for ``size`` estimated bytes. :meth:`writing` gives a temporary path
    beside the output (same suffix) and renames it over the output when the
    writer is done; a writer that fails (disk full) leaves nothing behind
    and becomes one line (:class:`ConfigError`)."""

    def __init__(self, option: str, path: str | Path, suffixes: tuple[str, ...] = (),
                 force: bool = False, size: float = 0.0) -> None:
        self.option = option
        self.path = check_output_path(option, path, suffixes, "replace" if force else "refuse")
        sweep_partials(self.path.parent)        # before the free space is counted
        check_space(option, path, size)
        if self.path.suffix == ".rrd":
            quiet_rerun()     # its writer's errors are reported here, in one line

    @property
    def temporary(self) -> Path:
        """The file the writer writes (beside the output, same suffix)."""
        return self.path.with_name(f".{self.path.stem}.partial-{os.getpid()}{self.path.suffix}")

    def commit(self) -> None:
        """Rename the written temporary file over the output; a
        :class:`ConfigError` (and nothing left) when it is missing or the
        file system filled up while it was written."""
        tmp = self.temporary
        try:
            if not tmp.exists():
                raise ConfigError(f"{self.option} {self.path}: the writer wrote nothing")
            if self.path.suffix in UNREPORTED_WRITERS and full(tmp.parent):
                raise OSError(28, "No space left on device")
            os.replace(tmp, self.path)
        except OSError as exc:
            self.discard()
            raise self.failed(exc) from None

    def discard(self) -> None:
        remove(self.temporary)

    def failed(self, exc: BaseException) -> ConfigError:
        """The one-line error of a write that failed with ``exc``."""
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        if full(self.path.parent) and "No space" not in reason:
            reason += "; the file system is full"
        return ConfigError(f"{self.option} {self.path}: writing failed ({reason}); nothing written")

    @contextlib.contextmanager
    def writing(self, failures: tuple[type[BaseException], ...] = (OSError,)) -> Iterator[Path]:
        """``with output.writing() as tmp: write(tmp)``: renamed to the
        output when the block ends, removed when it fails. ``failures``:
        the exceptions that mean the write failed (one line; Rerun's file
        sink reports a full disk as a RuntimeError)."""
        try:
            yield self.temporary
        except failures as exc:
            self.discard()
            raise self.failed(exc) from None
        except BaseException:
            self.discard()
            raise
        self.commit()


def check_space(option: str, path: str | Path, size: float) -> None:
    """Refuse (one line) an output of about ``size`` bytes where the file
    system has less room (with :data:`BYTES_FIXED` to spare)."""
    parent = Path(path).parent
    try:
        free = free_bytes(parent)
    except OSError:
        return
    need = size + BYTES_FIXED if size > 0 else 0
    if need > free:
        from .checks import format_bytes
        raise ConfigError(f"{option} {path}: about {format_bytes(need)} to write and "
                          f"{format_bytes(free)} free on {parent}: free some space or write "
                          "elsewhere")


def full(directory: Path) -> bool:
    """Whether the file system of ``directory`` is full (a writer that does
    not report its errors, such as Rerun's file sink, may have been cut)."""
    try:
        return free_bytes(directory) == 0
    except OSError:
        return False


def remove(path: Path) -> None:
    """Remove a file or a directory tree we made (no error if it is gone)."""
    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def sample_output_size(suffix: str, samples: float) -> float:
    """Estimated bytes of an output of ``samples`` samples (:data:`BYTES_PER_SAMPLE`)."""
    return BYTES_PER_SAMPLE.get(suffix, 0) * samples


def quiet_rerun() -> None:
    """Keep Rerun's own log lines (its file writer's errors) off stderr, as
    :meth:`Output.writing` reports a failed write in one line; ``RUST_LOG``
    set by the user wins. Takes effect when ``rerun`` is first imported."""
    os.environ.setdefault("RUST_LOG", "off")


#: what makes a Rerun recording's write fail (a full disk is a RuntimeError from its sink)
RRD_FAILURES = (OSError, RuntimeError)
