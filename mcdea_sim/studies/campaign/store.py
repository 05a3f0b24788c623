"""The zarr store of a campaign: made empty (metadata only), checked before a
resume (the same campaign, by fingerprint), written block by block by the
client (data first, the ``done`` flags last), read back as a Dataset.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ...params import ConfigError
from .spec import Campaign, extra_sizes, result_variables

#: attribute that marks a store as a campaign's and holds its fingerprint
MARK = "mcdea_campaign"
#: bytes of the store per point (its variables, compressed), and its metadata
STORE_BYTES_PER_POINT = 200
STORE_BYTES_FIXED = 1 << 20


def _versions() -> dict:
    from importlib import metadata
    out = {"python": platform.python_version()}
    for dist in ("mcdea_ros", "numpy", "numba", "scipy", "dask", "distributed", "xarray", "zarr"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def check_output(campaign: Campaign, out: str | Path) -> bool:
    """Whether ``out`` already holds this campaign (True: resume); raises
    :class:`ConfigError` when it holds something else."""
    out = Path(out)
    if out.suffix != ".zarr":
        raise ConfigError(f"--out {out}: the result is a zarr store: the name must end in .zarr")
    if not out.exists():
        from ...outputs import Output
        # a new store: its directory must exist (none is made) and take it
        Output("--out", out, (".zarr",), False,
               campaign.size * STORE_BYTES_PER_POINT + STORE_BYTES_FIXED)
        return False
    import zarr
    try:
        attrs = dict(zarr.open_group(str(out), mode="r").attrs)
    except Exception as exc:  # noqa: BLE001 - any unreadable store is refused the same way
        raise ConfigError(f"--out {out}: exists and is not a zarr store ({type(exc).__name__}); "
                          "choose another --out") from None
    if attrs.get(MARK) is None:
        raise ConfigError(f"--out {out}: exists and was not made by mcdea-sim campaign; choose another --out")
    if attrs[MARK] != campaign.fingerprint():
        stored = json.loads(attrs.get("campaign", "{}"))
        mine = json.loads(json.dumps(campaign.identity(), sort_keys=True, default=repr))
        differs = [k for k in mine if stored.get(k) != mine[k]] or ["fingerprint"]
        verb = "differs" if len(differs) == 1 else "differ"
        raise ConfigError(f"--out {out}: holds a different campaign (its {', '.join(differs)} "
                          f"{verb}); choose another --out or delete it")
    return True


def create_store(campaign: Campaign, out: str | Path) -> None:
    """An empty store of the campaign's Dataset: coordinates, attributes and
    the variables' metadata (no data chunk is written)."""
    import dask.array as da
    import xarray as xr
    import yaml
    block = campaign.block_shape()
    dims = tuple(a.key for a in campaign.axes)
    sizes = extra_sizes(campaign.experiment, campaign.options)
    variables, encoding = {}, {}
    for name, (extra, dtype, fill, meaning) in result_variables(campaign.experiment, campaign.options).items():
        shape = campaign.shape + tuple(sizes[d] for d in extra)
        chunks = block + tuple(sizes[d] for d in extra)
        variables[name] = xr.Variable(dims + extra, da.full(shape, fill, dtype=dtype, chunks=chunks),
                                      attrs={"description": meaning})
        encoding[name] = {"chunks": chunks}
    variables["done"] = xr.Variable(dims, da.zeros(campaign.shape, dtype=bool, chunks=block),
                                    attrs={"description": "the point is computed and stored"})
    encoding["done"] = {"chunks": block}
    coords = {a.key: np.array(a.values) for a in campaign.axes}
    if campaign.experiment == "steady":
        coords["membrane"] = np.array(["I", "II"])
    attrs = {MARK: campaign.fingerprint(),
             "campaign": json.dumps(campaign.identity(), sort_keys=True, default=repr),
             "scene_name": campaign.scene.name,
             "scene_yaml": yaml.safe_dump(campaign.scene.source, sort_keys=False),
             "experiment": campaign.experiment,
             "options": json.dumps(dataclasses.asdict(campaign.options)),
             "versions": json.dumps(_versions()),
             "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
             "retries": 0, "runs": 0, "points_failed": 0}
    ds = xr.Dataset(variables, coords=coords, attrs=attrs)
    ds.to_zarr(str(out), mode="w-", compute=False, zarr_format=2, consolidated=True,
               encoding=encoding)


def blocks(campaign_shape: Sequence[int], block: Sequence[int]) -> list[tuple[tuple[int, int], ...]]:
    """Every block of the grid, C order, as ``(start, stop)`` per axis."""
    ranges = [range(0, n, b) for n, b in zip(campaign_shape, block)]
    out = []
    for starts in np.ndindex(*[len(r) for r in ranges]):
        out.append(tuple((r[i], min(r[i] + b, n))
                         for r, i, b, n in zip(ranges, starts, block, campaign_shape)))
    return out


class Store:
    """The zarr group of a campaign; the client is its only writer."""

    def __init__(self, out: str | Path) -> None:
        import zarr
        self.path = str(out)
        self.group = zarr.open_group(self.path, mode="r+")
        self.block = tuple(self.group["done"].chunks)

    def pending(self) -> list[tuple[tuple[int, int], ...]]:
        done = self.group["done"][...]
        return [b for b in blocks(done.shape, self.block)
                if not done[tuple(slice(s, e) for s, e in b)].all()]

    def write(self, block: Sequence[tuple[int, int]], arrays: Mapping[str, np.ndarray]) -> None:
        region = tuple(slice(s, e) for s, e in block)
        for name, array in arrays.items():
            self.group[name][region] = array
        self.group["done"][region] = True       # last: the block counts only when all is there

    def add_to_attrs(self, **counts: int) -> None:
        import zarr
        attrs = dict(self.group.attrs)
        self.group.attrs.update({k: int(attrs.get(k, 0)) + int(v) for k, v in counts.items()})
        zarr.consolidate_metadata(self.path, zarr_format=2)


def points_failed(out: str | Path) -> int:
    """Points of the store whose ``error`` is set, this run's and earlier
    runs' (the store's ``points_failed`` attribute)."""
    import zarr
    return int(zarr.open_group(str(out), mode="r").attrs.get("points_failed", 0))


def open_result(out: str | Path):
    """The campaign's Dataset (``xarray.open_zarr``, loaded)."""
    import xarray as xr
    with xr.open_zarr(str(out)) as ds:
        return ds.load()
