"""Rerun recordings, read back with Rerun's own reader (``rerun.chunk.RrdReader``).

References are independent of the logging code: the run's own ``--out``
file (numpy), scipy's Hilbert transform, numpy's FFT, the drive frequency
of the scene, the sweep's JSON, MCAP files written with the ``mcap``
writer and rosbags' CDR serializer (or by the project's recorder).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rrd import Rrd
from scipy import signal as sps

from mcdea_sim import scenes
from mcdea_sim.params import ConfigError
from mcdea_sim.sensor import LaserParams

CASE_A_DRIVE_HZ = 63.0
RUN_S = 1.5


def cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "mcdea_sim.cli", *args], capture_output=True,
                          text=True, env=os.environ.copy(), timeout=600, check=False)
    if check and proc.returncode != 0:
        raise AssertionError(f"mcdea-sim {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def case_a_run(tmp_path_factory):
    """A case-(a) run written both as --out .npz and as --rerun .rrd."""
    tmp = tmp_path_factory.mktemp("viz_run")
    npz, rrd = tmp / "run.npz", tmp / "run.rrd"
    cli("run", "paper_case_a", "--duration", str(RUN_S), "--out", str(npz), "--rerun", str(rrd))
    return dict(np.load(npz)), Rrd(rrd)


def test_run_recording_holds_the_samples_of_the_out_file(case_a_run):
    out, rrd = case_a_run
    t_ns = np.rint(out["t"] * 1e9).astype(np.int64)
    for entity, column, scale in [("/timeseries/displacement/d_I", "d_I", 1e3),
                                  ("/timeseries/displacement/d_II", "d_II", 1e3),
                                  ("/timeseries/voltage/phi_I", "phi_I", 1e-3),
                                  ("/timeseries/voltage/phi_II", "phi_II", 1e-3)]:
        times, values = rrd.scalars(entity)
        assert len(values) == len(out["t"]), entity
        assert np.abs(times - t_ns).max() <= 1, entity
        np.testing.assert_allclose(values, out[column] * scale, rtol=1e-15, atol=0, err_msg=entity)
    _, in_phase = rrd.scalars("/timeseries/modes/in_phase")
    _, antiphase = rrd.scalars("/timeseries/modes/antiphase")
    np.testing.assert_allclose(in_phase, 0.5e3 * (out["d_I"] + out["d_II"]), rtol=1e-14)
    np.testing.assert_allclose(antiphase, 0.5e3 * (out["d_I"] - out["d_II"]), rtol=1e-14)
    # the beat envelope is the magnitude of the analytic signal (scipy) of d about its mean
    for side in ("I", "II"):
        _, env = rrd.scalars(f"/timeseries/envelope/d_{side}")
        d = out[f"d_{side}"]
        np.testing.assert_allclose(env, 1e3 * np.abs(sps.hilbert(d - d.mean())), rtol=1e-9, atol=1e-12)
    # phase portrait: (d in mm, v in m/s) for every sample (stored as float32)
    times, pos = rrd.points("/phase/I")
    assert len(pos) == len(out["t"])
    np.testing.assert_allclose(pos[:, 0], out["d_I"] * 1e3, rtol=2e-7)
    np.testing.assert_allclose(pos[:, 1], out["v_I"], rtol=2e-7, atol=1e-9)


def test_poincare_points_are_once_per_drive_period(case_a_run):
    out, rrd = case_a_run
    times, pos = rrd.points("/poincare/I")
    period = 1.0 / CASE_A_DRIVE_HZ
    assert abs(len(times) - RUN_S / period) <= 1.0
    np.testing.assert_allclose(np.diff(times) * 1e-9, period, atol=1e-5)
    # all at the same drive phase: phi_I = dc + ac cos(w t) crosses dc upwards at w t = 3 pi / 2
    phase = (2 * math.pi * CASE_A_DRIVE_HZ * times * 1e-9) % (2 * math.pi)
    np.testing.assert_allclose(phase, 1.5 * math.pi, atol=2e-3)
    t = times * 1e-9       # read back rounded to 1 ns: d moves up to ~1e-6 mm, v ~1e-6 m/s in that
    np.testing.assert_allclose(pos[:, 0], np.interp(t, out["t"], out["d_I"]) * 1e3, rtol=1e-6, atol=2e-6)
    np.testing.assert_allclose(pos[:, 1], np.interp(t, out["t"], out["v_I"]), rtol=1e-6, atol=2e-6)


def test_spectrum_and_drive_marks(case_a_run):
    out, rrd = case_a_run
    spectra = rrd.bar_charts("/spectrum/d_I")
    assert len(spectra) >= 2
    at_ns, freqs, amp = spectra[-1]
    at = at_ns * 1e-9
    # independent: numpy FFT of the last second of d_I with a Hann window, amplitude-corrected
    window = (out["t"] > at - 1.0 - 1e-9) & (out["t"] <= at + 1e-9)
    x = out["d_I"][window]
    w = np.hanning(len(x))
    ref = 2e3 * np.abs(np.fft.rfft((x - x.mean()) * w)) / w.sum()
    ref_f = np.fft.rfftfreq(len(x), out["t"][1] - out["t"][0])
    np.testing.assert_allclose(freqs, ref_f[:len(freqs)], rtol=1e-12)
    np.testing.assert_allclose(amp, ref[:len(freqs)], rtol=1e-9, atol=1e-12)
    # the primary response at the drive frequency dominates this spectrum
    assert abs(freqs[np.argmax(amp)] - CASE_A_DRIVE_HZ) <= 1.0
    for mark, ratio in (("I_half", 0.5), ("I_1x", 1.0), ("I_2x", 2.0)):
        charts = [c for c in rrd.bar_charts(f"/spectrum/marks/{mark}") if c[0] == at_ns]
        assert len(charts) == 1, mark
        assert abs(charts[0][1][0] - ratio * CASE_A_DRIVE_HZ) < 0.05 * ratio, mark
        assert charts[0][2][0] >= amp.max()       # a bar over the spectrum
    # membrane II is not driven: no marks for it
    columns = rrd.table("/spectrum/marks/II_1x").column_names
    assert "/spectrum/marks/II_1x:BarChart:values" not in columns


def test_blueprint_is_stored_and_lays_out_the_views(case_a_run):
    _, rrd = case_a_run
    blueprints = rrd.reader.blueprints()
    assert len(blueprints) == 1
    store = rrd.reader.stream(store=blueprints[0]).collect()
    origins = set()
    for entity in store.schema().entity_paths():
        if entity.startswith("/view/") and entity.count("/") == 2:
            tbl = store.reader(index="blueprint", contents=entity).to_arrow_table()
            for cell in tbl[f"{entity}:ViewBlueprint:space_origin"].to_pylist():
                if cell:
                    origins.add(cell[0] if isinstance(cell, list) else cell)
    assert {"/timeseries/displacement", "/timeseries/modes", "/timeseries/envelope",
            "/timeseries/voltage", "/spectrum", "/phase", "/poincare", "/frequency_response",
            "/sweep"} <= origins


def test_sweep_recording_annotates_the_peaks_of_the_json(tmp_path):
    rrd_path = tmp_path / "sweep.rrd"
    proc = cli("sweep", "paper_case_a", "--from", "20", "--to", "100", "--rate", "4",
               "--both-directions", "--json", "--rerun", str(rrd_path))
    report = json.loads(proc.stdout)
    rrd = Rrd(rrd_path)
    expected = {"forward": report["peaks"], "backward": report["return_sweep"]["peaks"]}
    assert expected["forward"] and expected["backward"]
    for direction, peaks in expected.items():
        found = sorted(e for e in rrd.entities if e.startswith(f"/sweep/{direction}/peaks/"))
        assert len(found) == len(peaks), (direction, found)
        freq_mhz, amplitude = rrd.scalars(f"/sweep/{direction}/amplitude_I", index="drive_frequency_mHz")
        assert len(amplitude) > 50
        for k, peak in enumerate(peaks, start=1):
            entity = f"/sweep/{direction}/peaks/p{k}"
            index, value = rrd.scalars(entity, index="drive_frequency_mHz")
            assert index.tolist() == [round(peak["drive_hz"] * 1e3)]
            np.testing.assert_allclose(value, [peak["amplitude_m"] * 1e3], rtol=1e-12)
            name = rrd.table(entity, "drive_frequency_mHz")[f"{entity}:SeriesPoints:names"].to_pylist()
            label = next(c for c in name if c)[0]
            assert f"{peak['drive_hz']:.2f} Hz" in label
            assert peak["harmonic"] in label and peak["mode"] in label
            # the annotation sits on the plotted curve: largest amplitude within 2 Hz
            near = np.abs(freq_mhz * 1e-3 - peak["drive_hz"]) < 2.0
            assert amplitude[near].max() == pytest.approx(peak["amplitude_m"] * 1e3, rel=0.15)
    assert {"/frequency_response/forward", "/frequency_response/backward"} <= rrd.entities


def _simulated(duration: float, sample_period: float):
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=sample_period)
    return sim


def test_live_sink_logs_every_block_thinned_to_the_display_rate(tmp_path):
    from mcdea_sim.viz.live import RerunLiveSink
    sim = _simulated(1.0, 1e-4)
    path = tmp_path / "live.rrd"
    sink = RerunLiveSink(path, display_rate=1000.0)
    parts = []
    target = 0.0
    while target < 1.3:         # longer than one spectrum window (1 s)
        target += 1e-3          # 1 kHz ticks (an adaptive step may span several)
        samples = sim.advance(target)
        parts.append(samples.data)
        sink(samples)
    sink.close()
    assert sink.dropped_rows == 0 and sink.errors == 0, sink.stats()
    data = np.concatenate(parts)
    keep = np.rint(data[:, 0] * 1e4).astype(np.int64) % 10 == 0      # every 10th sample: 1 kHz
    rrd = Rrd(path)
    times, d_i = rrd.scalars("/timeseries/displacement/d_I")
    assert len(d_i) == keep.sum()
    np.testing.assert_allclose(d_i, data[keep, 1] * 1e3, rtol=1e-15)
    assert np.abs(times - np.rint(data[keep, 0] * 1e9)).max() <= 1
    assert len(rrd.reader.blueprints()) == 1
    assert len(rrd.bar_charts("/spectrum/d_I")) >= 1


def test_live_sink_drops_the_oldest_blocks_when_the_queue_is_full(tmp_path):
    from mcdea_sim.viz.live import RerunLiveSink
    sim = _simulated(0.1, 1e-3)
    path = tmp_path / "drop.rrd"
    sink = RerunLiveSink(path, display_rate=None, max_queue_blocks=5, start=False)
    blocks = []
    for _ in range(20):
        samples = sim.advance(sim.t + 5e-3)
        blocks.append(samples.data)
        sink(samples)
    assert sink.dropped_blocks == 15
    assert sink.dropped_rows == sum(len(b) for b in blocks[:15])
    sink.close()
    _, d_i = Rrd(path).scalars("/timeseries/displacement/d_I")
    np.testing.assert_allclose(d_i, np.concatenate(blocks[15:])[:, 1] * 1e3, rtol=1e-15)


def _write_mcap(path: Path, t: np.ndarray, d: list[np.ndarray], commands, sensor: LaserParams,
                info: dict | None = None) -> None:
    """A ROS 2 MCAP written with the mcap writer and rosbags' CDR serializer."""
    from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    Range, Header = ts.types["sensor_msgs/msg/Range"], ts.types["std_msgs/msg/Header"]
    Time, Float64 = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Float64"]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=Profile.ROS2, library="test_viz")
        if info is not None:
            w.add_metadata("mcdea_sim", info)
        channels = {}
        for msgtype, topics in (("sensor_msgs/msg/Range", ("/dev/laser_I/range", "/dev/laser_II/range")),
                                ("std_msgs/msg/Float64", ("/dev/membrane_I/voltage", "/dev/membrane_II/voltage"))):
            text, _ = ts.generate_msgdef(msgtype, ros_version=2)
            sid = w.register_schema(name=msgtype, encoding=SchemaEncoding.ROS2, data=text.encode())
            for topic in topics:
                channels[topic] = w.register_channel(topic=topic, message_encoding=MessageEncoding.CDR,
                                                     schema_id=sid)
        for side, topic in enumerate(("/dev/membrane_I/voltage", "/dev/membrane_II/voltage")):
            for when, volts in commands[side]:
                ns = round(when * 1e9)
                w.add_message(channels[topic], log_time=ns, publish_time=ns,
                              data=ts.serialize_cdr(Float64(float(volts)), "std_msgs/msg/Float64"))
        sign = (-1.0, 1.0)
        for k, tk in enumerate(t):
            ns = round(tk * 1e9)
            for side, topic in enumerate(("/dev/laser_I/range", "/dev/laser_II/range")):
                reading = sensor.standoff + sign[side] * d[side][k]
                if k == 7 and side == 0:
                    reading = math.inf          # REP 117: too far
                msg = Range(Header(Time(ns // 10**9, ns % 10**9), f"laser_{side}"), 1,
                            sensor.field_of_view, sensor.min_range, sensor.max_range, reading, 0.0)
                w.add_message(channels[topic], log_time=ns, publish_time=ns,
                              data=ts.serialize_cdr(msg, "sensor_msgs/msg/Range"))
        w.finish()


@pytest.mark.parametrize("embedded", [False, True], ids=["default-sensor", "embedded-sensor"])
def test_rerun_convert_of_an_mcap_written_by_other_tools(tmp_path, embedded):
    pytest.importorskip("rosbags")
    import yaml
    sim = _simulated(0.4, 1e-3)
    samples = sim.run(0.4)
    t, d = samples.t, [samples.column("d_I"), samples.column("d_II")]
    sensor = LaserParams(standoff=0.035, min_range=0.02, max_range=0.05) if embedded else LaserParams()
    info = {"scene_name": "test", "sensor_yaml": yaml.safe_dump(
        {"standoff": 0.035, "min_range": 0.02, "max_range": 0.05})} if embedded else None
    commands = [[(0.1, 1000.0), (0.25, 2500.0)], [(0.2, 300.0)]]
    mcap_path, rrd_path = tmp_path / "in.mcap", tmp_path / "out.rrd"
    _write_mcap(mcap_path, t, d, commands, sensor, info)
    cli("rerun-convert", str(mcap_path), str(rrd_path))
    rrd = Rrd(rrd_path)
    for side, name in enumerate(("d_I", "d_II")):
        times, values = rrd.scalars(f"/timeseries/displacement/{name}")
        assert np.abs(times - np.rint(t * 1e9)).max() <= 1
        expected = d[side].copy()
        if side == 0:
            assert np.isnan(values[7])          # the infinite reading is a gap
            expected[7] = np.nan
        # readings are float32 (about 4e-9 m at 35 mm): compare in mm
        np.testing.assert_allclose(values, expected * 1e3, atol=1e-5)
    _, phi_i = rrd.scalars("/timeseries/voltage/phi_I")
    held = np.where(t >= 0.25, 2500.0, np.where(t >= 0.1, 1000.0, np.nan))
    np.testing.assert_array_equal(phi_i[t >= 0.1], held[t >= 0.1] * 1e-3)
    assert np.isnan(phi_i[t < 0.1]).all()       # no scene embedded: unknown before the first command


def test_rerun_convert_of_the_projects_own_recording(tmp_path):
    """End to end: `run --record` (the recorder) then rerun-convert (mcap_ros2 decoder)."""
    mcap_path, npz, rrd_path = tmp_path / "rec.mcap", tmp_path / "rec.npz", tmp_path / "rec.rrd"
    proc = cli("run", "--help")
    if "--record" not in proc.stdout:
        pytest.skip("mcdea-sim run has no --record")
    cli("run", "paper_case_a", "--duration", "0.5", "--record", str(mcap_path), "--out", str(npz))
    cli("rerun-convert", str(mcap_path), str(rrd_path))
    out = np.load(npz)
    rrd = Rrd(rrd_path)
    _, d_i = rrd.scalars("/timeseries/displacement/d_I")
    np.testing.assert_allclose(d_i, out["d_I"] * 1e3, atol=1e-5)
    _, phi = rrd.scalars("/timeseries/voltage/phi_I")      # the scene's drive (embedded scene)
    np.testing.assert_allclose(phi, out["phi_I"] * 1e-3, rtol=1e-9, atol=1e-9)


def test_bad_input_is_refused_with_a_clear_message(tmp_path):
    proc = cli("run", "minimal", "--duration", "0.01", "--rerun", str(tmp_path / "x.txt"), check=False)
    assert proc.returncode == 2 and "must end in .rrd" in proc.stderr
    proc = cli("rerun-convert", str(tmp_path / "missing.mcap"), str(tmp_path / "o.rrd"), check=False)
    assert proc.returncode == 2 and "no such file" in proc.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    proc = cli("rerun-convert", str(junk), str(tmp_path / "o.rrd"), check=False)
    assert proc.returncode == 2 and "cannot read" in proc.stderr
    from mcdea_sim.viz import rerun_log
    for url in ("http://127.0.0.1:9876", "rerun+http://127.0.0.1:9876/", "serve:0", "serve:x"):
        with pytest.raises(ConfigError, match="rerun_url"):
            rerun_log.parse_viewer_url(url)


def test_figures_label_the_peaks_and_save_readable_pngs(tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib import image

    from mcdea_sim.analysis import Peak
    from mcdea_sim.viz import figures
    freq = np.linspace(0.0, 120.0, 241)
    amp = 1e-3 / np.sqrt((1 - (freq / 63.0) ** 2) ** 2 + 0.01)      # a resonance at 63 Hz, m
    peak = Peak(drive_hz=63.0, amplitude_m=float(amp.max()), response_hz=63.0, harmonic="primary",
                mode="in-phase")
    fig = figures.frequency_response_figure({"forward": (freq, amp), "backward": (freq, 0.9 * amp)},
                                            {"forward": [peak], "backward": [peak]}, title="test")
    ax = fig.axes[0]
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["63.0 Hz\nprimary ($\\Omega$)\nin-phase"]     # the backward twin is not repeated
    assert "Hz" in ax.get_xlabel() and "mm" in ax.get_ylabel()
    assert {"forward sweep (up)", "backward sweep (down)"} <= {t.get_text() for t in ax.get_legend().texts}
    path = tmp_path / "fr.png"
    fig.savefig(path, dpi=50)
    pixels = image.imread(path)
    assert pixels.shape[0] > 100 and pixels.shape[1] > 200
