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
import os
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


# ---- bounded: alias bombs, huge values --------------------------------------------
def alias_bomb(levels: int = 9, fanout: int = 10) -> str:
    """A few hundred bytes whose ``device.mass`` expands to ``fanout ** levels``
    leaves (the anchors sit in ``description``'s place: the file is refused
    before any field is looked at)."""
    lines = [f"a0: &a0 [{', '.join(['1'] * fanout)}]"]
    for k in range(1, levels):
        lines.append(f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * fanout)}]")
    anchors = "".join(f"  {line}\n" for line in lines)
    return f"effects: {{gent: {{}}}}\nanchors:\n{anchors}device: {{mass: *a{levels - 1}}}\n"


def test_alias_bomb_is_refused_before_it_is_expanded(tmp_path):
    import tracemalloc
    path = tmp_path / "bomb.yaml"
    path.write_text(alias_bomb(), encoding="utf-8")
    assert path.stat().st_size < 700          # 10^9 leaves
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError) as info:
            scenes.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(info.value)
    assert "aliases expanded" in message and str(scenes.MAX_SCENE_NODES) in message, message
    assert len(message) < 300 and "\n" not in message
    assert peak < 20e6, peak


def test_a_recursive_alias_is_refused(tmp_path):
    path = tmp_path / "recursive.yaml"
    path.write_text("effects: &a [gent, *a]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="recursive"):
        scenes.load(path)


def test_a_big_value_is_quoted_bounded(tmp_path):
    """A value below the node limit but huge when printed: the message quotes
    a prefix of it."""
    data = set_path(GOOD, ("device",), "mass", [[1.5] * 1000] * 300)   # 300 000 numbers
    path = tmp_path / "big.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        scenes.load(path)
    message = str(info.value)
    assert message.startswith("device.mass = [[1.5, 1.5") and "..." in message
    assert len(message) < 300


@pytest.mark.parametrize("where", [("device", "mass"), ("initial", "d_I"),
                                   ("drive.I", "values")])
def test_an_integer_of_400_digits_is_out_of_range(tmp_path, where):
    huge = int("9" * 400)   # float() of it overflows
    path, name = where
    data = copy.deepcopy(GOOD)
    if path == "initial":
        data["initial"] = {"d_I": huge}
    elif path == "drive.I":
        data["drive"]["I"] = {"kind": "piecewise", "times": [0.0, 1.0], "values": [0.0, huge]}
    else:
        data[path][name] = huge
    with pytest.raises(ConfigError) as info:
        scenes.load(write(tmp_path, data))
    message = str(info.value)
    assert f"{path}.{name}" in message and len(message) < 400


@pytest.mark.parametrize("text,value", [("4e4", 4e4), ("1.0e6", 1.0e6), ("-2E-3", -2e-3),
                                        (".5e1", 5.0), ("40000", 40000)])
def test_yaml_1_2_numbers_are_numbers(text, value):
    """YAML 1.1 (PyYAML) reads 4e4 and 1.0e6 as text; a numeric field takes them."""
    key, parsed = scenes.parse_override(f"run.sample_rate={text}")
    meta = next(f.metadata for f in dataclasses.fields(RunParams) if f.name == "sample_rate")
    from mcdea_sim.params import check_number
    if value > 0:
        assert check_number(key, parsed, meta) == value
    scene = scenes.load("paper_case_a", dict([scenes.parse_override(f"drive.I.freq={text.lstrip('-')}")]))
    assert scene.drive[0].freq == abs(value)


# ---- the command line: one line, exit code 2, nothing run -------------------------
def run_cli(argv, capsys, monkeypatch, forbid_simulation: bool = True):
    """``mcdea-sim`` in this process: (exit code, stderr lines, peak traced bytes).
    With ``forbid_simulation`` a simulator being built fails the test (a bad
    input must be refused before the work starts)."""
    import tracemalloc

    from mcdea_sim import cli
    if forbid_simulation:
        def refuse(*args, **kwargs):
            raise AssertionError("a simulator was built for a bad input")
        monkeypatch.setattr(scenes.Scene, "simulator", refuse)
    capsys.readouterr()
    tracemalloc.start()
    try:
        code = cli.main([str(a) for a in argv])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    err = capsys.readouterr().err
    return code, err.splitlines(), peak


BAD_TIMES = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e7 * 1.0001,
                                       1e300]),
                      st.floats(max_value=0.0, allow_nan=False, allow_infinity=False))


