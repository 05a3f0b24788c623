"""The node's live Rerun view (``rerun_path``) over a real run: the device
node in its own process, in lockstep with this test (sim_time, paused,
advanced by ~/step), a step command from this test, the .rrd read back with
Rerun's own reader (``rerun.chunk.RrdReader``) and compared sample by sample
with the laser readings this test received over DDS and with an offline run
of the same simulator here (the same numbers on any machine)."""

from __future__ import annotations

import numpy as np
import pytest
from rrd import Rrd

from .reference import Offline, assert_float32_equal, device_scene, static_equilibrium

pytestmark = pytest.mark.ros

SCENE = device_scene()
STANDOFF = SCENE.sensor.standoff
ENTITY = "/timeseries/displacement/d_I"
STEP_V = 3000.0
MS = 1_000_000
REST_TICKS, STEP_TICKS = 300, 1000


def test_node_rerun_path_records_what_it_publishes(nodes, lockstep, tmp_path):
    path = tmp_path / "live.rrd"
    device = lockstep.start({"rerun_path": str(path)})
    offline = Offline(SCENE)
    t_rest = lockstep.step(REST_TICKS)
    offline.advance(t_rest)
    applied = lockstep.command(0, STEP_V)
    t_cmd = offline.command(0, STEP_V)
    assert applied[0] == 0 and applied[3] == STEP_V
    # where the paused device applied it: where its simulator stood, as offline
    assert applied[1] - lockstep.ORIGIN_NS * 1e-9 == pytest.approx(t_cmd, abs=1e-9)
    t_end = lockstep.step(STEP_TICKS)
    offline.advance(t_end)
    # (the worker reports rows_logged only as blocks come, so not while paused:
    # the file itself is checked below, every row)
    diag = lockstep.diagnostics()
    assert diag["rerun_errors"] == "0" and diag["rerun_dropped_rows"] == "0", diag
    # SIGINT: the sink flushes and closes. Its worker process writes the file
    # under SCHED_IDLE, which beside two busy loops gets no core: the sink
    # lifts it for the flush where the system allows (CAP_SYS_NICE)
    assert nodes.stop(device) == 0, nodes.logs()

    rrd = Rrd(path)
    assert ENTITY in rrd.entities
    assert len(rrd.reader.blueprints()) == 1
    t_ns, d_mm = rrd.scalars(ENTITY)
    # every 1 kHz sample from 0 to the end, in order, no gap (float s stored as ns, within 1 ns)
    t_ms = np.rint(t_ns / 1e6).astype(np.int64)
    assert np.abs(t_ns - t_ms * MS).max() <= 1
    t_ref, d_ref, _ = offline.displacements()
    ref_ms = np.rint(t_ref * 1e3).astype(np.int64)
    np.testing.assert_array_equal(t_ms, ref_ms)
    # (the sample at the end waits for the integrator step past it)
    assert t_ms[0] == 1 and t_ms[-1] >= round(t_end * 1e3) - 1 and np.all(np.diff(t_ms) == 1)
    # the logged displacement is the offline run's, to float64 rounding of mm
    np.testing.assert_allclose(d_mm * 1e-3, d_ref, rtol=0, atol=1e-15)
    rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    before = t_ref <= t_cmd                             # (the paused integrator stood a little short of 0.3 s)
    assert before.sum() >= REST_TICKS - 1
    np.testing.assert_allclose(d_mm[before] * 1e-3, rest, rtol=0, atol=1e-9)
    assert np.ptp(d_mm[~before]) * 1e-3 > 1e-4          # a real step response, not a constant

    # the same samples as published, matched by stamp (stamps are ORIGIN + t)
    stamps, ranges = lockstep.arrays(0)
    np.testing.assert_array_equal(stamps, lockstep.ORIGIN_NS + t_ms * MS)
    assert_float32_equal(ranges, STANDOFF - d_ref)
