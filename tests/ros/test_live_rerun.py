"""The node's live Rerun view (``rerun_path``) over a real run: the device
node in its own process, a step command from this test, the .rrd read back
with Rerun's own reader (``rerun.chunk.RrdReader``) and compared with the
laser readings this test received over DDS and with the independent rest
state of docs/model.md."""

from __future__ import annotations

import numpy as np
import pytest
from rrd import Rrd
from std_msgs.msg import Float64

from mcdea_sim import scenes

from .conftest import FIRST_READING_TIMEOUT
from .reference import static_equilibrium

pytestmark = pytest.mark.ros

SCENE = scenes.load("paper_case_a")
STANDOFF = SCENE.sensor.standoff
ENTITY = "/timeseries/displacement/d_I"
STEP_V = 3000.0


def test_node_rerun_path_records_what_it_publishes(nodes, probe, tmp_path):
    path = tmp_path / "live.rrd"
    laser_I = probe.ranges("laser_I/range")
    device = nodes.start("mcdea_sim_node", {"rerun_path": str(path), "command_timeout": 0.0})
    probe.spin_until(lambda: len(laser_I) > 300, FIRST_READING_TIMEOUT, "readings at rest", nodes)
    cmd = probe.voltage_publisher("membrane_I/voltage")
    cmd.publish(Float64(data=STEP_V))
    n_before = len(laser_I)
    probe.spin_until(lambda: len(laser_I) > n_before + 1000, 20.0, "readings after the step", nodes)
    probe.spin_until(lambda: (probe.diag_of("/mcdea_sim_node") or {}).get("rerun_rows_logged", "0")
                     != "0", 10.0, "the live sink to log", nodes)
    diag = probe.diag_of("/mcdea_sim_node")
    assert diag["rerun_errors"] == "0" and diag["rerun_dropped_rows"] == "0", diag
    assert nodes.stop(device) == 0, nodes.logs()        # SIGINT: the sink flushes and closes

    rrd = Rrd(path)
    assert ENTITY in rrd.entities
    t_ns, d_mm = rrd.scalars(ENTITY)
    assert len(rrd.reader.blueprints()) == 1
    # Rerun stores the float seconds as ns (within 1 ns); every 1 kHz sample, in order, no gap
    t_ms = np.rint(t_ns / 1e6).astype(np.int64)
    assert np.abs(t_ns - t_ms * 1_000_000).max() <= 1
    assert np.all(np.diff(t_ms) == 1)
    d = d_mm * 1e-3
    rest = static_equilibrium(SCENE, 0.0, 0.0)[0]
    moved = np.flatnonzero(np.abs(d - rest) > 1e-8)
    assert moved.size, "the step shows in the recording"
    np.testing.assert_allclose(d[:moved[0]], rest, rtol=0, atol=1e-9)   # float64: the rest state

    # the same samples as published: align on the step's first moved sample
    stamps, ranges = laser_I.arrays()
    d_pub = STANDOFF - ranges                            # documented mapping, float32 readings
    moved_pub = np.flatnonzero(np.abs(d_pub - rest) > 1e-6)
    stamps_ms = stamps // 1_000_000                      # readings are on the 1 ms grid
    by_time = dict(zip(t_ms.tolist(), d.tolist(), strict=True))

    def paired(offset):
        return [(by_time[s - offset], v) for s, v in zip(stamps_ms.tolist(), d_pub.tolist(),
                                                         strict=True) if s - offset in by_time]

    def worst(offset):
        pairs = np.array(paired(offset))
        return np.max(np.abs(pairs[:, 0] - pairs[:, 1])) if len(pairs) else np.inf
    # the onsets agree to a few samples (thresholds on float64 vs float32); the
    # step response decides which offset makes every sample match
    onset = stamps_ms[moved_pub[0]] - t_ms[moved[0]]
    offset = min(range(onset - 5, onset + 6), key=worst)
    pairs = paired(offset)
    assert len(pairs) > 0.9 * len(stamps)
    logged, published = np.array(pairs).T
    assert np.max(np.abs(logged - published)) < 5e-9   # float32 resolution of a 30 mm range
    assert np.ptp(logged) > 1e-4                       # a real step response, not a constant