@st.composite
def bad_command(draw, tmp_path: Path):
    """A command line with one bad duration, rate, frequency or output path."""
    missing = tmp_path / "no_such_dir"
    kind = draw(st.sampled_from(["duration", "budget", "rate", "sample_rate", "freq", "path",
                                 "suffix", "is_dir"]))
    if kind == "duration":
        return ["run", "paper_case_a", f"--duration={draw(BAD_TIMES)!r}"], "--duration"
    if kind == "budget":   # valid alone, too many samples held together
        rate = draw(st.floats(min_value=2e4, max_value=1e7))
        out = draw(st.sampled_from([["--out", tmp_path / "a.npz"], ["--rerun", tmp_path / "a.rrd"],
                                    ["--record", tmp_path / "a.mcap"]]))
        return (["run", "paper_case_a", "--duration", "1e6", "--set", f"run.sample_rate={rate!r}",
                 *out], "samples")
    sweep = ["sweep", "paper_case_a", "--from", "60", "--to", "66"]
    if kind == "rate":
        return [*sweep, f"--rate={draw(BAD_TIMES | st.floats(1e-9, 5e-6))!r}"], "--rate"
    if kind == "sample_rate":
        return ([*sweep, f"--sample-rate={draw(BAD_TIMES | st.floats(1e-6, 264.0))!r}"],
                "--sample-rate")
    if kind == "freq":
        which = draw(st.sampled_from(["--from", "--to"]))
        bad = draw(st.sampled_from([math.nan, math.inf, -1.0, -1e-9, 1e5 * 1.01]))
        argv = ["sweep", "paper_case_a", "--from=60", "--to=66"]
        argv[argv.index(f"{which}={60 if which == '--from' else 66}")] = f"{which}={bad!r}"
        return argv, which
    option = draw(st.sampled_from(["--out", "--rerun"]))
    command = draw(st.sampled_from(["run", "sweep"]))
    suffix = ".rrd" if option == "--rerun" else draw(st.sampled_from([".csv", ".npz"]))
    base = ([command, "paper_case_a", "--duration", "0.01"] if command == "run"
            else [*sweep, "--rate", "10"])
    if kind == "path":
        target = missing / draw(st.sampled_from(["x", "deeper/x"]))
        return [*base, option, f"{target}{suffix}"], option
    if kind == "suffix":
        return [*base, option, tmp_path / f"x{draw(st.sampled_from(['.txt', '', '.csv.gz']))}"], option
    directory = tmp_path / f"dir{suffix}"
    directory.mkdir(exist_ok=True)
    return [*base, option, directory], option


@PROFILE
@given(data=st.data())
def test_cli_bad_durations_rates_and_paths(tmp_path, capsys, monkeypatch, data):
    """Every bad duration, rate, frequency, sample budget or output path: one
    line on stderr naming what is wrong, exit code 2, no simulator built and
    bounded memory (nothing allocated for the samples that were asked for)."""
    argv, named = data.draw(bad_command(tmp_path))
    code, lines, peak = run_cli(argv, capsys, monkeypatch)
    assert code == 2, (argv, lines)
    assert len(lines) == 1 and lines[0].startswith("mcdea-sim: error: "), (argv, lines)
    assert named in lines[0], (argv, lines)
    assert peak < 50e6, (argv, peak)
    assert not (tmp_path / "no_such_dir").exists()


@pytest.mark.parametrize("override,named", [
    ("device.prestretch=10.0", "device.prestretch = 10.0"),
    ("device.mass=1.0e-300", "device.mass = 1e-300"),
    ("effects.gent.shear_modulus=1.0e-300", "effects.gent.shear_modulus = 1e-300"),
])
@pytest.mark.parametrize("command", ["run", "equilibrium"])
def test_no_static_equilibrium_is_one_line_naming_the_parameters(capsys, monkeypatch, override,
                                                                 named, command):
    """In range, yet no rest state (the issue's three): one line, code 2. (With
    a mass of 1e-300 kg the no-voltage rest exists, gravity being nothing:
    `equilibrium` reports it; the run starts at the drive's 3.48 kV and has none.)"""
    argv = [command, "paper_case_a", "--set", override] + (["--duration", "0.01"]
                                                          if command == "run" else [])
    code, lines, _ = run_cli(argv, capsys, monkeypatch, forbid_simulation=False)
    if command == "equilibrium" and override.startswith("device.mass"):
        # the rest state exists; whether the solver's force residual divided by
        # 1e-300 kg passes its check depends on the last bits of the other values
        assert code == 0 or (code == 2 and len(lines) == 1 and named in lines[0]), lines
        return
    assert code == 2, lines
    assert len(lines) == 1 and "no static equilibrium" in lines[0] and named in lines[0], lines


