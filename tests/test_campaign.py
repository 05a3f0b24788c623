"""Parameter campaigns (``mcdea-sim campaign``, ``mcdea_sim.studies.campaign``).

- a point's results are those of the scene run alone with its values and
  analysed with ``analysis`` (steady) or of ``experiments.sweep`` (sweep);
- a real LocalCluster with two worker processes, and a real ``dask
  scheduler`` with two ``dask worker`` processes on 127.0.0.1, give bit for
  bit the Dataset of a run in this process without Dask (read back with
  xarray);
- a worker SIGKILLed in the middle: the result is complete and equal, and
  the retry is counted; the command SIGKILLed and run again: it computes
  only the rest, and the result equals an uninterrupted run;
- bad specs: one line on stderr, exit code 2, before any work (nothing
  written, an existing store untouched).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("xarray")
zarr = pytest.importorskip("zarr")

from mcdea_sim import analysis, cli, scenes
from mcdea_sim.commands.campaign import from_command
from mcdea_sim.studies import campaign, experiments

BIN = Path(sys.executable).parent
#: steady points short enough for tests (0.3 s settle, 0.5 s window)
QUICK = {"settle": 0.3, "window": 0.5}


def _grid(*items: str) -> list[campaign.Axis]:
    return [campaign.parse_grid(item) for item in items]


def _small(chunk: int = 2, **options) -> campaign.Campaign:
    return campaign.build("paper_case_b", {}, _grid("drive.I.ratio=0.2:1.0:3", "drive.freq=40,63"),
                          "steady", {**QUICK, **options}, chunk)


def assert_same_dataset(a, b) -> None:
    """Same coordinates and variables, floats compared by their bits."""
    assert dict(a.sizes) == dict(b.sizes)
    assert set(a.data_vars) == set(b.data_vars)
    for name in list(a.coords) + list(a.data_vars):
        x, y = a[name].values, b[name].values
        assert x.dtype == y.dtype, name
        if x.dtype.kind == "f":
            x, y = x.view(np.uint64), y.view(np.uint64)
        np.testing.assert_array_equal(x, y, err_msg=name)


def _serial(spec: campaign.Campaign, tmp_path: Path, name: str = "serial.zarr"):
    out = tmp_path / name
    campaign.run(spec, out, workers=0)
    return campaign.open_result(out)


# ---- the grid --------------------------------------------------------------
def test_grid_forms():
    assert campaign.parse_grid("device.gap=1e-3:2e-3:3").values == (1e-3, 1.5e-3, 2e-3)
    assert campaign.parse_grid("drive.freq=40,63.5").values == (40.0, 63.5)
    assert campaign.parse_grid("drive.freq=40").values == (40.0,)
    assert campaign.parse_grid("integrator.method=rk4,dop853").values == ("rk4", "dop853")
    spec = _small()
    assert spec.shape == (3, 2) and spec.size == 6
    assert spec.block_shape() == (1, 2)
    assert campaign.blocks((3, 2), (2, 2)) == [((0, 2), (0, 2)), ((2, 3), (0, 2))]


@pytest.mark.parametrize("text", ["1e-3", "4e4", "-2E-3", ".5e1", "40000", "0.25", "1.0e+2"])
def test_grid_and_set_read_a_number_alike(text):
    """A --grid value and the same text in --set give the field one number:
    the one YAML 1.2 reading of ``1e-3`` (text to PyYAML), here against
    Python's float."""
    assert campaign.parse_grid(f"device.gap={text}").values == (float(text),)
    assert campaign.parse_grid(f"device.gap={text}:{text}:1").values == (float(text),)
    scene_data = {"effects": {"gent": {}, "magnets": {}}}
    scenes.apply_override(scene_data, *scenes.parse_override(f"drive.I.value={text}"))
    assert scenes.from_mapping(scene_data).drive[0].value == float(text)


