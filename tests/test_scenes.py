"""Shipped scenes load and run; bad scene files name the field at fault."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mcdea_sim import scenes
from mcdea_sim.params import ConfigError

SHIPPED = sorted(n for n in scenes.shipped_scenes() if not n.startswith("hard/"))
MCDEA_SIM = [sys.executable, "-m", "mcdea_sim.cli"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scene_loads_and_runs(name):
    scene = scenes.load(name)
    sim = scene.simulator()
    samples = sim.run(0.05)
    assert len(samples) == pytest.approx(0.05 * scene.run.sample_rate, abs=1)
    assert np.isfinite(samples.data).all()
    assert samples.valid.all()


def test_required_paper_scenes_are_shipped():
    for name in ("paper_case_a", "paper_case_b", "paper_case_c", "paper_case_d",
                 "free_oscillation", "minimal"):
        assert name in scenes.shipped_scenes()


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


GOOD = {"effects": {"gent": {}, "magnets": {}}}

BAD = [
    ({"effects": {"gent": {}}, "colour": 3}, "colour", "allowed"),
    ({"effects": {"gent": {}, "warp_drive": {}}}, "effects.warp_drive", "gent"),
    ({"effects": {"gent": {"shear": 1}}}, "effects.gent.shear", "shear_modulus"),
    ({"effects": {"gent": {"shear_modulus": -5}}}, "effects.gent.shear_modulus", "out of range"),
    ({"effects": {"gent": {"shear_modulus": "soft"}}}, "effects.gent.shear_modulus", "number"),
    ({"effects": {"gent": {"law": "hooke"}}}, "effects.gent.law", "neo_hookean"),
    ({"effects": {"magnets": {}}, "device": {"mass": 0}}, "device.mass", "out of range"),
    ({"effects": {"magnets": {}}, "device": {"frame_radius": 1e-3}}, "device.frame_radius", "magnet_radius"),
    ({**GOOD, "drive": {"I": {"kind": "square"}}}, "drive.I.kind", "cosine"),
    ({**GOOD, "drive": {"III": {"kind": "constant"}}}, "drive.III", "I, II"),
    ({**GOOD, "drive": {"I": {"kind": "cosine", "freq": -1}}}, "drive.I.freq", "out of range"),
    ({**GOOD, "integrator": {"method": "euler"}}, "integrator.method", "rk4"),
    ({**GOOD, "integrator": {"method": "rk4", "adaptive": True}}, "integrator.adaptive", "dopri5"),
    ({**GOOD, "integrator": {"step": 0}}, "integrator.step", "out of range"),
    ({**GOOD, "initial": "somewhere"}, "initial", "rest"),
    ({**GOOD, "initial": {"d_I": "up"}}, "initial.d_I", "number"),
    ({**GOOD, "run": {"duration": -1}}, "run.duration", "out of range"),
    ({"device": {}}, "effects", "allowed"),
    ({"effects": {"gent": {}, "amplifier": {"v_min": 10, "v_max": 5}}}, "effects.amplifier.v_max", "v_min"),
]


@pytest.mark.parametrize("data, field, hint", BAD)
def test_bad_scene_names_the_field(tmp_path, data, field, hint):
    with pytest.raises(ConfigError) as info:
        scenes.load(_write(tmp_path, data))
    message = str(info.value)
    assert message.startswith(field) or f" {field}" in message or field in message.split(":")[0]
    assert hint in message


def test_unsafe_yaml_is_refused(tmp_path):
    path = _write(tmp_path, "effects: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        scenes.load(path)


def test_cli_reports_bad_scene_without_traceback(tmp_path):
    path = _write(tmp_path, {"effects": {"gent": {"shear_modulus": -1}}})
    proc = subprocess.run(MCDEA_SIM + ["run", str(path), "--duration", "0.01"], check=False,
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "effects.gent.shear_modulus" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_overrides_change_the_scene():
    scene = scenes.load("paper_case_a", dict([scenes.parse_override("effects.viscosity.eta=100"),
                                             scenes.parse_override("drive.I.freq=40")]))
    assert scene.effects[[e.name for e in scene.effects].index("viscosity")].params.eta == 100.0
    assert scene.drive[0].freq == 40.0
    with pytest.raises(ConfigError, match="warp"):
        scenes.load("paper_case_a", dict([scenes.parse_override("warp.speed=9")]))


def test_cli_run_writes_columns_and_json(tmp_path):
    out = tmp_path / "run.csv"
    proc = subprocess.run(MCDEA_SIM + ["run", "paper_case_a", "--duration", "0.2", "--out", str(out),
                                       "--json", "--set", "run.sample_rate=1000"],
                          capture_output=True, text=True, check=True)
    summary = json.loads(proc.stdout)
    assert summary["finite"] is True
    assert summary["guard_events"] == []
    header = out.read_text().splitlines()[0]
    assert header == "t,d_I,d_II,v_I,v_II,phi_I,phi_II"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (200, 7)
    np.testing.assert_allclose(data[:, 0], np.arange(1, 201) * 1e-3, rtol=1e-12)
    # the recorded voltage is the case-(a) drive at the sample times
    np.testing.assert_allclose(data[:, 5], 1740 + 1740 * np.cos(2 * np.pi * 63 * data[:, 0]), rtol=1e-12)


def test_cli_help_on_every_subcommand():
    top = subprocess.run(MCDEA_SIM + ["--help"], capture_output=True, text=True, check=True).stdout
    for command in ("scenes", "equilibrium", "run", "sweep"):
        assert command in top
        sub = subprocess.run(MCDEA_SIM + [command, "--help"], check=False, capture_output=True,
                             text=True)
        assert sub.returncode == 0 and "usage" in sub.stdout
