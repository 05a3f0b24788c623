"""A Rerun recording of a campaign: a map of one result over two grid keys.

The map is an image, one pixel per grid point (the first grid key from left
to right, the second from top to bottom), coloured by the value; over it a
point per grid point whose label (shown when hovered) names the point's
parameters and value. Notes give the scene, the experiment, the axes and
the colour scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from ..params import ConfigError
from .layout import CAMPAIGN_MAP as MAP
from .layout import CAMPAIGN_NOTES as NOTES
from .layout import campaign_blueprint
from .rerun_log import APP_ID, close_recording

POINTS = f"{MAP}/points"
#: sequence timeline of the recording (one step: the stored result)
TIMELINE = "campaign"
#: colour of a point without a value (not computed, or not finite)
MISSING_RGB = (90, 90, 90)


def map_values(ds, variable: str | None = None) -> tuple[np.ndarray, list[str], str, str]:
    """(values over the first two grid keys, those keys, variable, unit
    note): membrane I of a steady variable, the largest peak of a sweep's;
    further grid keys at their first value."""
    keys = list(ds["done"].dims)
    variable = variable or ("amplitude" if "amplitude" in ds else "peak_amplitude")
    if variable not in ds:
        raise ConfigError(f"rerun map: no variable {variable!r}; allowed: {', '.join(ds.data_vars)}")
    data = ds[variable]
    note = ""
    if "membrane" in data.dims:
        data, note = data.sel(membrane="I"), "membrane I"
    if "peak" in data.dims:
        data, note = data.max("peak", skipna=True), "largest peak"
    data = data.where(ds["done"])
    data = data.isel({k: 0 for k in keys[2:]})
    shown = keys[:2]
    values = data.transpose(*shown).values.astype(float)
    if values.ndim == 1:
        values = values[:, None]
    return values, shown, variable, note


def _colours(values: np.ndarray) -> tuple[np.ndarray, float, float]:
    from matplotlib import colormaps
    finite = np.isfinite(values)
    low = float(np.min(values[finite])) if finite.any() else 0.0
    high = float(np.max(values[finite])) if finite.any() else 1.0
    scaled = (values - low) / (high - low) if high > low else np.zeros_like(values)
    rgb = (colormaps["viridis"](np.nan_to_num(scaled))[..., :3] * 255).astype(np.uint8)
    rgb[~finite] = MISSING_RGB
    return rgb, low, high


def record_campaign(path: str | Path, ds, variable: str | None = None) -> int:
    """Write the map of ``variable`` of campaign Dataset ``ds`` to ``path``
    (.rrd); returns the number of points drawn."""
    if Path(path).suffix != ".rrd":
        raise ConfigError(f"--rerun {path}: the file must end in .rrd")
    values, keys, variable, note = map_values(ds, variable)
    rgb, low, high = _colours(values)
    nx, ny = values.shape
    xs = ds[keys[0]].values
    ys = ds[keys[1]].values if len(keys) > 1 else [None]
    positions, labels = [], []
    for i in range(nx):
        for j in range(ny):
            where = f"{keys[0]} = {xs[i]:g}" + (f", {keys[1]} = {ys[j]:g}" if len(keys) > 1 else "")
            labels.append(f"{where}: {variable} = {values[i, j]:.6g}")
            positions.append((i + 0.5, j + 0.5))
    rec = rr.RecordingStream(APP_ID, recording_id=f"campaign-{ds.attrs.get('mcdea_campaign', '')[:12]}")
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=campaign_blueprint())
    rec.set_time(TIMELINE, sequence=0)
    # image rows are the second key (top to bottom), columns the first; given
    # as bytes with its size: from an array, Rerun drops a leading axis of
    # length 1 and took a 1-D grid's one row of pixels for a grey image
    # (a RerunWarning of two lines and a wrong map)
    rec.log(MAP, rr.Image(bytes=np.ascontiguousarray(rgb.transpose(1, 0, 2)).tobytes(),
                          width=nx, height=ny, color_model="RGB", datatype=np.uint8))
    rec.log(POINTS, rr.Points2D(positions, radii=0.35, colors=rgb.reshape(-1, 3), labels=labels,
                                show_labels=False))
    unit = " (m)" if "amplitude" in variable else ""
    y_text = f"- down: `{keys[1]}` from {ys[0]:g} to {ys[-1]:g} ({ny} values)\n" if len(keys) > 1 else ""
    rec.log(NOTES, rr.TextDocument(
        f"# campaign: {ds.attrs.get('scene_name', '')}, {ds.attrs.get('experiment', '')}\n\n"
        f"- colour: `{variable}`{unit} {note}, {low:.4g} (dark) to {high:.4g} (yellow); grey: no value\n"
        f"- right: `{keys[0]}` from {xs[0]:g} to {xs[-1]:g} ({nx} values)\n{y_text}"
        f"- hover a point for its parameters and value\n",
        media_type=rr.MediaType.MARKDOWN))
    close_recording(rec)
    return len(positions)