def test_run_streams_long_runs(tmp_path):
    """A valid 10^7 s run (the largest) starts streaming, not allocating:
    after 20 s of stepping its peak memory is that of a short run. (Its CSV,
    3.5 TB, is refused for want of disk space: tests/test_cli_matrix.py; the
    summary run streams the same chunks.)"""
    import subprocess
    import sys
    import time
    proc = subprocess.Popen([sys.executable, "-m", "mcdea_sim.cli", "run", "paper_case_a",
                             "--duration", "1e7"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ticks = os.sysconf("SC_CLK_TCK")
    try:
        cpu = 0.0
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and cpu < 20.0:
            time.sleep(0.5)
            assert proc.poll() is None, proc.stderr.read()
            fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            cpu = (int(fields[11]) + int(fields[12])) / ticks      # utime + stime
        status = Path(f"/proc/{proc.pid}/status").read_text()
    finally:
        proc.kill()
        proc.wait()
    peak_kb = int(next(line for line in status.splitlines() if line.startswith("VmHWM")).split()[1])
    assert cpu >= 20.0                   # it ran (startup is a few s of it)
    assert peak_kb < 600_000, peak_kb    # 1e10 samples held would be 570 GB


def test_chunked_run_is_one_run():
    """The streamed run's pieces are the samples of one run, bit for bit."""
    from mcdea_sim.studies import experiments
    scene = scenes.load("paper_case_a")
    whole = scene.simulator().run(0.3)
    pieces = experiments.Samples.concat(list(experiments.run_chunks(
        scene.simulator(), 0.3, chunk_samples=37, progress=lambda f: None)))
    assert len(pieces) == len(whole) > 0
    assert np.array_equal(pieces.data, whole.data)


def test_advance_refuses_a_time_that_is_not_finite():
    sim = scenes.load("paper_case_a").simulator()
    for bad in (math.nan, math.inf):
        with pytest.raises(ConfigError, match="finite"):
            sim.advance(bad)


def test_replay_and_recover_check_their_outputs_first(tmp_path, capsys, monkeypatch):
    import importlib

    from mcdea_sim.recording import reader
    recovery = importlib.import_module("mcdea_sim.recording.recover")   # the module, not the function
    recording = tmp_path / "r.mcap"
    assert run_cli(["run", "paper_case_a", "--duration", "0.05", "--record", recording], capsys,
                   monkeypatch, forbid_simulation=False)[0] == 0

    def refuse(*args, **kwargs):
        raise AssertionError("the recording was read before the output was checked")
    monkeypatch.setattr(reader, "read", refuse)   # replay imports it when it runs
    monkeypatch.setattr(recovery, "recover", refuse)   # as recover imports it
    for argv in (["replay", recording, "--out", tmp_path / "none" / "x.csv"],
                 ["replay", recording, "--out", tmp_path / "x.txt"],
                 ["recover", recording, tmp_path / "none" / "x.mcap"],
                 ["recover", recording, tmp_path / "none" / "bag"]):
        code, lines, _ = run_cli(argv, capsys, monkeypatch, forbid_simulation=False)
        assert code == 2 and len(lines) == 1 and str(argv[-1]) in lines[0], (argv, lines)


def test_bench_refuses_a_scene_without_a_reference(capsys, monkeypatch):
    code, lines, _ = run_cli(["bench", "accuracy", "--scene", "hard/magnets_collide", "--quick"],
                             capsys, monkeypatch, forbid_simulation=False)
    assert code == 2 and len(lines) == 1 and "reference solve" in lines[0], lines


# ---- one guard for every YAML file given as input: size, aliases, depth -------------
#: a file input of each command that reads one: (argv with FILE in its place, what it is)
FILE_INPUTS = [
    (["run", "FILE", "--duration", "0.01"], "scene"),
    (["calibrate", "FILE"], "targets"),
    (["campaign", "FILE", "--workers", "0", "--out", "OUT/c.zarr"], "campaign spec"),
]
HOSTILE_FILES = {
    "deep": lambda what: "[" * 100_000 + "]" * 100_000 + "\n",
    "deep in a field": lambda what: ("grid: {drive.freq: [20, 30]}\nscene: " if what == "campaign spec"
                                     else "effects: ") + "[" * 100_000 + "]" * 100_000 + "\n",
    "aliases": lambda what: ("grid: {drive.freq: [20, 30]}\n" if what == "campaign spec" else "")
    + alias_bomb(),
    "huge": lambda what: "#" * (scenes.MAX_SCENE_CHARS + 10) + "\n",
}


@pytest.mark.parametrize("kind", list(HOSTILE_FILES))
@pytest.mark.parametrize("argv, what", FILE_INPUTS, ids=[w for _, w in FILE_INPUTS])
def test_every_yaml_input_has_the_same_guard(tmp_path, capsys, argv, what, kind):
    """10^5 nested ``[`` in a target file was a RecursionError of 2996 lines:
    each file input now goes through ``scenes.read_yaml_file`` (size, then
    aliases and depth as it is composed): one line naming the file, exit 2."""
    from mcdea_sim import cli
    path = tmp_path / "hostile.yaml"
    path.write_text(HOSTILE_FILES[kind](what), encoding="utf-8")
    argv = [str(path) if a == "FILE" else a.replace("OUT", str(tmp_path)) for a in argv]
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("mcdea-sim: error: ") and str(path) in err[0], err
    if kind.startswith("deep"):
        assert f"at most {scenes.MAX_YAML_DEPTH} deep" in err[0], err
    assert not (tmp_path / "c.zarr").exists()


def test_a_scene_nested_as_deep_as_allowed_is_read():
    """The depth limit is on nesting only: MAX_YAML_DEPTH levels parse."""
    depth = scenes.MAX_YAML_DEPTH
    assert scenes.safe_yaml("[" * depth + "]" * depth) == eval("[" * depth + "]" * depth)
    with pytest.raises(ConfigError, match="nested more than"):
        scenes.safe_yaml("[" * (depth + 1) + "]" * (depth + 1))
