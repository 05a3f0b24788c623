"""Every subcommand against bad values, budgets, bad outputs and strict JSON.

* **Bad values**: each numeric option of each subcommand given ``nan``,
  ``inf``, ``-inf``, a negative, an absurd size and text: one line on
  stderr, exit code 2, no simulator built, bounded memory.
* **Budgets**: what a command would hold or do (grid points, workers,
  window x rate, settle time, segments, ensemble lanes) refused before the
  work, naming the limit and how to raise it; a Dask "scheduler" that is a
  silent TCP listener or an HTTP server on 127.0.0.1 refused, not waited for.
* **Outputs**: every writer into a read-only directory, a full one, a
  missing one, ``/proc`` and onto an existing output (without ``--force``):
  one line, exit code 2, nothing written; ``--force`` replaces.
  The read-only and full directories are real file systems where this
  process may mount them (root: a read-only tmpfs and a 64 kB tmpfs); else
  a directory without write permission (not read-only to root) and the
  full case skipped. A write that fails midway (the disk filling up
  meanwhile) is a file size limit (``RLIMIT_FSIZE``) in a subprocess.
* **Strict JSON**: every ``--json`` output parsed with ``parse_constant``
  refusing ``NaN`` and ``Infinity``, its ``status`` matching the exit code.

These are the 36 broken probes of the red-team run, as a matrix.
"""

from __future__ import annotations

import contextlib
import http.server
import json
import os
import socket
import subprocess
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import pytest

from mcdea_sim import checks, cli, scenes, status

BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "1e300", "abc"]


def refuse_constant(constant: str):
    raise ValueError(f"not strict JSON: {constant}")


def strict_json(text: str):
    return json.loads(text, parse_constant=refuse_constant)


def run_cli(argv, capsys, monkeypatch=None, forbid_simulation: bool = False):
    """``mcdea-sim`` in this process: (exit code, stdout, stderr lines, peak traced bytes)."""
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
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip().splitlines(), peak


def assert_refused(code, err, *names):
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("mcdea-sim: error: "), err
    for name in names:
        assert name in err[0], (name, err)


