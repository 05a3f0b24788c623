"""Malformed scene files: property tests (hypothesis).

Each malformed file gives a :class:`ConfigError` whose message names the
field (dotted path) and the offending value; no other exception escapes;
nothing is built from a file that fails (no model compiled, no simulator);
files are parsed with safe YAML only, so language-specific tags are refused.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mcdea_sim import effects as effect_registry
from mcdea_sim import scenes
from mcdea_sim.device import DeviceParams
from mcdea_sim.integrators import IntegratorSpec
from mcdea_sim.params import YAML12_FLOAT, ConfigError
from mcdea_sim.scenes import RunParams
from mcdea_sim.sensor import LaserParams
from mcdea_sim.signals import SIGNALS

#: a valid scene using every registered effect with its defaults
GOOD = {
    "name": "good",
    "device": {},
    "effects": {name: {} for name in effect_registry.REGISTRY},
    "drive": {"I": {"kind": "cosine", "dc": 1740.0, "ac": 1740.0, "freq": 63.0, "phase": 0.0},
              "II": {"kind": "constant", "value": 0.0}},
    "integrator": {"method": "rk4", "step": 1e-4},
    "initial": "rest",
    "run": {"duration": 0.01, "sample_rate": 1000.0},
    "sensor": {},
}

#: the example count comes from the profile (tests/conftest.py)
PROFILE = settings(deadline=None,
                   suppress_health_check=[HealthCheck.function_scoped_fixture,
                                          HealthCheck.too_slow])


def _fields(cls, path: tuple[str, ...], block: dict | None = None):
    for f in dataclasses.fields(cls):
        yield path, f.name, f.metadata, block


def declared_fields():
    """(path to the block in the scene, field name, metadata, the block to
    start from or None) of every declared numeric or choice parameter a scene
    can set, including every drive signal kind's."""
    out = []
    out += _fields(DeviceParams, ("device",))
    for name, cls in effect_registry.REGISTRY.items():
        out += _fields(cls.Params, ("effects", name))
    out += _fields(IntegratorSpec, ("integrator",))
    out += _fields(RunParams, ("run",))
    out += _fields(LaserParams, ("sensor",))
    for kind, cls in SIGNALS.items():
        out += _fields(cls, ("drive", "I"), {"kind": kind})
    # fields without a unit are free-form (checked elsewhere, e.g. adaptive)
    return [f for f in out if f[2].get("unit") is not None or f[2].get("choices")]


FIELDS = declared_fields()


