"""The accuracy benchmark's peers on our equations, and its rows.

heyoka's system is written from docs/model.md's equations with the model's
parameter values, independently of our generated code: at random states
its derivative equals our right-hand side, and its trajectory equals a
tight-tolerance solve of ours. numbalsoda calls our compiled right-hand
side; its dop853 (Hairer's) agrees with ours. Without the peers (or with
them hidden) the benchmark's rows are absent and its notes say so. The
benchmark lives in ``benchmarks/`` (not in the package); these runs go
through the CLI's hook ``mcdea-sim bench accuracy``, which refuses in one
line when the benchmarks are not beside the package.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcdea_sim import cli, scenes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import accuracy_peers
import bench_accuracy as bench

VERSIONS = accuracy_peers.versions()
SCENE = scenes.load("paper_case_a")
MODEL = SCENE.model()
Y0 = SCENE.initial_state(MODEL)
GRID = bench.sample_grid(0.2, 1e-3)


@pytest.fixture(scope="module")
def reference():
    """Our dop853 at rtol 1e-12 (agrees with scipy's DOP853 at 1e-13, see the benchmark)."""
    tight = bench.scene_with(SCENE, bench.integrator_block("dop853", "rtol", 1e-12))
    data, _ = bench.our_run(tight, Y0, 0.2)
    return data


@pytest.mark.skipif(VERSIONS["heyoka"] is None, reason="heyoka not installed (setup.sh --bench)")
def test_heyoka_system_and_trajectory_match_ours(reference):
    worst = accuracy_peers.check_heyoka(MODEL, SCENE.drive, np.random.default_rng(5), Y0)
    assert worst < 1e-11
    ta = accuracy_peers.heyoka_integrator(MODEL, SCENE.drive, Y0, 1e-14)
    data, steps = accuracy_peers.heyoka_run(ta, Y0, GRID)
    assert steps > 10
    np.testing.assert_allclose(data[:, 0], reference[:, 0])
    assert np.max(np.abs(data[:, 1:3] - reference[:, 1:3])) < 1e-11
    batch = accuracy_peers.heyoka_integrator(MODEL, SCENE.drive, Y0, 1e-14, batch=4)
    data4, _ = accuracy_peers.heyoka_run(batch, Y0, GRID, batch=4)
    assert np.max(np.abs(data4[:, 1:3] - reference[:, 1:3])) < 1e-11


@pytest.mark.skipif(VERSIONS["heyoka"] is None, reason="heyoka not installed (setup.sh --bench)")
def test_heyoka_refuses_what_it_does_not_model():
    scene = scenes.load("hard/loss_of_tension")       # tension_only: not written out
    with pytest.raises(accuracy_peers.Unsupported):
        accuracy_peers.heyoka_system(scene.model(), scene.drive)


@pytest.mark.skipif(VERSIONS["numbalsoda"] is None, reason="numbalsoda not installed (setup.sh --bench)")
def test_numbalsoda_dop853_matches_ours(reference):
    assert accuracy_peers.check_numbalsoda(MODEL, SCENE.drive, np.random.default_rng(6), Y0) < 1e-14
    data, _ = accuracy_peers.numbalsoda_run(MODEL, SCENE.drive, Y0, GRID, "dop853", 1e-12,
                                         bench.ATOL_PER_RTOL)
    assert np.max(np.abs(data[:, 1:3] - reference[:, 1:3])) < 1e-10


def _quick(env_extra: dict) -> dict:
    env = {**os.environ, **env_extra}
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", "bench", "accuracy", "--quick",
                           "--json"], check=False, capture_output=True, text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_bench_rows_name_their_kind_batch_and_cores():
    result = _quick({})
    rows = result["rows"]
    for row in rows:
        assert {"batch", "cores", "peer", "setup_s"} <= set(row)
        peer = row["method"].startswith(("heyoka", "numbalsoda", "scipy"))
        assert row["peer"] == peer
    ensembles = [r for r in rows if r["method"] == "dop853-ensemble"]
    assert ensembles and all(r["batch"] > 1 for r in ensembles)
    # an ensemble lane is the single trajectory: the same error
    single = next(r for r in rows if r["method"] == "dop853" and r["setting"] == ensembles[0]["setting"])
    assert all(r["error_m"] == single["error_m"] for r in ensembles)
    for name in ("heyoka", "numbalsoda"):
        present = any(r["method"].startswith(name) for r in rows)
        assert present == (VERSIONS[name] is not None)
    if VERSIONS["heyoka"]:
        assert any(r["method"] == "heyoka-batch" and r["batch"] == bench.HEYOKA_BATCH for r in rows)


def test_bench_without_peers_says_so():
    result = _quick({bench.NO_PEERS_ENV: "1"})
    assert not any(r["method"].startswith(("heyoka", "numbalsoda")) for r in result["rows"])
    notes = " ".join(result["peer_notes"])
    assert "heyoka not installed" in notes and "numbalsoda not installed" in notes


def test_bench_hook_without_the_benchmarks_says_so(tmp_path, monkeypatch, capsys):
    """An installed wheel has no benchmarks/ beside the package: one line, exit code 2."""
    monkeypatch.setattr(cli, "BENCHMARKS_DIR", tmp_path / "benchmarks")
    code = cli.main(["bench", "accuracy", "--quick"])
    lines = capsys.readouterr().err.splitlines()
    assert code == 2 and len(lines) == 1 and "source checkout" in lines[0], lines