@pytest.fixture(scope="module", autouse=True)
def imported():
    """The libraries the commands import, imported before any memory is
    traced (the traced peak is the command's, not an import's)."""
    from mcdea_sim.studies import campaign, fit, orbits  # noqa: F401
    campaign.check_installed()
    import dask.array  # noqa: F401
    import distributed.comm  # noqa: F401
    import xarray  # noqa: F401


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short recording of ours (run --record), for fit, replay, recover, rerun-convert."""
    path = tmp_path_factory.mktemp("rec") / "r.mcap"
    assert cli.main(["run", "paper_case_a", "--duration", "0.1", "--record", str(path)]) == 0
    return path


# ---- bad values ---------------------------------------------------------------------------
ORBITS = ["orbits", "paper_case_a", "--from", "80", "--to", "81"]
CAMPAIGN = ["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2", "--workers", "0"]
#: (argv before the option, option, values refused)
NUMERIC_OPTIONS = [
    (["run", "paper_case_a"], "--duration", BAD_NUMBERS + ["0"]),
    (["sweep", "paper_case_a", "--from", "60", "--to", "66"], "--rate", BAD_NUMBERS + ["0"]),
    (["sweep", "paper_case_a", "--from", "60", "--to", "66"], "--sample-rate", BAD_NUMBERS + ["0"]),
    (["sweep", "paper_case_a", "--to", "66"], "--from", BAD_NUMBERS),
    (["sweep", "paper_case_a", "--from", "60"], "--to", BAD_NUMBERS),
    (["orbits", "paper_case_a", "--to", "81"], "--from", BAD_NUMBERS + ["0"]),
    (["orbits", "paper_case_a", "--from", "80"], "--to", BAD_NUMBERS + ["1e9"]),
    (ORBITS, "--step", BAD_NUMBERS + ["0", "2"]),
    (ORBITS, "--max-step", BAD_NUMBERS + ["0"]),
    (ORBITS, "--max-points", BAD_NUMBERS + ["0", "1.5", "1000000000"]),
    (ORBITS, "--settle", BAD_NUMBERS + ["1e9", "-5"]),
    (ORBITS, "--segments", BAD_NUMBERS + ["1000000", "2.5"]),
    (ORBITS, "--sweep-rate", BAD_NUMBERS),
    ([*ORBITS, "--follow", "fold", "--param2", "device.gap"], "--to2", BAD_NUMBERS),
    (CAMPAIGN, "--settle", BAD_NUMBERS),
    (CAMPAIGN, "--window", BAD_NUMBERS + ["0"]),
    (CAMPAIGN, "--sample-rate", BAD_NUMBERS + ["0"]),
    ([*CAMPAIGN, "--experiment", "sweep"], "--rate", BAD_NUMBERS + ["0"]),
    ([*CAMPAIGN, "--experiment", "sweep"], "--from", BAD_NUMBERS),
    ([*CAMPAIGN, "--experiment", "sweep"], "--to", BAD_NUMBERS),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2"], "--workers",
     BAD_NUMBERS + ["1.5", "100000"]),
    (CAMPAIGN, "--chunk", BAD_NUMBERS + ["0", "1e300"]),
]
CASES = [(before, option, value) for before, option, values in NUMERIC_OPTIONS for value in values]


@pytest.mark.parametrize("before, option, value", CASES,
                         ids=[f"{b[0]}{o}={v}" for b, o, v in CASES])
def test_a_bad_number_is_one_line_exit_2(tmp_path, capsys, monkeypatch, before, option, value):
    argv = [*before, f"{option}={value}"]
    if argv[0] == "campaign":
        argv += ["--out", tmp_path / "c.zarr"]
    code, out, err, peak = run_cli(argv, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, option)
    assert out == "" and peak < 50e6 and not (tmp_path / "c.zarr").exists()


@pytest.mark.parametrize("argv, named", [
    (["run", "paper_case_a", "--each", "device.gap=nan"], "device.gap"),
    (["replay", "REC", "--compare", "--tolerance=nan"], "--tolerance"),
    (["replay", "REC", "--compare", "--tolerance=-1"], "--tolerance"),
    (["fit", "REC", "--params", "device.gap", "--window", "nan:1"], "--window"),
    (["fit", "REC", "--params", "device.gap", "--bounds", "device.gap=nan:1"], "--bounds"),
    (["fit", "REC", "--params", "device.gap", "--bounds", "device.gap=1e-3:inf"], "--bounds"),
    (["fit", "--target-peaks", "nan,41,62,87", "--params", "device.gap"], "--target-peaks"),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:nan:3", "--workers", "0"], "--grid"),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:-1", "--workers", "0"], "--grid"),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2.5", "--workers", "0"], "--grid"),
    (["orbits", "paper_case_a", "--from", "80", "--to", "81", "--follow", "fold",
      "--param2", "device.nonsense", "--to2", "1"], "--param2 device.nonsense"),
    (["orbits", "paper_case_a", "--from", "80", "--to", "81", "--follow", "fold",
      "--param2", "device.gap", "--to2", "5"], "--to2"),
])
def test_other_bad_values_are_one_line_exit_2(tmp_path, capsys, monkeypatch, recording, argv, named):
    argv = [recording if a == "REC" else a for a in argv]
    if argv[0] == "campaign":
        argv += ["--out", tmp_path / "c.zarr"]
    code, _, err, peak = run_cli(argv, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, named)
    assert peak < 50e6


def test_a_bounds_message_shows_the_declared_range(capsys, recording):
    """An open lower end of 0 shows as 0, not as the nudged 1e-309."""
    code, _, err, _ = run_cli(["fit", recording, "--params", "device.gap", "--bounds",
                               "device.gap=-1:1"], capsys)
    assert_refused(code, err, "--bounds", "[0, 1]")
    assert "e-309" not in err[0]


# ---- budgets ---------------------------------------------------------------------------------
#: 30 values of each of five keys: 30^5 = 24.3 million lanes
EACH_VALUES = {key: [start * (1 + 0.001 * j) for j in range(30)] for key, start in
               (("device.gap", 1.35e-3), ("device.mass", 1.35e-3), ("device.thickness", 1e-4),
                ("effects.viscosity.eta", 550.0), ("effects.magnets.k", 2.5e-3))}
@pytest.mark.parametrize("argv, named", [
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:1000000000"], checks.POINTS_ENV),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:1000000000000"], checks.POINTS_ENV),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:1000", "--grid",
      "drive.I.ratio=0.1:1:1000", "--grid", "device.gap=0.001:0.002:1000"], checks.POINTS_ENV),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2", "--workers", "1000"],
     checks.MEMORY_ENV),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2", "--window", "2000",
      "--sample-rate", "1e5", "--workers", "0"], checks.MEMORY_ENV),
    (["run", "paper_case_a", *[a for key in ("device.gap", "device.mass", "device.thickness",
                                             "effects.viscosity.eta", "effects.magnets.k")
                               for a in ("--each", f"{key}=" + ",".join(
                                   f"{v:g}" for v in EACH_VALUES[key]))]],
     "--each"),
    (["run", "paper_case_a", "--duration", "1e6", "--out", "OUT/a.npz"], "samples"),
    (["orbits", "paper_case_a", "--from", "0.001", "--to", "80"], "steps per period"),
    (["orbits", "paper_case_a", "--from", "80", "--to", "81", "--sweep-rate", "1e-9",
      "--plot", "OUT/o.png"], "samples"),
])
def test_budgets_are_refused_before_the_work(tmp_path, capsys, monkeypatch, argv, named):
    argv = [str(a).replace("OUT", str(tmp_path)) for a in argv]
    if argv[0] == "campaign":
        argv += ["--out", tmp_path / "c.zarr"]
    code, _, err, peak = run_cli(argv, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, named)
    assert peak < 50e6, peak                  # refused before anything is allocated
    assert list(tmp_path.iterdir()) == []


def test_the_budgets_follow_their_environment_variables(tmp_path, capsys, monkeypatch):
    grid = ["campaign", "paper_case_b", "--grid", "drive.freq=20:140:11", "--workers", "0",
            "--out", tmp_path / "c.zarr"]
    monkeypatch.setenv(checks.POINTS_ENV, "10")
    code, _, err, _ = run_cli(grid, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, "11 points", "at most 10", checks.POINTS_ENV)
    monkeypatch.delenv(checks.POINTS_ENV)
    monkeypatch.setenv(checks.MEMORY_ENV, "1M")
    code, _, err, _ = run_cli(grid, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, "the memory budget is 1.05 MB", f"{checks.MEMORY_ENV}=1M")
    monkeypatch.setenv(checks.MEMORY_ENV, "lots")
    code, _, err, _ = run_cli(grid, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, checks.MEMORY_ENV)


def test_a_nested_grid_list_in_a_spec_is_one_line(tmp_path, capsys, monkeypatch):
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"scene: paper_case_b\ngrid:\n  drive.freq: [[20, 30], [40]]\n"
                    f"out: {tmp_path / 'n.zarr'}\nworkers: 0\n")
    code, _, err, _ = run_cli(["campaign", spec], capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, "grid.drive.freq", "a number or a word")
    assert not (tmp_path / "n.zarr").exists()


@contextlib.contextmanager
def silent_listener():
    """A TCP port on 127.0.0.1 that accepts connections and never answers."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(8)
    try:
        yield f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        sock.close()


