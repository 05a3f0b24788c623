"""``mcdea-sim twin`` follows the rules of every command (docs/cli.md).

* **Bounded input**: ``--walk``, ``--spread``, ``--rate``, ``--noise`` and
  every ``--twin FIELD=VALUE`` setting out of its range is one line naming
  the option and what is allowed, exit code 2, before any member is built.
* **A result that is not one**: a twin that ends in WARN or ERROR, or
  assimilated no reading, exits 3 with one warning line and the JSON's
  ``status`` (the shape of fit's and calibrate's).
* **Recordings that are not**: a file that is not MCAP, an empty one, one of
  our topic and type names with payloads that do not decode, a bag
  directory without readings: one line, exit 2, the same line as ``fit``
  gives (one reader serves both).
* **--scene on a recording of ours** says what it replaced, in one line.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcdea_sim import cli, scenes, status
from mcdea_sim.integrators.lanes import default_threads
from mcdea_sim.studies.twin import TwinSettings, parse_per_key

#: laser noise of the recordings, m
NOISE = 2e-6


def refuse_constant(constant: str):
    raise ValueError(f"not strict JSON: {constant}")


def run_cli(capsys, *argv, monkeypatch=None):
    """``mcdea-sim twin ARGV`` in this process: (exit code, stdout, stderr lines);
    with ``monkeypatch``, building a simulator (a member) fails the test."""
    if monkeypatch is not None:
        def refuse(*args, **kwargs):
            raise AssertionError("a simulator was built for a bad input")
        monkeypatch.setattr(scenes.Scene, "simulator", refuse)
    capsys.readouterr()
    code = cli.main(["twin", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


def assert_refused(code, out, err, *needles):
    assert code == 2, err
    assert out == ""
    assert len(err) == 1 and err[0].startswith("mcdea-sim: error: "), err
    assert not any("Traceback" in line for line in err), err
    for needle in needles:
        assert needle in err[0], (needle, err)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """3 s of case (a), ours, with 2 um of laser noise."""
    path = tmp_path_factory.mktemp("twin_cli") / "dev.mcap"
    assert cli.main(["run", "paper_case_a", "--duration", "3", "--set",
                     f"sensor.noise_std={NOISE}", "--record", str(path)]) == 0
    return path


# ---- bounded input --------------------------------------------------------------------------
#: (option, value, what the one line must say)
BOUNDED = [
    *[("--walk", f"device.gap={v}", ["--walk device.gap", "[0, 1] 1/sqrt(s)"])
      for v in ("1e300", "2", "-0.1", "nan", "inf", "wide")],
    *[("--spread", f"device.gap={v}", ["--spread device.gap", "(0, 1]"])
      for v in ("1e9", "1.5", "0", "-0.1", "nan")],
    *[("--rate", v, ["--rate", "[1, 1e+06] Hz"])
      for v in ("0", "0.5", "-5", "nan", "inf", "1e300", "fast")],
    *[("--noise", v, ["--noise", "[0, 0.01] m"]) for v in ("-1", "nan", "0.02", "1e3")],
]


@pytest.mark.parametrize("option, value, needles", BOUNDED,
                         ids=[f"{o}={v}" for o, v, _ in BOUNDED])
def test_an_option_out_of_its_range_is_one_line(capsys, monkeypatch, recording, option, value,
                                                needles):
    """``--walk device.gap=1e300``, ``--spread device.gap=1e9`` and ``--rate 0``
    (which took every reading, undocumented) were accepted."""
    code, out, err = run_cli(capsys, recording, "--params", "device.gap", option, value,
                             monkeypatch=monkeypatch)
    assert_refused(code, out, err, *needles)


def _twin_cases():
    """``(FIELD=VALUE, what the line must say)``: each numeric setting just
    outside each end of its range and not a number; the text settings a
    word they do not take."""
    cases = []
    for f in dataclasses.fields(TwinSettings):
        meta = f.metadata
        if meta.get("choices"):
            cases.append((f"{f.name}=rk4", ["--twin.method", "allowed values are auto, taylor"]))
        elif meta.get("unit") is None:
            cases.append((f"{f.name}=maybe", [f"--twin.{f.name}", "allowed values are true, false"]))
        else:
            low, high = meta["low"], meta["high"]
            assert low is not None and high is not None, f"twin.{f.name} has no range"
            below = low if meta["low_open"] else low - max(1.0, abs(low))
            allowed = (f"{'(' if meta['low_open'] else '['}{low:g}, {high:g}"
                       f"{')' if meta['high_open'] else ']'}")
            for value in (high * 10 + 1, below, "nan"):
                cases.append((f"{f.name}={value}", [f"--twin.{f.name} = ", allowed]))
    return cases


TWIN_CASES = _twin_cases()


@pytest.mark.parametrize("item, needles", TWIN_CASES, ids=[c[0] for c in TWIN_CASES])
def test_every_twin_setting_out_of_its_range_is_one_line(capsys, monkeypatch, recording, item,
                                                         needles):
    code, out, err = run_cli(capsys, recording, "--params", "device.gap", "--twin", item,
                             monkeypatch=monkeypatch)
    assert_refused(code, out, err, *needles)


def test_threads_are_at_most_the_cores_this_process_may_use(capsys, monkeypatch, recording):
    """``--twin threads=1000`` was accepted on a 2-core machine."""
    cores = default_threads()
    assert TwinSettings.from_mapping({"threads": cores}).threads == cores
    for threads in (cores + 1, 1000):
        code, out, err = run_cli(capsys, recording, "--params", "device.gap", "--twin",
                                 f"threads={threads}", monkeypatch=monkeypatch)
        assert_refused(code, out, err, f"--twin.threads = {threads} ", f"allowed [0, {cores}]")


def test_the_ends_of_the_ranges_are_taken():
    keys = ["device.gap"]
    assert parse_per_key(["device.gap=1"], keys, "--walk") == {"device.gap": 1.0}
    assert parse_per_key(["device.gap=0"], keys, "--walk") == {"device.gap": 0.0}
    assert parse_per_key(["device.gap=1"], keys, "--spread") == {"device.gap": 1.0}
    assert TwinSettings.from_mapping({"walk": 1.0, "spread": 1.0}).walk == 1.0


def test_a_bad_rate_is_refused_by_the_real_command_line(recording):
    """The installed entry point, in its own process: one line, exit 2."""
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "twin", str(recording),
                           "--params", "device.gap", "--rate", "0"],
                          capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "--rate" in lines[0] and "allowed [1, 1e+06] Hz" in lines[0], lines


# ---- a result that is not one ---------------------------------------------------------------
def _report(out: str) -> dict:
    return json.loads(out, parse_constant=refuse_constant)


def test_a_twin_that_follows_is_exit_0_with_an_ok_status(capsys, recording):
    code, out, err = run_cli(capsys, recording, "--params", "device.gap", "--json")
    assert code == 0 and err == [], err
    report = _report(out)
    assert report["level"] == "OK"
    assert report["status"] == {"ok": True, "exit_code": 0, "problems": []}


@pytest.mark.parametrize("eta, level, kind", [(430.0, "WARN", "health_warn"),
                                             (2000.0, "ERROR", "health_error")])
def test_a_final_warn_or_error_is_exit_3_with_a_status(capsys, recording, eta, level, kind):
    """The viscosity is not estimated and set off the recording's 420 Pa s:
    the device does not match its twin (a little: WARN; far: ERROR, lost).
    Exit 0 (WARN) and 1 (ERROR) said nothing on stderr and had no status."""
    argv = [recording, "--params", "device.gap", "--set", f"effects.viscosity.eta={eta}"]
    code, out, err = run_cli(capsys, *argv, "--json")
    assert code == status.EXIT_NOT_A_RESULT == 3, err
    report = _report(out)
    assert report["level"] == level
    problems = report["status"]["problems"]
    assert report["status"]["ok"] is False and report["status"]["exit_code"] == 3
    assert [p["kind"] for p in problems] == [kind] and kind in status.KINDS
    assert problems[0]["message"].startswith(f"the twin ended in {level} at t = 2.950 s: ")
    assert report["message"] in problems[0]["message"]
    assert err == [f"mcdea-sim twin: warning: {problems[0]['message']}"]
    # the same without --json: the report on stdout, the warning on stderr
    code, out, err = run_cli(capsys, *argv)
    assert code == 3 and f"status {level}: " in out
    assert len(err) == 1 and err[0].startswith(f"mcdea-sim twin: warning: the twin ended in {level}")


def test_nothing_assimilated_is_exit_3_with_a_status(tmp_path, capsys):
    """A foreign bag whose readings all lie beyond the sensor's range (5 cm;
    it measures 2 to 4 cm): every one is dropped, nothing is estimated."""
    import fit_data
    t = np.arange(0.0, 1.5, 1e-3)
    path = tmp_path / "far.mcap"
    fit_data.write_foreign_bag(path, [t, t], [np.full_like(t, 0.05)] * 2, fit_data.STEP_COMMANDS)
    code, out, err = run_cli(capsys, path, "--params", "device.gap", "--scene", "paper_case_a",
                             "--json")
    assert code == 3, err
    report = _report(out)
    assert report["counts"]["readings_used"] == 0
    received = report["counts"]["readings_received"]
    assert received > 2000 and report["counts"]["readings_out_of_range"] == received
    assert [p["kind"] for p in report["status"]["problems"]] == ["nothing_assimilated"]
    # a foreign recording's --scene replaces nothing: no line says it did
    want = (f"mcdea-sim twin: warning: no reading could be assimilated: of {received} "
            f"received, {received} out of the sensor's range, 0 not finite, 0 late; nothing "
            "was estimated")
    assert err == [want], err


# ---- --scene on a recording of ours ------------------------------------------------------------
def test_scene_on_a_recording_of_ours_says_what_it_replaced(capsys, recording):
    """Only the device and effect values of the given scene replace the
    recorded ones (as in fit): one line says which, and it is no warning."""
    code, out, err = run_cli(capsys, recording, "--params", "device.gap", "--scene",
                             "published_g1.35/paper_case_a", "--set", "device.mass=0.00141",
                             "--set", "effects.viscosity.eta=420", "--json")
    assert code == 0, err
    assert len(err) == 1 and ": warning: " not in err[0], err
    assert err[0].startswith(f"mcdea-sim twin: {recording} is a recording of mcdea-sim (scene "
                             "paper_case_a): --scene published_g1.35/paper_case_a replaces its "
                             "device and effect parameters (device.gap 0.00111 -> 0.00135); "
                             "the recording's drive, 0 commands, integrator "), err
    assert err[0].endswith(" and sensor are kept"), err
    estimate = _report(out)["estimates"]["device.gap"]
    assert estimate["start"] == 1.35e-3 and estimate["true"] == 1.11e-3


# ---- recordings that are not ------------------------------------------------------------------
RANGE_PAYLOAD = b"\x00\x01\x00\x00" + b"\x01\x02"      # a CDR header and 2 bytes of a Range


def _mcap(path: Path, messages: bytes | None, metadata: dict | None = None,
          topics=("/laser_I/range", "/laser_II/range")) -> Path:
    """An MCAP of ROS 2 ``sensor_msgs/msg/Range`` channels of the full
    definition whose messages are ``messages`` (None: no channel at all),
    with ``metadata`` records."""
    import fit_data
    from mcap.writer import Writer
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="look-alike")
        if messages is not None:
            sid = w.register_schema(name="sensor_msgs/msg/Range", encoding="ros2msg",
                                    data=fit_data.RANGE_DEF.encode())
            channels = [w.register_channel(topic=t, message_encoding="cdr", schema_id=sid)
                        for t in topics]
            for k in range(4000):
                for cid in channels:
                    w.add_message(cid, log_time=k * 500_000, publish_time=k * 500_000,
                                  data=messages)
        for name, record in (metadata or {}).items():
            w.add_metadata(name, record)
        w.finish()
    return path


def _ours_metadata(recording: Path) -> dict:
    from mcap.reader import make_reader
    with open(recording, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def _bag_without_readings(path: Path) -> Path:
    path.mkdir()
    _mcap(path / "bag_0.mcap", None)
    (path / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n"
                                        "  storage_identifier: mcap\n"
                                        "  relative_file_paths: [bag_0.mcap]\n")
    return path


def _file(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _empty_directory(path: Path) -> Path:
    path.mkdir()
    return path


#: name -> (how to make it from (directory, our recording), what the one line says)
NOT_RECORDINGS = {
    "text": (lambda d, r: _file(d / "x.mcap", b"not a recording\n"),
             ["not a readable MCAP recording", "bad magic"]),
    "an empty file": (lambda d, r: _file(d / "x.mcap", b""),
                      ["not a readable MCAP recording", "empty file"]),
    "ours, cut short": (lambda d, r: _file(d / "x.mcap", r.read_bytes()[:3000]),
                        ["not a readable MCAP recording", "mcdea-sim recover"]),
    "an MCAP of nothing": (lambda d, r: _mcap(d / "x.mcap", None),
                           ["no sensor_msgs/msg/Range readings", "topics in the file: none"]),
    "readings that do not decode": (lambda d, r: _mcap(d / "x.mcap", RANGE_PAYLOAD),
                                    ["not a readable ROS 2 MCAP recording"]),
    "bytes that are not CDR": (lambda d, r: _mcap(d / "x.mcap", b"\xff" * 40),
                               ["not a readable ROS 2 MCAP recording"]),
    "ours, readings that do not decode": (
        lambda d, r: _mcap(d / "x.mcap", RANGE_PAYLOAD, _ours_metadata(r)),
        ["a reading does not decode as a sensor_msgs/msg/Range"]),
    "ours, no readings": (lambda d, r: _mcap(d / "x.mcap", None, _ours_metadata(r)),
                          ["no sensor_msgs/msg/Range readings on /laser_I/range"]),
    "a bag directory without readings": (lambda d, r: _bag_without_readings(d / "bag"),
                                         ["bag_0.mcap: no sensor_msgs/msg/Range readings"]),
    "an empty directory": (lambda d, r: _empty_directory(d / "bag"),
                           ["a bag directory needs metadata.yaml or exactly one .mcap file"]),
}


@pytest.mark.parametrize("kind", list(NOT_RECORDINGS))
def test_a_recording_that_is_not_one_is_the_line_fit_gives(tmp_path, capsys, monkeypatch,
                                                           recording, kind):
    make, needles = NOT_RECORDINGS[kind]
    path = make(tmp_path, recording)
    assert Path(path).exists()
    code, out, err = run_cli(capsys, path, "--params", "device.gap", "--scene", "paper_case_a",
                             monkeypatch=monkeypatch)
    assert_refused(code, out, err, *needles)
    capsys.readouterr()
    fit_code = cli.main(["fit", str(path), "--params", "device.gap", "--scene", "paper_case_a"])
    assert (fit_code, capsys.readouterr().err.splitlines()) == (code, err)


def test_a_directory_of_a_recording_is_read_as_the_file(tmp_path, capsys, recording):
    """The positive case of the bag directory above: the same readings."""
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(recording, bag / "bag_0.mcap")
    code, out, err = run_cli(capsys, bag, "--params", "device.gap", "--json")
    assert code == 0, err
    code, direct, err = run_cli(capsys, recording, "--params", "device.gap", "--json")
    assert code == 0, err
    assert _report(out)["estimates"] == _report(direct)["estimates"]


# ---- the documented ranges are the code's -----------------------------------------------------
def test_the_settings_table_of_the_docs_gives_each_settings_range():
    """docs/twin.md's table of filter settings: every setting is in it, and
    its "allowed" column is the range the setting is checked against."""
    import re
    text = (Path(__file__).resolve().parents[1] / "docs" / "twin.md").read_text()
    table = text[text.index("| setting | default | allowed | meaning |"):]
    rows = [line.split(" | ") for line in table.splitlines()[2:] if line.startswith("| `")]
    allowed = {}
    for cells in rows:
        names = re.findall(r"`(\w+)`", cells[0])
        ranges = re.findall(r"[\[(][-\d.e+]+, [-\d.e+]+[\])]|\d+ \.\. (?:2\^32 - 1|\d+|the cores "
                            r"this process may use)|`\w+`(?:, `\w+`)*|true, false", cells[2])
        ranges = ranges * len(names) if len(ranges) == 1 else ranges
        assert len(ranges) == len(names), cells
        allowed.update(zip(names, ranges))
    fields = {f.name: f for f in dataclasses.fields(TwinSettings)}
    assert sorted(allowed) == sorted(fields)
    for name, f in fields.items():
        meta = f.metadata
        if meta.get("choices"):
            want = ", ".join(f"`{c}`" for c in meta["choices"])
        elif meta.get("unit") is None:
            want = "true, false"
        elif name == "threads":
            want = "0 .. the cores this process may use"
            assert meta["high"] == default_threads()
        elif name == "seed":
            want = "0 .. 2^32 - 1"
            assert (meta["low"], meta["high"]) == (0, 2 ** 32 - 1)
        elif f.type == "int":
            want = f"{meta['low']} .. {meta['high']}"
        else:
            left, low, high, right = re.fullmatch(r"([\[(])(.+), (.+)([\])])", allowed[name]).groups()
            assert (left == "(", float(low), float(high), right == ")") == (
                meta["low_open"], meta["low"], meta["high"], meta["high_open"]), (name, allowed[name])
            continue
        assert allowed[name] == want, (name, allowed[name], want)
