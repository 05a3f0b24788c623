"""Compiled modules of generated source, cached in memory and on disk.

The model's right-hand side and the stepping loops are generated as
Python source and compiled with numba. Each generated module is written to
a file named by the hash of its text (plus the source of the modules it
imports from and the numba and Python versions) in a cache directory, so
numba's on-disk cache (``cache=True``) works: a second process that builds
the same code loads the machine code instead of compiling it. Because no
parameter value is written into generated code (see ``model``), one
module serves every value of the same set of effects.

Safety: the directory is ``$MCDEA_SIM_KERNEL_CACHE``, else
``~/.cache/mcdea_sim/kernels``; it is used only if it belongs to this user
and no one else can write to it (numba's cache holds pickles). A module
file is imported only if its text is exactly what would be generated; any
other file of that name is replaced. Where no such directory can be had,
or the source refers to something that cannot be imported by name, the
module is compiled in memory without the disk cache.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import stat
import sys
import threading
import types
from pathlib import Path

#: environment variable naming the directory of generated kernel modules
CACHE_ENV = "MCDEA_SIM_KERNEL_CACHE"
#: generated modules compiled in this process (memory cache), by key
_BUILT: dict[str, types.ModuleType] = {}
_LOCK = threading.Lock()
#: modules compiled (not loaded from the memory cache) in this process, by label
compile_counts: dict[str, int] = {}


class KernelBuildError(RuntimeError):
    """The generated kernel module could not be built."""


def literal_source(name: str, value) -> str | None:
    """One line of module source that defines ``name`` as ``value``, or None
    when the value cannot be written as source (then no disk cache)."""
    if isinstance(value, types.ModuleType):
        return f"import {value.__name__} as {name}" if value.__name__ != name else f"import {name}"
    if isinstance(value, (bool, int)):
        return f"{name} = {int(value)!r}"
    if isinstance(value, float):
        return f"{name} = {value!r}"
    func = getattr(value, "py_func", None)
    module_name = getattr(func, "__module__", None) if func is not None else None
    qualname = getattr(func, "__qualname__", "")
    module = sys.modules.get(module_name or "")
    if module is not None and "." not in qualname and getattr(module, qualname, None) is value:
        return f"from {module_name} import {qualname} as {name}"
    return None


def import_lines(namespace: dict) -> tuple[list[str], bool]:
    """Source lines defining the names of ``namespace``; False when one of
    them cannot be written as source."""
    lines, importable = [], True
    for name, value in sorted(namespace.items()):
        line = literal_source(name, value)
        if line is None:
            importable = False
        else:
            lines.append(line)
    return lines, importable


def jit_header(cache: bool, inline_rhs: bool) -> list[str]:
    """The decorators generated modules compile their functions with.

    The right-hand side, the methods' steps and the stepping loops create no
    arrays (views of the caller's only), so they are compiled without
    numba's reference counting (``_nrt=False``): its atomic increments and
    decrements on every view were an eighth of a step's time, and each is a
    full memory barrier. The loops release the GIL (``nogil``): an ensemble
    runs its lanes on several Python threads (``integrators.lanes``; numba's
    ``prange`` compiled the loop again with reference counting, at half the
    speed)."""
    return [f"CACHE = {bool(cache)!r}",
            'jit_rhs = njit(cache=CACHE, error_model="numpy", _nrt=False'
            + (', inline="always")' if inline_rhs else ")"),
            "jit_loop = njit(cache=CACHE, _nrt=False, nogil=True)",
            # the pieces of a lanes loop's iteration, one call site each
            'jit_lane = njit(cache=CACHE, _nrt=False, inline="always")',

            'jit_kernel = njit(cache=CACHE, error_model="numpy", _nrt=False)', ""]


def dependency_digest(text: str) -> str:
    """Hash of the source files of the modules the generated text imports
    from, and of the numba and Python versions: machine code cached on disk
    embeds those functions, and numba's cache does not track callees.
    (A callee's own calls into yet other modules are not tracked.)"""
    import numba  # here: a module loaded from the cache needs numba anyway

    digest = hashlib.sha256()
    digest.update(numba.__version__.encode())
    digest.update(sys.version.encode())
    for line in text.splitlines():
        if line.startswith("from ") and " import " in line and not line.startswith("from numba"):
            module = sys.modules.get(line.split()[1])
            path = getattr(module, "__file__", None)
            if path:
                digest.update(path.encode())
                digest.update(Path(path).read_bytes())
    return digest.hexdigest()


def _private(path: Path) -> bool:
    """Owned by this user and writable by no one else."""
    info = path.stat()
    return (info.st_uid == os.getuid() and not info.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
            and os.access(path, os.W_OK))


#: the directory found for each value of the environment variable (checked once)
_CACHE_DIRS: dict[str | None, Path | None] = {}


def cache_dir() -> Path | None:
    """This user's private directory for generated modules, or None."""
    env = os.environ.get(CACHE_ENV)
    if env in _CACHE_DIRS and (_CACHE_DIRS[env] is None or _CACHE_DIRS[env].is_dir()):
        return _CACHE_DIRS[env]
    candidates = [Path(env)] if env else [Path.home() / ".cache" / "mcdea_sim" / "kernels"]
    found = None
    for path in candidates:
        try:
            path.mkdir(mode=0o700, parents=True, exist_ok=True)
            if _private(path):
                found = path
                break
        except OSError:
            continue
    _CACHE_DIRS[env] = found
    return found


#: modules by the caller's own key (its generated source and choices), so a
#: second simulator of the same code skips generating and hashing the text
_BY_CALLER_KEY: dict[tuple, types.ModuleType] = {}


def build(text_for, label: str, namespace: dict, use_disk_cache: bool = True,
          memo_key: tuple | None = None) -> types.ModuleType:
    """The compiled module of generated source (memoised, disk cached).

    ``text_for(cache)`` returns the module's source with numba's ``cache``
    flag set as given; ``namespace`` holds the names that source uses when
    they cannot all be imported (then it is compiled in memory).
    ``memo_key``: a key that determines the text (with the namespace's
    objects), for a lookup that does not generate it again.
    """
    if memo_key is not None:
        full_key = (label, use_disk_cache, memo_key,
                    tuple(sorted((k, id(v)) for k, v in namespace.items())))
        module = _BY_CALLER_KEY.get(full_key)
        if module is not None:
            return module
        module = build(text_for, label, namespace, use_disk_cache)
        _BY_CALLER_KEY[full_key] = module
        return module
    directory = cache_dir() if use_disk_cache else None
    head, importable = import_lines(namespace)
    use_disk = directory is not None and importable
    text = "\n".join(head) + "\n" + text_for(use_disk)
    key = hashlib.sha256((text + dependency_digest(text)).encode()).hexdigest()[:24]
    with _LOCK:
        if key in _BUILT:
            return _BUILT[key]
        compile_counts[label] = compile_counts.get(label, 0) + 1
        module = _import_file(directory / f"mcdea_kernel_{key}.py", text, key) if use_disk else None
        if module is None:
            text = "\n".join(head) + "\n" + text_for(False)
            module = types.ModuleType(f"mcdea_kernel_{key}")
            module.__dict__.update(namespace)
            code = compile(text, f"<mcdea {label} {key}>", "exec")
            exec(code, module.__dict__)  # noqa: S102 -- our own generated source
        module.MCDEA_KEY = key
        _BUILT[key] = module
        return module


def _result_path(module_key: str, kind: str, inputs: bytes) -> Path | None:
    directory = cache_dir()
    if directory is None:
        return None
    digest = hashlib.sha256(module_key.encode() + kind.encode() + inputs).hexdigest()[:32]
    return directory / "results" / f"{kind}_{digest}.npy"


#: results loaded or stored in this process (a campaign asks for the same
#: equilibrium at every point of a drive axis), by (module key, kind, inputs)
_RESULTS: dict[tuple[str, str, bytes], object] = {}
#: most results kept in memory
RESULTS_KEPT = 4096


def load_result(module_key: str, kind: str, inputs: bytes):
    """A result computed earlier by the compiled module ``module_key`` from
    exactly ``inputs`` (an equilibrium, say), or None (a copy: the caller may
    change it)."""
    memo = _RESULTS.get((module_key, kind, inputs))
    if memo is not None:
        return memo.copy()
    path = _result_path(module_key, kind, inputs)
    if path is None or not path.exists():
        return None
    try:
        import numpy as np
        value = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    _remember(module_key, kind, inputs, value)
    return value.copy()


def _remember(module_key: str, kind: str, inputs: bytes, value) -> None:
    if len(_RESULTS) >= RESULTS_KEPT:
        _RESULTS.pop(next(iter(_RESULTS)))
    _RESULTS[(module_key, kind, inputs)] = value.copy()


def store_result(module_key: str, kind: str, inputs: bytes, value) -> None:
    """Keep ``value`` (a numpy array) for :func:`load_result`; best effort."""
    _remember(module_key, kind, inputs, value)
    path = _result_path(module_key, kind, inputs)
    if path is None:
        return
    try:
        import numpy as np
        path.parent.mkdir(mode=0o700, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp.npy")
        np.save(tmp, value, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        pass


def _import_file(path: Path, text: str, key: str) -> types.ModuleType | None:
    try:
        try:
            current = path.read_text()
        except (OSError, UnicodeDecodeError):
            current = None
        if current != text:
            tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)    # atomic: concurrent builders write the same text
        name = f"mcdea_kernel_{key}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        # registered before it runs: numba's cache re-imports it by name
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module
    except OSError:
        return None


__all__ = ["CACHE_ENV", "KernelBuildError", "build", "cache_dir", "compile_counts", "jit_header",
           "load_result", "store_result"]