def test_steady_point_is_the_scene_run_alone():
    """Each point of a block (one ensemble call) equals its own simulator run
    with those values, analysed by the analysis functions directly."""
    spec = campaign.build("paper_case_b", {}, _grid("drive.I.ratio=0.25,1.0", "device.gap=1.3e-3,1.4e-3"),
                          "steady", QUICK)
    got = campaign.compute_block(spec.payload(), ((0, 2), (0, 2)))
    for i, ratio in enumerate((0.25, 1.0)):
        for j, gap in enumerate((1.3e-3, 1.4e-3)):
            scene = scenes.with_overrides(spec.scene, {"drive.I.ratio": ratio, "device.gap": gap})
            sim = scene.simulator(sample_period=1 / 2000.0)
            samples = sim.run(0.8)
            keep = samples.t > 0.3
            t, d_i, d_ii = samples.t[keep], samples.column("d_I")[keep], samples.column("d_II")[keep]
            assert got["amplitude"][i, j, 0] == 0.5 * (d_i.max() - d_i.min())
            assert got["amplitude"][i, j, 1] == 0.5 * (d_ii.max() - d_ii.min())
            f_resp, harmonic, mode = analysis.classify(t, d_i, d_ii, 63.0)
            assert (got["response_hz"][i, j, 0], got["harmonic"][i, j, 0], got["mode"][i, j, 0]) == \
                (f_resp, harmonic, mode)
            assert got["drive_hz"][i, j] == 63.0
            assert got["finite"][i, j] and got["guard_events"][i, j] == 0
            # 0.5 s after 0.3 s of settling: the lightly damped start transient
            # may not have died out yet (more than 8 clusters: stored as 0)
            clusters = analysis.period_multiple(t, d_i, samples.column("v_I")[keep], 63.0)
            assert got["period"][i, j, 0] == (clusters if clusters <= 8 else 0)


def test_sweep_point_is_the_sweep_command():
    spec = campaign.build("paper_case_a", {}, _grid("device.gap=1.3e-3,1.35e-3"), "sweep",
                          {"from": 55.0, "to": 70.0, "rate": 5.0})
    got = campaign.compute_block(spec.payload(), ((0, 2),))
    for i, gap in enumerate((1.3e-3, 1.35e-3)):
        want = experiments.sweep(scenes.with_overrides(spec.scene, {"device.gap": gap}), 55.0, 70.0, 5.0)
        assert got["n_peaks"][i] == len(want.peaks) >= 1
        for k, peak in enumerate(want.peaks):
            assert got["peak_drive_hz"][i, k] == peak.drive_hz
            assert got["peak_amplitude"][i, k] == peak.amplitude_m
            assert got["peak_harmonic"][i, k] == peak.harmonic
            assert got["peak_mode"][i, k] == peak.mode
        assert np.isnan(got["peak_drive_hz"][i, len(want.peaks):]).all()