def write(tmp_path: Path, data, name="scene.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def set_path(data: dict, path: tuple[str, ...], name: str, value, block=None) -> dict:
    data = copy.deepcopy(data)
    node = data
    for part in path[:-1]:
        node = node.setdefault(part, {})
    if path:
        if block is not None:
            node[path[-1]] = copy.deepcopy(block)
        node = node.setdefault(path[-1], {})
    node[name] = value
    return data


def bad_value_for(meta):
    """A strategy of values the field must refuse."""
    wrong_type = st.one_of(st.text(min_size=1, max_size=8).filter(lambda s: not _yaml_number(s)),
                           st.lists(st.floats(allow_nan=False), min_size=1, max_size=3),
                           st.dictionaries(st.text(min_size=1, max_size=3), st.integers(),
                                           min_size=1, max_size=2),
                           st.booleans())
    if meta.get("choices"):
        return st.one_of(st.text(max_size=10).filter(lambda s: s not in meta["choices"]),
                         st.floats(allow_nan=False), st.integers())
    options = [wrong_type, st.sampled_from([math.nan, math.inf, -math.inf])]
    low, high = meta["low"], meta["high"]
    if low is not None:
        below = st.floats(max_value=low, exclude_max=not meta["low_open"], allow_nan=False,
                          allow_infinity=False, min_value=low - 1e6 - abs(low))
        options.append(below)
    if high is not None:
        above = st.floats(min_value=high, exclude_min=not meta["high_open"], allow_nan=False,
                          allow_infinity=False, max_value=high + 1e6 + abs(high))
        options.append(above)
    return st.one_of(*options)


def _yaml_number(text: str) -> bool:
    """Whether the text would be read back as something other than text (by
    YAML, or by the field checks: YAML 1.2 numbers such as 4e4)."""
    value = yaml.safe_load(yaml.safe_dump(text))
    return not isinstance(value, str) or YAML12_FLOAT.fullmatch(value.strip()) is not None


def value_in_message(value, message: str) -> bool:
    if isinstance(value, float) and math.isnan(value):
        return "nan" in message
    return repr(value) in message or str(value) in message


@st.composite
def bad_field(draw):
    path, name, meta, block = draw(st.sampled_from(FIELDS))
    return path, name, draw(bad_value_for(meta)), block


@PROFILE
@given(case=bad_field())
def test_bad_field_value_names_field_and_value(tmp_path, case):
    path, name, value, block = case
    data = set_path(GOOD, path, name, value, block)
    with pytest.raises(ConfigError) as info:
        scenes.load(write(tmp_path, data))
    message = str(info.value)
    dotted = ".".join(path + (name,))
    assert dotted in message, (dotted, message)
    assert value_in_message(yaml.safe_load(yaml.safe_dump(value)), message), message


KEY = st.text(alphabet=st.characters(categories=("Ll", "Lu", "Nd"), include_characters="_"),
              min_size=1, max_size=12)


def _names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


#: the keys each block accepts (a drawn key that is one of them is not unknown)
KNOWN = {
    ("device",): _names(DeviceParams),
    ("integrator",): _names(IntegratorSpec),
    ("run",): _names(RunParams),
    ("sensor",): _names(LaserParams),
    ("drive", "I"): _names(SIGNALS["cosine"]) | {"kind"},
    ("effects", "gent"): _names(effect_registry.REGISTRY["gent"].Params),
    ("effects", "contact"): _names(effect_registry.REGISTRY["contact"].Params),
    ("initial",): {"d_I", "d_II", "v_I", "v_II"},
    (): set(scenes.TOP_LEVEL),
}


@PROFILE
@given(block=st.sampled_from(list(KNOWN)), key=KEY)
def test_unknown_key_is_named(tmp_path, block, key):
    assume(key not in KNOWN[block])
    data = copy.deepcopy(GOOD)
    if block == ("initial",):
        data["initial"] = {"d_I": 0.002, "d_II": -0.002}
    node = data
    for part in block:
        node = node[part]
    node[key] = 1.0
    with pytest.raises(ConfigError) as info:
        scenes.load(write(tmp_path, data))
    assert key in str(info.value)


@PROFILE
@given(name=st.text(min_size=1, max_size=16).filter(lambda n: n not in effect_registry.REGISTRY))
def test_unknown_effect_lists_the_known_ones(tmp_path, name):
    data = copy.deepcopy(GOOD)
    data["effects"][name] = {}
    with pytest.raises(ConfigError) as info:
        scenes.load(write(tmp_path, data))
    message = str(info.value)
    assert name in message or repr(name) in message
    assert all(known in message for known in effect_registry.REGISTRY)


# ---- not YAML, not a mapping, not text --------------------------------------------
@PROFILE
@given(raw=st.binary(max_size=300))
def test_random_bytes_give_a_config_error_or_a_scene(tmp_path, raw):
    path = tmp_path / "junk.yaml"
    path.write_bytes(raw)
    try:
        scenes.load(path)
    except ConfigError as exc:
        assert str(path) in str(exc) or str(exc)
    # any other exception fails the test


@PROFILE
@given(doc=st.recursive(st.none() | st.booleans() | st.floats() | st.text(max_size=5)
                        | st.integers(),
                        lambda inner: st.lists(inner, max_size=3)
                        | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                        max_leaves=12),
       block=st.sampled_from(list(scenes.TOP_LEVEL)))
def test_any_structure_in_any_block_gives_a_config_error_or_a_scene(tmp_path, doc, block):
    data = copy.deepcopy(GOOD)
    data[block] = doc
    try:
        scenes.load(write(tmp_path, data))
    except ConfigError as exc:
        assert str(exc)


@pytest.mark.parametrize("text", [
    "[" * 5000 + "]" * 5000,                            # deep nesting
    "effects: " + "[" * 900 + "]" * 900 + "\n",          # deep, but parses
    ("a: &a [1, 2]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b]\n"
     "d: &d [*c, *c, *c, *c, *c, *c, *c]\ne: &e [*d, *d, *d, *d, *d, *d, *d]\n"
     "effects: [*e, *e, *e, *e, *e, *e]\n"),             # billion laughs
    "effects: {gent: {}}\ndevice: {mass: 1.0e-3}\ndevice: {mass: 2.0e-3}\n",  # duplicate keys
    "\t effects: {",                                    # not YAML
    "",                                                 # empty
    "- 1\n- 2\n",                                       # a list
])
def test_hostile_documents(tmp_path, text):
    path = tmp_path / "hostile.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError):
        scenes.load(path)


# ---- safe YAML only --------------------------------------------------------------
MARKER = "mcdea_sim_bad_input_marker"


@pytest.mark.parametrize("tag", [
    f"!!python/object/apply:os.system ['touch {MARKER}']",
    f"!!python/object/apply:builtins.exec ['open(\"{MARKER}\", \"w\")']",
    "!!python/object:mcdea_sim.device.DeviceParams {mass: 1.0}",
    "!!python/name:os.system",
    "!!python/module:os",
    "!!python/tuple [1, 2]",
    "!!binary aGVsbG8=",
])
@pytest.mark.parametrize("where", ["device", "effects.gent", "drive.I", "name"])
def test_language_tags_are_refused_and_not_run(tmp_path, monkeypatch, tag, where):
    monkeypatch.chdir(tmp_path)
    placeholder = "TAG_GOES_HERE"
    data = set_path(GOOD, tuple(where.split(".")[:-1]), where.split(".")[-1], placeholder)
    text = yaml.safe_dump(data).replace(placeholder, tag)
    assert tag in text
    path = tmp_path / "tagged.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError):
        scenes.load(path)
    assert not (tmp_path / MARKER).exists()


# ---- nothing half-configured -----------------------------------------------------
@PROFILE
@given(case=bad_field())
def test_a_failed_load_builds_nothing(tmp_path, case):
    """A bad field anywhere, even in the last block read, stops the load
    before any model is compiled or any simulator exists."""
    path, name, value, block = case
    cache_before = dict(scenes._MODEL_CACHE)
    data = set_path(GOOD, path, name, value, block)
    with pytest.raises(ConfigError):
        scenes.load(write(tmp_path, data))
    assert scenes._MODEL_CACHE == cache_before


def test_good_scene_still_loads_after_failures(tmp_path):
    scene = scenes.load(write(tmp_path, GOOD))
    assert set(scene.effect_names()) == set(effect_registry.REGISTRY)
    for bad in ({"mass": -1.0}, {"mass": "heavy"}, {"gap": math.nan}):
        with pytest.raises(ConfigError):
            scenes.load(write(tmp_path, {**GOOD, "device": bad}))
    again = scenes.load(write(tmp_path, GOOD))
    assert again.device == scene.device and again.integrator == scene.integrator
    sim = again.simulator(sample_period=1e-3)
    s = sim.run(0.01)
    assert s.valid.all() and np.isfinite(s.data).all()


@PROFILE
@given(times=st.lists(st.one_of(st.floats(), st.text(max_size=3), st.none()), min_size=1,
                      max_size=5),
       values=st.lists(st.one_of(st.floats(), st.text(max_size=3)), min_size=1, max_size=5))
def test_piecewise_samples_are_checked(tmp_path, times, values):
    data = set_path(GOOD, ("drive",), "I", {"kind": "piecewise", "times": times, "values": values})
    finite = all(isinstance(x, float) and math.isfinite(x) for x in times + values)
    increasing = all(b > a for a, b in itertools.pairwise(times)) if finite else False
    if finite and increasing and len(times) == len(values):
        scenes.load(write(tmp_path, data))
        return
    with pytest.raises(ConfigError) as info:
        scenes.load(write(tmp_path, data))
    assert "drive.I" in str(info.value)