@contextlib.contextmanager
def http_server():
    """An HTTP server on 127.0.0.1 (answers, but not as Dask)."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize("peer", [silent_listener, http_server], ids=["silent-tcp", "http"])
def test_a_scheduler_that_is_not_one_is_refused_not_waited_for(tmp_path, capsys, peer):
    """The documented 5 s: refused with the wait named, in well under the
    minutes it hung (the bound here is generous for a loaded machine)."""
    with peer() as address:
        started = time.monotonic()
        code, _, err, _ = run_cli(["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2",
                                   "--scheduler", address, "--out", tmp_path / "c.zarr"], capsys)
        waited = time.monotonic() - started
    assert_refused(code, err, "--scheduler", "no scheduler answered within 5 s")
    assert waited < 60, waited
    assert not (tmp_path / "c.zarr").exists()


# ---- outputs --------------------------------------------------------------------------------
def _mount_tmpfs(path: Path, options: str) -> bool:
    if os.geteuid() != 0:
        return False
    path.mkdir(exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True, check=False).returncode == 0


@pytest.fixture(scope="module")
def directories(tmp_path_factory):
    """``{"read-only": dir, "full": dir or None}``: real file systems where
    this process may mount them, else a directory without write permission
    (non-root) and no full one."""
    base = tmp_path_factory.mktemp("dirs")
    mounted = []
    ro, full = base / "ro", base / "full"
    if _mount_tmpfs(ro, "ro,size=64k"):
        mounted.append(ro)
    elif os.geteuid() != 0:
        ro.mkdir()
        ro.chmod(0o555)
    else:
        ro = None          # root cannot be kept out of a directory by its permissions
    if _mount_tmpfs(full, "size=64k"):
        mounted.append(full)
    else:
        full = None
    yield {"read-only": ro, "full": full}
    for path in mounted:
        subprocess.run(["umount", str(path)], check=False)


#: (argv with OUT for the output path, the option naming the output)
WRITERS = [
    (["run", "paper_case_a", "--duration", "2", "--out", "OUT/x.csv"], "--out"),
    (["run", "paper_case_a", "--duration", "2", "--out", "OUT/x.npz"], "--out"),
    (["run", "paper_case_a", "--duration", "2", "--rerun", "OUT/x.rrd"], "--rerun"),
    (["run", "paper_case_a", "--duration", "2", "--record", "OUT/x.mcap"], "--record"),
    (["run", "paper_case_a", "--duration", "2", "--record", "OUT/bag"], "--record"),
    (["run", "paper_case_a", "--duration", "2", "--each", "device.gap=0.0012,0.0013",
      "--out", "OUT/x.npz"], "--out"),
    (["sweep", "paper_case_a", "--from", "60", "--to", "66", "--out", "OUT/x.csv"], "--out"),
    (["sweep", "paper_case_a", "--from", "60", "--to", "66", "--rerun", "OUT/x.rrd"], "--rerun"),
    (["orbits", "paper_case_a", "--from", "80", "--to", "81", "--plot", "OUT/o.png"], "--plot"),
    (["orbits", "paper_case_a", "--from", "80", "--to", "81", "--rerun", "OUT/o.rrd"], "--rerun"),
    (["fit", "REC", "--params", "device.gap", "--plot", "OUT/f.png"], "--plot"),
    (["twin", "REC", "--params", "device.gap", "--rerun", "OUT/t.rrd"], "--rerun"),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2", "--workers", "0",
      "--out", "OUT/c.zarr"], "--out"),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2", "--workers", "0",
      "--out", "SCRATCH/c.zarr", "--rerun", "OUT/c.rrd"], "--rerun"),
    (["rerun-convert", "REC", "OUT/x.rrd"], "OUT.rrd"),
    (["replay", "REC", "--out", "OUT/x.csv"], "--out"),
    (["recover", "REC", "OUT/x.mcap"], "OUTPUT"),
]
WRITER_IDS = [f"{w[0][0]}{w[1]}{Path(w[0][-1]).suffix or '-bag'}" for w in WRITERS]
#: writers that append to an existing file (reused, so not refused when it exists)
APPENDING_WRITERS = [
    (["calibrate", "paper", "--only", "peak_1", "--cache", "OUT/x.jsonl"], "--cache"),
]
APPENDING_IDS = [f"{w[0][0]}{w[1]}" for w in APPENDING_WRITERS]


def _writer_argv(argv, out_dir: Path, scratch: Path, recording: Path) -> list[str]:
    return [str(recording) if a == "REC" else
            a.replace("OUT", str(out_dir)).replace("SCRATCH", str(scratch)) for a in argv]


def _entries(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir()) if directory.is_dir() else []


@pytest.mark.parametrize("where", ["read-only", "full", "missing", "proc"])
@pytest.mark.parametrize("argv, option", WRITERS + APPENDING_WRITERS,
                         ids=WRITER_IDS + APPENDING_IDS)
def test_a_writer_that_cannot_write_is_refused_before_the_work(tmp_path, capsys, monkeypatch,
                                                               directories, recording, where,
                                                               argv, option):
    if where in directories:
        out_dir = directories[where]
        if out_dir is None:
            pytest.skip(f"no {where} file system here (mounting a tmpfs needs root)")
    else:
        out_dir = {"missing": tmp_path / "no" / "such", "proc": Path("/proc")}[where]
    before = _entries(out_dir) if where != "proc" else []
    argv = _writer_argv(argv, out_dir, tmp_path, recording)
    code, _, err, _ = run_cli(argv, capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, option)
    if where != "proc":                                      # (its entries come and go)
        assert _entries(out_dir) == before                   # nothing left, not even hidden
    assert not (tmp_path / "no").exists()                    # no directory made
    assert not (tmp_path / "c.zarr").exists()


@pytest.mark.parametrize("argv, option", WRITERS, ids=WRITER_IDS)
def test_an_existing_output_is_kept_unless_force(tmp_path, capsys, monkeypatch, recording, argv,
                                                 option):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    argv = _writer_argv(argv, out_dir, tmp_path, recording)
    target = Path(next(a for a in argv if a.startswith(str(out_dir))))
    if target.suffix in (".zarr", ""):
        target.mkdir()
        (target / "kept").write_text("old")
        marker = target / "kept"
    else:
        target.write_text("old")
        marker = target
    code, _, err, _ = run_cli(argv, capsys, monkeypatch, forbid_simulation=True)
    assert code == 2 and len(err) == 1, err
    assert marker.read_text() == "old"


@pytest.mark.parametrize("argv", [
    ["run", "paper_case_a", "--duration", "0.1", "--out", "OUT"],
    ["run", "paper_case_a", "--duration", "0.1", "--record", "OUT"],
], ids=["csv", "mcap"])
def test_force_replaces_an_existing_output(tmp_path, capsys, argv):
    suffix = {"--out": ".csv", "--rerun": ".rrd", "--record": ".mcap"}[argv[-2]]
    target = tmp_path / f"x{suffix}"
    target.write_text("old")
    argv = [str(target) if a == "OUT" else a for a in argv]
    code, _, err, _ = run_cli([*argv, "--force"], capsys)
    assert code == 0, err
    assert target.stat().st_size > 100 and target.read_bytes()[:3] != b"old"
    assert _entries(tmp_path) == [target.name]               # no temporary file left


@pytest.mark.parametrize("argv", [
    ["run", "paper_case_a", "--duration", "2", "--out", "OUT/x.csv"],
    ["run", "paper_case_a", "--duration", "2", "--out", "OUT/x.npz"],
    ["run", "paper_case_a", "--duration", "2", "--rerun", "OUT/x.rrd"],
    ["sweep", "paper_case_a", "--from", "60", "--to", "66", "--out", "OUT/x.csv"],
], ids=["csv", "npz", "rrd", "sweep-csv"])
def test_a_write_that_fails_midway_leaves_nothing(tmp_path, argv):
    """The disk fills up while the output is written (a 100 kB file size
    limit in a subprocess: EFBIG where a full disk gives ENOSPC): one line,
    exit code 2, no partial file."""
    def limit():
        import resource
        import signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", *argv], capture_output=True,
                          text=True, check=False, timeout=300, preexec_fn=limit)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "writing failed" in lines[0] and "nothing written" in lines[0], lines
    assert _entries(tmp_path) == []


# ---- strict JSON, status and exit code of every result ---------------------------------------
def _check_status(report: dict, code: int, command: str) -> None:
    st = report["status"]
    assert st["exit_code"] == code and st["ok"] == (code == 0), (command, st, code)
    assert all(p["kind"] in status.KINDS for p in st["problems"]), st


@pytest.mark.parametrize("argv, code", [
    (["equilibrium", "paper_case_a"], 0),
    (["run", "paper_case_a", "--duration", "0.05"], 0),
    (["run", "hard/magnets_collide", "--duration", "0.3"], 3),          # a step failed
    (["run", "hard/step_too_large", "--duration", "0.05"], 3),          # a guard split the step
    (["run", "hard/magnets_contact", "--duration", "0.05"], 0),         # the contact effect's events
    (["run", "paper_case_a", "--duration", "0.05", "--each", "device.gap=0.0012,0.0013"], 0),
    (["sweep", "paper_case_a", "--from", "60", "--to", "62", "--rate", "4", "--both-directions"], 0),
    (["orbits", "paper_case_a", "--from", "80", "--to", "81", "--max-points", "3"], 3),
    (["campaign", "paper_case_b", "--grid", "drive.freq=20:140:2", "--workers", "0",
      "--settle", "0.1", "--window", "0.1", "--out", "OUT/c.zarr"], 0),
    (["campaign", "paper_case_b", "--grid", "device.prestretch=1.5,10", "--workers", "0",
      "--settle", "0.1", "--window", "0.1", "--out", "OUT/c.zarr"], 3),  # a point failed
    (["fit", "REC", "--params", "device.gap"], 0),
    (["twin", "REC", "--params", "device.gap"], 0),
    (["replay", "REC", "--compare"], 0),
    (["recover", "REC", "OUT/rec.mcap"], 0),
], ids=lambda v: " ".join(map(str, v))[:60] if isinstance(v, list) else str(v))
def test_every_json_output_is_strict_and_says_its_status(tmp_path, capsys, recording, argv, code):
    argv = [str(recording) if a == "REC" else a.replace("OUT", str(tmp_path)) for a in argv]
    got, out, err, _ = run_cli([*argv, "--json"], capsys)
    assert got == code, err
    report = strict_json(out)
    if argv[0] in ("run", "sweep", "orbits", "campaign", "fit", "twin"):
        _check_status(report, code, argv[0])
        warnings = [line for line in err if ": warning: " in line]
        assert len(warnings) == len(report["status"]["problems"]), err
    if "hard/magnets_collide" in argv:
        assert [p["kind"] for p in report["status"]["problems"]] == ["step_failed"]


def test_the_exit_code_table_of_the_docs_is_the_code():
    """docs/cli.md's tables list every exit code and every problem kind there is."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text()
    rows = [line.split("|")[1].strip() for line in text.splitlines() if line.startswith("| ")]
    codes = {int(r) for r in rows if r.isdigit()}
    assert codes == set(status.EXIT_CODES), codes
    kinds = {r.strip("`") for r in rows if r.startswith("`")}
    assert set(status.KINDS) <= kinds, set(status.KINDS) - kinds