def test_spec_file_is_the_same_campaign(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text("scene: paper_case_b\n"
                    "grid: {drive.I.ratio: '0.2:1.0:3', drive.freq: [40, 63]}\n"
                    "experiment: {name: steady, settle: 0.3, window: 0.5}\n"
                    f"out: {tmp_path / 'x.zarr'}\nchunk: 2\n")
    spec, where = from_command(str(path))
    assert spec.fingerprint() == _small().fingerprint()
    assert where["out"] == str(tmp_path / "x.zarr")


def test_resume_in_process_and_store_layout(tmp_path):
    """A store read back with zarr itself: chunked by block, done flags; a
    second run computes nothing."""
    spec = _small()
    out = tmp_path / "r.zarr"
    first = campaign.run(spec, out, workers=0)
    assert (first.points_computed, first.blocks_computed) == (6, 3)
    group = zarr.open_group(str(out), mode="r")
    assert group["amplitude"].chunks == (1, 2, 2) and group["done"][...].all()
    again = campaign.run(spec, out, workers=0)
    assert (again.points_stored_before, again.points_computed) == (6, 0)
    ds = campaign.open_result(out)
    assert ds.attrs["runs"] == 2 and ds.attrs["retries"] == 0
    assert ds.attrs["scene_name"] == "paper_case_b"
    assert json.loads(ds.attrs["versions"])["zarr"] == zarr.__version__
    assert list(ds.amplitude.dims) == ["drive.I.ratio", "drive.freq", "membrane"]


# ---- Dask --------------------------------------------------------------------
def test_local_cluster_equals_serial(tmp_path):
    spec = _small()
    report = campaign.run(spec, tmp_path / "local.zarr", workers=2)
    assert report.workers == 2 and report.points_computed == 6
    assert_same_dataset(campaign.open_result(tmp_path / "local.zarr"), _serial(spec, tmp_path))


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture
def dask_cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1."""
    file = tmp_path / "scheduler.json"
    procs = [_start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(file)], tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() or not file.read_text().strip():
            assert time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        for i in range(2):
            procs.append(_start([str(BIN / "dask"), "worker", address, "--nthreads", "1",
                                 "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}"],
                                tmp_path / f"worker{i}.log"))
        yield address
    finally:
        _stop(procs)


def test_dask_scheduler_and_workers_equal_serial(tmp_path, dask_cluster):
    """The command against a real scheduler with two workers (its own processes)."""
    out = tmp_path / "cluster.zarr"
    result = subprocess.run(
        [str(BIN / "mcdea-sim"), "campaign", "paper_case_b", "--grid", "drive.I.ratio=0.2:1.0:3",
         "--grid", "drive.freq=40,63", "--settle", "0.3", "--window", "0.5", "--chunk", "2",
         "--out", str(out), "--scheduler", dask_cluster, "--json"],
        check=False, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["workers"] == 2 and report["points_computed"] == 6
    assert report["engine"] == f"dask {dask_cluster}"
    assert_same_dataset(campaign.open_result(out), _serial(_small(), tmp_path))


def test_sigkilled_worker_result_complete_and_equal(tmp_path):
    """SIGKILL the worker process running a block once the first block is in:
    Dask runs that block again elsewhere, the result is whole and equal, the
    retry is in the attributes."""
    spec = campaign.build("paper_case_b", {}, _grid("drive.I.ratio=0.1:1.0:4", "drive.freq=40:70:8"),
                          "steady", {"settle": 4.0, "window": 1.0}, 8)
    client, cluster = campaign.connect(None, 2)
    killed = []
    try:
        def kill_a_busy_worker(fraction: float) -> None:
            if killed or fraction == 0:
                return
            busy = [addr for addr, keys in client.processing().items() if keys]
            if busy:
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        report = campaign.run(spec, tmp_path / "killed.zarr", client=client, progress=kill_a_busy_worker)
    finally:
        client.close()
        cluster.close()
    assert killed and report.points_computed == spec.size
    result = campaign.open_result(tmp_path / "killed.zarr")
    assert result.done.values.all()
    assert result.attrs["retries"] >= 1 and report.retries == result.attrs["retries"]
    assert_same_dataset(result, _serial(spec, tmp_path))


def test_killed_command_runs_the_rest_when_run_again(tmp_path):
    args = [str(BIN / "mcdea-sim"), "campaign", "paper_case_b", "--grid", "drive.I.ratio=0.1:1.0:6",
            "--grid", "drive.freq=40:70:4", "--settle", "2", "--window", "1", "--chunk", "2",
            "--workers", "2", "--out", str(tmp_path / "k.zarr"), "--json"]
    proc = _start(args, tmp_path / "first.log")
    deadline = time.monotonic() + 300
    stored = 0
    try:
        while stored < 4:
            assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "first.log").read_text()
            time.sleep(0.2)
            try:
                stored = int(zarr.open_group(str(tmp_path / "k.zarr"), mode="r")["done"][...].sum())
            except Exception:  # noqa: BLE001 - the store is not there yet
                stored = 0
    finally:
        os.killpg(proc.pid, signal.SIGKILL)     # the command and its workers
        proc.wait()
    done = zarr.open_group(str(tmp_path / "k.zarr"), mode="r")["done"][...]
    assert 4 <= done.sum() < done.size
    second = subprocess.run(args, check=False, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    report = json.loads(second.stdout)
    assert report["points_stored_before"] >= done.sum()
    assert report["points_stored_before"] + report["points_computed"] == 24
    spec, _ = from_command("paper_case_b", ["drive.I.ratio=0.1:1.0:6", "drive.freq=40:70:4"],
                           options={"settle": 2.0, "window": 1.0}, out="x.zarr", chunk=2)
    assert_same_dataset(campaign.open_result(tmp_path / "k.zarr"), _serial(spec, tmp_path))


# ---- bad specs ----------------------------------------------------------------
BAD = [
    (["--grid", "device.foo=1:2:3"], "device.foo: unknown parameter"),
    (["--grid", "nothing.here=1,2"], "unknown field 'nothing'"),
    (["--grid", "device.gap=1e-3:2e-3:0"], "N = 0: a grid axis needs at least 1 point"),
    (["--grid", "device.gap=-1e-3:2e-3:3"], "device.gap = -0.001 is out of range"),
    (["--grid", "drive.I.ratio=0.5", "--experiment", "chaos"], "unknown experiment; allowed: steady, sweep"),
    (["--grid", "drive.I.ratio=0.5", "--from", "3"], "--from: not an option of --experiment steady"),
    (["--grid", "drive.I.ratio=0.5", "--scheduler", "tcp://127.0.0.1:9"], "no scheduler answered within"),
    (["--set", "device.gap=2"], "device.gap = 2 is out of range"),
    (["--grid", "drive.I.ratio=0.5", "--workers", "0", "--scheduler", "tcp://127.0.0.1:9"],
     "does not go with --scheduler"),
    (["--grid", "drive.I.ratio=0.5,0.5"], "a value is listed twice"),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[b[1][:30] for b in BAD])
def test_bad_spec_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "bad.zarr"
    code = cli.main(["campaign", "paper_case_b", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_existing_output_of_another_campaign_is_refused_untouched(tmp_path, capsys):
    out = tmp_path / "other.zarr"
    campaign.run(campaign.build("paper_case_b", {}, _grid("drive.I.ratio=0.5"), "steady",
                                {"settle": 0.0, "window": 0.2}), out, workers=0)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    code = cli.main(["campaign", "paper_case_b", "--grid", "drive.I.ratio=0.5,0.6", "--settle", "0",
                     "--window", "0.2", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "holds a different campaign (its grid differs)" in err
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    (tmp_path / "plain.zarr").mkdir()
    zarr.open_group(str(tmp_path / "plain.zarr"), mode="w")
    code = cli.main(["campaign", "paper_case_b", "--grid", "drive.I.ratio=0.5",
                     "--out", str(tmp_path / "plain.zarr")])
    assert code == 2 and "not made by mcdea-sim campaign" in capsys.readouterr().err


def test_rerun_map_read_back_with_rerun(tmp_path):
    """The command's --rerun map, read with Rerun's reader: one point per
    grid point at its grid position, labelled with its values."""
    from rrd import Rrd
    out, rrd = tmp_path / "m.zarr", tmp_path / "m.rrd"
    code = cli.main(["campaign", "paper_case_b", "--grid", "drive.I.ratio=0.2:1.0:3", "--grid",
                     "drive.freq=40,63", "--settle", "0.3", "--window", "0.5", "--workers", "0",
                     "--out", str(out), "--rerun", str(rrd), "--json"])
    assert code == 0
    ds = campaign.open_result(out)
    table = Rrd(rrd).table("/campaign/map/points", index="campaign")
    positions = table["/campaign/map/points:Points2D:positions"].to_pylist()[0]
    labels = table["/campaign/map/points:Points2D:labels"].to_pylist()[0]
    assert len(positions) == len(labels) == 6
    for (x, y), label in zip(positions, labels):
        i, j = int(x), int(y)
        ratio, freq = ds["drive.I.ratio"].values[i], ds["drive.freq"].values[j]
        amplitude = ds.amplitude.values[i, j, 0]
        assert label == f"drive.I.ratio = {ratio:g}, drive.freq = {freq:g}: amplitude = {amplitude:.6g}"
