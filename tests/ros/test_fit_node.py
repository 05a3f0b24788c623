"""``mcdea-sim fit`` on a recording the device node made in real time while
commands came over DDS (arrival jitter: each lands at the sim time the node
received it, which the recording keeps), against the same fit of an offline
recording (tests/test_fit.py)."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Float64

from mcdea_sim.recording import Recorder, read, record_run
from mcdea_sim.recording.replay import replay_scene
from mcdea_sim.studies import fit

from .conftest import FIRST_READING_TIMEOUT

pytestmark = pytest.mark.ros

TRUTH = {"device.gap": 1.2e-3, "effects.viscosity.eta": 450.0}
START = {"device.gap": 1.35e-3, "effects.viscosity.eta": 550.0}
#: (membrane, volts) sent 0.2 s apart
SENT = ((0, 2000.0), (1, 1500.0), (0, 600.0), (1, 0.0), (0, 1800.0))


def test_realtime_node_recording_fits_as_well_as_an_offline_one(nodes, probe, tmp_path):
    bag = tmp_path / "rig"
    laser = probe.ranges("laser_I/range")
    pubs = [probe.voltage_publisher("membrane_I/voltage"),
            probe.voltage_publisher("membrane_II/voltage")]
    node = nodes.start("mcdea_sim_node", {
        "record_path": str(bag), "sensor_rate": 1000.0, "command_timeout": 0.0,
        "noise_std": 3e-6, "set": ";".join(f"{k}={v}" for k, v in TRUTH.items())})
    probe.spin_until(lambda: len(laser) >= 100, FIRST_READING_TIMEOUT, "readings", nodes)
    for side, volts in SENT:
        pubs[side].publish(Float64(data=volts))
        probe.spin_for(0.2)
    assert nodes.stop(node) == 0, nodes.logs()

    recording = read(bag)
    applied = recording.applied
    assert int(applied[:, 4].sum()) >= len(SENT)
    # the commands landed where DDS delivered them: not on any grid
    times = applied[applied[:, 2] != 0.0, 1]
    assert len(times) >= 3 and np.ptp(np.diff(times) - 0.2) > 1e-5

    # the same commands at the same sim times, recorded offline
    offline = tmp_path / "offline.mcap"
    scene = replay_scene(recording)
    sim = scene.simulator(float(recording.info["sample_period_s"]))
    commands = [(at, int(side), volts) for side, at, _, volts, ok in applied if ok]
    duration = max(int(r[0][-1]) for r in recording.readings) / 1e9
    recorder = Recorder(offline, scene, sim, source="offline")
    try:
        record_run(sim, duration, recorder, commands=commands)
    finally:
        recorder.close()

    results = {}
    for name, path in (("node", bag), ("offline", offline)):
        data = fit.read_measurements(path, overrides=START)
        assert data.source == "mcdea_sim" and data.n_readings > 1500
        results[name] = fit.fit(data, list(START))
    for name, result in results.items():
        # as tests/test_fit.py::test_own_recording_fits_to_float32_rounding
        for key, value in TRUTH.items():
            i = result.keys.index(key)
            assert abs(result.fitted[i] / value - 1) < (1e-5 if key == "device.gap" else 1e-4), name
        assert result.rms_after < 1e-9, name
        assert result.rms_before > 1e-5, name
    np.testing.assert_allclose(results["node"].fitted, results["offline"].fitted, rtol=1e-6)
