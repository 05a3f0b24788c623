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