def test_a_campaign_whose_store_cannot_be_written_is_one_line(tmp_path):
    """The store's disk fills up as the store is made (a 2 kB file size
    limit; its consolidated metadata is 8 kB): one line, exit code 2, and
    the half-made store removed. (Later, each chunk file is written whole:
    the chunks finished stay, the same command again computes the rest.)"""
    def apply():
        import resource
        import signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_000, 2_000))
    out = tmp_path / "c.zarr"
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "campaign", "paper_case_b",
                           "--grid", "drive.freq=20:140:4", "--workers", "0", "--settle", "0.05",
                           "--window", "0.05", "--out", str(out)],
                          capture_output=True, text=True, check=False, timeout=300,
                          preexec_fn=apply)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "writing failed (File too large); nothing written" in lines[0], lines
    assert _entries(tmp_path) == []


# ---- a closed pipe ---------------------------------------------------------------------
def _closed_pipe_run(argv, timeout=300):
    """``mcdea-sim ARGV`` with its stdout a pipe already closed at the reading end
    (``| head -c 0``, deterministic): (exit code, stderr)."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", *argv], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, check=False, timeout=timeout)
    finally:
        os.close(write_end)
    return proc.returncode, proc.stderr


@pytest.mark.parametrize("argv", [
    ["scenes"],
    ["orbits", "paper_case_a", "--from", "80", "--to", "81", "--max-points", "3", "--json"],
], ids=lambda argv: " ".join(argv)[:40])
def test_a_closed_pipe_is_the_conventional_exit_without_a_traceback(argv):
    """``mcdea-sim scenes | head -c 20``: no BrokenPipeError traceback, exit code 141
    (128 + SIGPIPE, the shell's code of a writer whose reader went away); the
    warnings a command prints on stderr (still open) stay."""
    code, err = _closed_pipe_run(argv)
    assert code == status.EXIT_PIPE_CLOSED == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err, err



# ---- look-alike recordings: the shared reader of fit and twin ---------------------------
def _look_alike(path: Path, topics: dict) -> Path:
    """An MCAP of ROS 2 CDR messages, ``topic -> (type name, its definition, payload)``
    (200 messages a topic): types whose names are right and definitions are not."""
    from mcap.writer import Writer
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="look-alike")
        channels = {}
        for topic, (name, text, payload) in topics.items():
            sid = w.register_schema(name=name, encoding="ros2msg", data=text.encode())
            channels[topic] = (w.register_channel(topic=topic, message_encoding="cdr",
                                                  schema_id=sid), payload)
        for k in range(200):
            for cid, payload in channels.values():
                w.add_message(cid, log_time=k * 1_000_000, publish_time=k * 1_000_000,
                              data=b"\x00\x01\x00\x00" + payload)
        w.finish()
    return path


SHORT_RANGE = ("sensor_msgs/msg/Range", "float32 range", b"\x8f\xc2\xf5\x3c")
TEXT_RANGE = ("sensor_msgs/msg/Range", ("std_msgs/Header header\nstring range\n"
              "================================================================================\n"
              "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
              "================================================================================\n"
              "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"),
              b"\x00" * 8 + b"\x01\x00\x00\x00\x00\x00\x00\x00" + b"\x02\x00\x00\x00a\x00")
FLOAT32 = ("std_msgs/msg/Float32", "float32 data", b"\x8f\xc2\xf5\x3c")
LOOK_ALIKES = {
    "short definitions": ({"/laser_I/range": SHORT_RANGE, "/laser_II/range": SHORT_RANGE},
                          ["/laser_I/range", "definition of sensor_msgs/msg/Range",
                           "header.stamp.sec"]),
    "a field of another type": ({"/laser_I/range": TEXT_RANGE, "/laser_II/range": TEXT_RANGE},
                                ["/laser_I/range", "range: a str"]),
    "wrong types on our names": ({"/laser_I/range": FLOAT32, "/laser_II/range": FLOAT32},
                                 ["/laser_I/range has type std_msgs/msg/Float32",
                                  "needs sensor_msgs/msg/Range"]),
    "only other topics": ({"/gauge/strain": FLOAT32},
                          ["topics in the file: /gauge/strain (std_msgs/msg/Float32)"]),
}


@pytest.mark.parametrize("command", ["fit", "twin"])
@pytest.mark.parametrize("kind", list(LOOK_ALIKES))
def test_a_look_alike_recording_is_one_line(tmp_path, capsys, command, kind):
    """A recording whose channels carry the right type names but not their
    definitions was ``AttributeError: 'Range' object has no attribute
    'header'`` in fit and twin (20 lines, exit 1); a file of wrong-type
    topics only was "topics in the file: none"."""
    topics, needles = LOOK_ALIKES[kind]
    path = _look_alike(tmp_path / "look-alike.mcap", topics)
    code, _out, err, _ = run_cli([command, path, "--scene", "paper_case_a", "--params",
                                 "device.gap"], capsys)
    assert_refused(code, err, *needles)


def test_target_peaks_outside_the_fitted_sweep_are_refused(capsys, monkeypatch):
    """``fit --target-peaks 1e9,...`` was fitted (exit 3): a peak the sweep cannot reach."""
    code, _out, err, _ = run_cli(["fit", "--target-peaks", "1e9,41.8,62.3,87", "--params",
                                 "device.gap"], capsys, monkeypatch, forbid_simulation=True)
    assert_refused(code, err, "--target-peaks", "allowed (0, 120] Hz")


def test_a_number_without_bounds_does_not_read_out_of_range_of_minus_inf_to_inf():
    from mcdea_sim.params import ConfigError, check_number
    meta = {"unit": "m", "doc": "a length", "low": None, "high": None, "low_open": False,
            "high_open": False, "choices": None}
    with pytest.raises(ConfigError) as info:
        check_number("x", float("nan"), meta)
    assert str(info.value) == "x = nan is not a finite number: allowed any finite number m (a length)"


def test_campaign_rerun_of_a_one_dimensional_grid_is_a_map_without_a_warning(tmp_path):
    """``campaign --rerun`` on a 1-D grid printed a two-line RerunWarning
    ("Expected 3 channels for RGB; got 1 channels"): Rerun dropped the map's
    one row. Now it is one row of pixels, and nothing on stderr."""
    out, rrd = tmp_path / "c.zarr", tmp_path / "c.rrd"
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "campaign",
                           "paper_case_b", "--grid", "drive.freq=20:140:3", "--workers", "0",
                           "--settle", "0.05", "--window", "0.05", "--out", str(out),
                           "--rerun", str(rrd)],
                          capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == "", proc.stderr
    from rrd import Rrd
    image = Rrd(rrd).table("/campaign/map", "campaign")
    fmt = image["/campaign/map:Image:format"].to_pylist()[0][0]
    assert (fmt["width"], fmt["height"]) == (3, 1), fmt
    assert len(image["/campaign/map:Image:buffer"].to_pylist()[0][0]) == 3 * 3   # RGB


# ---- a writer killed before it finished ------------------------------------------------------
def test_a_killed_record_leaves_a_partial_file_the_next_command_removes_and_names(tmp_path):
    """A SIGKILLed ``run --record`` cannot remove its hidden ``.NAME.partial-PID.mcap``
    (125 MB in the probe, never cleaned or mentioned): the next command writing
    into that directory removes the temporary files of processes that are
    gone, one line each naming it; a live process's is left alone."""
    import signal
    target = tmp_path / "x.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "mcdea_sim.cli", "run", "paper_case_a",
                             "--duration", "600", "--record", str(target)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = tmp_path / f".x.partial-{proc.pid}.mcap"
    try:
        deadline = time.monotonic() + 120
        while not (partial.exists() and partial.stat().st_size > 0):
            assert proc.poll() is None and time.monotonic() < deadline, "no partial file written"
            time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert partial.exists()
    live = tmp_path / f".y.partial-{os.getpid()}.csv"        # this process's: alive
    live.write_text("in progress")
    other = tmp_path / "notes.partial-1.txt"                 # not a name of ours
    other.write_text("mine")
    done = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "run", "paper_case_a",
                           "--duration", "0.05", "--out", str(tmp_path / "z.csv")],
                          capture_output=True, text=True, check=False, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(partial) in lines[0] and str(proc.pid) in lines[0], lines
    assert lines[0].startswith("mcdea-sim: removed "), lines
    assert not partial.exists() and live.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, "z.csv"])


# ---- Ctrl-C on a campaign of worker processes ---------------------------------------------
def test_ctrl_c_on_a_campaign_is_one_line_and_leaves_no_process(tmp_path):
    """SIGINT to the process group (Ctrl-C at a terminal) while Dask workers
    compute: exit 130 and the one "chunks finished" line; the workers died
    of it with 4 Dask tracebacks (63 lines) and a child process was still
    there a second later."""
    import signal
    out = tmp_path / "c.zarr"
    proc = subprocess.Popen([sys.executable, "-m", "mcdea_sim.cli", "campaign", "paper_case_b",
                             "--grid", "drive.freq=20:140:400", "--workers", "2", "--settle", "1",
                             "--window", "1", "--chunk", "4", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not (out / "amplitude").is_dir() or len(list((out / "amplitude").iterdir())) < 3:
            assert proc.poll() is None and time.monotonic() < deadline, "no chunk stored"
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        time.sleep(1.0)
        left = subprocess.run(["ps", "-o", "pid=,stat=,cmd=", "-g", str(proc.pid)],
                              capture_output=True, text=True, check=False).stdout.strip()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "the chunks finished are in" in lines[0], err
    assert left == "", left                      # no worker, no resource tracker, no zombie
