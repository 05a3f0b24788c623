"""Reading .rrd files back with Rerun's own reader (``rerun.chunk.RrdReader``),
for the tests of the offline recordings and of the node's live view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader


class Rrd:
    """An .rrd file opened with Rerun's reader."""

    def __init__(self, path: Path) -> None:
        self.reader = RrdReader(str(path))
        recordings = self.reader.recordings()
        assert len(recordings) == 1, recordings
        self.store = self.reader.stream(store=recordings[0]).collect()
        self.entities = set(self.store.schema().entity_paths())

    def table(self, entity: str, index: str = "sim_time"):
        return self.store.reader(index=index, contents=entity).to_arrow_table()

    def scalars(self, entity: str, index: str = "sim_time") -> tuple[np.ndarray, np.ndarray]:
        """(index values: int ns for sim_time, int for sequences; scalar values)."""
        tbl = self.table(entity, index)
        cells = tbl[f"{entity}:Scalars:scalars"].to_pylist()
        times = tbl[index].to_numpy()
        keep = [i for i, c in enumerate(cells) if c is not None]
        values = np.array([cells[i][0] for i in keep], dtype=float)
        times = times[keep]
        if np.issubdtype(times.dtype, np.timedelta64):
            times = times.astype("timedelta64[ns]").astype(np.int64)
        return times.astype(np.int64), values

    def points(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        tbl = self.table(entity)
        cells = tbl[f"{entity}:Points2D:positions"].to_pylist()
        times = tbl["sim_time"].to_numpy().astype("timedelta64[ns]").astype(np.int64)
        keep = [i for i, c in enumerate(cells) if c]
        return times[keep], np.array([cells[i][0] for i in keep], dtype=float)

    def bar_charts(self, entity: str) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """(time ns, abscissa, values) of every bar chart logged on ``entity``."""
        tbl = self.table(entity)
        times = tbl["sim_time"].to_numpy().astype("timedelta64[ns]").astype(np.int64)
        values = tbl[f"{entity}:BarChart:values"].to_pylist()
        abscissa = tbl[f"{entity}:BarChart:abscissa"].to_pylist()
        out = []
        for t, v, x in zip(times, values, abscissa):
            if v:
                out.append((int(t), _tensor(x[0]), _tensor(v[0])))
        return out


def _tensor(cell) -> np.ndarray:
    """The numbers of a Rerun TensorData cell (a struct with a typed buffer)."""
    buffer = cell["buffer"]
    if isinstance(buffer, tuple):       # union as (type name, values)
        buffer = buffer[1]
    return np.asarray(buffer, dtype=float)


def _points(cell) -> np.ndarray:
    return np.array(cell, dtype=float).reshape(-1, 2)


class RrdPlots:
    """The 2D plots (:mod:`mcdea_sim.viz.plot2d`) of an :class:`Rrd`."""

    def __init__(self, rrd: Rrd) -> None:
        self.rrd = rrd

    def column(self, entity: str, component: str, index: str = "sim_time", static: bool = False):
        """(times ns or None, cells) of one component; static cells when ``static``."""
        if static:
            tbl = self.rrd.store.reader(index=None, contents=entity).to_arrow_table()
            name = f"{entity}:{component}"
            return None, tbl[name].to_pylist() if name in tbl.column_names else []
        tbl = self.rrd.table(entity, index)
        name = f"{entity}:{component}"
        if name not in tbl.column_names:
            return np.zeros(0, dtype=np.int64), []
        times = tbl[index].to_numpy().astype("timedelta64[ns]").astype(np.int64)
        cells = tbl[name].to_pylist()
        keep = [i for i, c in enumerate(cells) if c]
        return times[keep], [cells[i] for i in keep]

    def strips(self, entity: str, static: bool = False) -> list[tuple[int | None, list[np.ndarray]]]:
        """(time ns, [strip [k, 2]]) of every LineStrips2D row of ``entity``."""
        times, cells = self.column(entity, "LineStrips2D:strips", static=static)
        times = [None] * len(cells) if times is None else times
        return [(t, [_points(s) for s in cell]) for t, cell in zip(times, cells) if cell]

    def labelled_points(self, entity: str, static: bool = False):
        """(time ns, positions [k, 2], labels) of every Points2D row with labels."""
        times, positions = self.column(entity, "Points2D:positions", static=static)
        _, labels = self.column(entity, "Points2D:labels", static=static)
        times = [None] * len(positions) if times is None else times
        return [(t, _points(p), list(lab) if lab else []) for t, p, lab in
                zip(times, positions, labels + [None] * (len(positions) - len(labels)))]

    def transform(self, root: str) -> tuple[np.ndarray, np.ndarray]:
        """(translation [3], scale [3]) of the static transform of ``<root>/data``."""
        _, translation = self.column(f"{root}/data", "Transform3D:translation", static=True)
        _, scale = self.column(f"{root}/data", "Transform3D:scale", static=True)
        return np.asarray(translation[-1][0], dtype=float), np.asarray(scale[-1][0], dtype=float)
