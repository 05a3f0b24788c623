"""The Rerun views as the installed viewer draws them (slow: about 2 minutes).

A case (d) run and a case (a) sweep in both directions are opened in the
native viewer (``scripts/screenshots.sh``: Xvfb, Mesa's software Vulkan),
and the viewer's own screenshot of every view, maximized, is checked: the
viewer reports no problem for it, it shows the colours of the series it
holds (a view with nothing to draw shows only the background and a notice),
the time series span the whole run, and the plots in 2D views lie inside
the view (bounds that fit the data).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
BLUE, RED, ORANGE = (31, 119, 180), (214, 39, 40), (255, 127, 14)
GREEN, PURPLE = (44, 160, 44), (148, 103, 189)
#: a pixel within this of a colour on every channel counts as that colour
TOLERANCE = 30
#: pixels of one colour a view must show to count as drawn
MIN_PIXELS = 300
#: light pixels a text view must show: more than its header alone (about 550)
MIN_TEXT_PIXELS = 900

#: (words in the view name, colours it must show, kind)
EXPECTED = [
    ("Frequency response", (BLUE, ORANGE), "response"),
    ("Displacement", (BLUE, RED), "time"),
    ("Modal coordinates", (GREEN, PURPLE), "time"),
    ("Beat envelope", (BLUE, RED), "time"),
    ("Commanded voltage phi (kV)", (BLUE, RED), "time"),
    ("Drive frequency", (BLUE, ORANGE), "time"),
    ("Spectrum", (BLUE, RED), "plot"),
    ("Phase portrait", (BLUE, RED), "plot"),
    ("Poincare", (BLUE, RED), "plot"),
    ("Peak table", (), "text"),
    ("Guard events", (), "text"),
    ("Run", (), "text"),
    ("Sweep", (), "text"),
]


def _run(*args: str) -> None:
    proc = subprocess.run(list(args), capture_output=True, text=True, cwd=ROOT, timeout=900,
                          env=os.environ.copy(), check=False)
    assert proc.returncode == 0, f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viewer")
    cli = [sys.executable, "-m", "mcdea_sim.cli"]
    _run(*cli, "run", "paper_case_d", "--duration", "6", "--rerun", str(tmp / "run.rrd"))
    _run(*cli, "sweep", "paper_case_a", "--from", "0", "--to", "120", "--rate", "2", "--both-directions",
         "--rerun", str(tmp / "sweep.rrd"))
    out = {}
    for name in ("run", "sweep"):
        _run("bash", "scripts/screenshots.sh", str(tmp / f"{name}.rrd"), str(tmp / name))
        out[name] = (tmp / name, json.loads((tmp / name / "views.json").read_text()))
    return out


def _mask(pixels: np.ndarray, colour) -> np.ndarray:
    return (np.abs(pixels - np.array(colour)).max(axis=2) <= TOLERANCE)


def _extent(mask: np.ndarray, axis: int) -> tuple[float, float]:
    """First and last column (axis 0) or row (axis 1) holding the colour, as fractions."""
    hits = np.flatnonzero(mask.any(axis=axis))
    size = mask.shape[1 - axis]
    return hits.min() / size, hits.max() / size


def _expected(name: str):
    return next(e for e in EXPECTED if e[0].lower() in name.lower())


@pytest.mark.parametrize("recording", ["run", "sweep"])
def test_every_view_draws_what_the_recording_holds(shots, recording):
    from PIL import Image
    out_dir, manifest = shots[recording]
    assert manifest["viewer_version"].startswith("0.41"), manifest["viewer_version"]
    names = [v["name"] for v in manifest["views"]]
    kinds = {_expected(n)[2] for n in names}
    # the run and the sweep get their own layouts, with no panel of the other
    if recording == "run":
        assert kinds == {"time", "plot", "text"} and not any("Frequency response" in n for n in names)
    else:
        assert kinds == {"time", "response", "text"} and not any("Phase" in n or "Spectrum" in n for n in names)
    # the whole window too (the README's picture)
    window = np.asarray(Image.open(out_dir / "viewer.png").convert("RGB")).astype(int)
    assert window.shape[0] >= 900 and window.std() > 10
    for view in manifest["views"]:
        assert view["reports"] == [], view
        pixels = np.asarray(Image.open(out_dir / view["file"]).convert("RGB")).astype(int)
        _, colours, kind = _expected(view["name"])
        if kind == "text":
            light = (pixels.min(axis=2) > 170).sum()
            assert light > MIN_TEXT_PIXELS, (view["name"], light)
            continue
        for colour in colours:
            mask = _mask(pixels, colour)
            assert mask.sum() > MIN_PIXELS, (view["name"], colour, mask.sum())
            left, right = _extent(mask, 0)
            top, bottom = _extent(mask, 1)
            if kind == "time":
                # the whole run on the time axis: from the left end of the plot to the right
                assert left < 0.05 and right > 0.95, (view["name"], colour, left, right)
            else:
                # inside the view, not clipped at an edge
                assert 0.02 < left and right < 0.98 and 0.02 < top and bottom < 0.98, \
                    (view["name"], colour, left, right, top, bottom)
            if kind == "response":
                # 0..120 Hz drawn across most of the plot box
                assert right - left > 0.5, (view["name"], colour, left, right)
