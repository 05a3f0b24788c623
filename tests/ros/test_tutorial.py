"""The tutorial's controller (docs/tutorial-controller.md), run as the page
gives it, against the device node over DDS: the magnet settles where the
controller asks, on a voltage the device's own equilibrium agrees with."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT, STOP_TIMEOUT

pytestmark = pytest.mark.ros

PAGE = Path(__file__).resolve().parents[2] / "docs" / "tutorial-controller.md"
MARK = "<!-- tutorial: hold_position.py -->"


def tutorial_node() -> str:
    match = re.search(re.escape(MARK) + r"\s*\n```python\n(.*?)\n```", PAGE.read_text(), re.DOTALL)
    assert match, f"{PAGE} has no block after {MARK}"
    return match.group(1)


def constant(name: str, source: str) -> float:
    return float(re.search(rf"^{name} = ([0-9.e+-]+)", source, re.MULTILINE).group(1))


def test_the_tutorial_controller_holds_the_magnet(nodes, probe, tmp_path):
    source = tutorial_node()
    target = constant("TARGET", source)
    script = tmp_path / "hold_position.py"
    script.write_text(source)
    readings = probe.ranges("laser_I/range")
    nodes.start("mcdea_sim_node")
    probe.spin_until(lambda: len(readings) > 0, FIRST_READING_TIMEOUT, "the device's first reading")
    log = open(tmp_path / "tutorial.log", "w")  # noqa: SIM115 - closed below
    controller = subprocess.Popen([sys.executable, str(script)], stdout=log, stderr=subprocess.STDOUT)
    try:
        probe.spin_for(12.0)
        assert controller.poll() is None, (tmp_path / "tutorial.log").read_text()
        stamps, values = readings.arrays()
        last = stamps >= stamps[-1] - 2_000_000_000
        position = scenes.load("paper_case_a").sensor.standoff - values[last]
        # settled on the target: no drift over the last 2 s, within 5 um of it
        assert abs(np.mean(position) - target) < 5e-6, (np.mean(position), target)
        assert np.ptp(position) < 20e-6
    finally:
        controller.send_signal(2)
        controller.wait(STOP_TIMEOUT)
        log.close()
    text = (tmp_path / "tutorial.log").read_text()
    volts = [float(v) for v in re.findall(r"command (\d+) V", text)]
    assert volts, text
    # the device's own static equilibrium at the last command puts magnet I at the target
    scene = scenes.load("paper_case_a")
    d_I = scene.equilibrium((volts[-1], 0.0))[0]
    assert abs(d_I - target) < 10e-6, (volts[-1], d_I, target)
