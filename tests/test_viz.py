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
from rrd import Rrd, RrdPlots
from scipy import ndimage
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
    # the beat envelope is the magnitude of the analytic signal (scipy) of d about its mean,
    # averaged over one period of the 63 Hz drive (scipy.ndimage)
    period_samples = round(1.0 / CASE_A_DRIVE_HZ / (out["t"][1] - out["t"][0]))
    for side in ("I", "II"):
        _, env = rrd.scalars(f"/timeseries/envelope/d_{side}")
        d = out[f"d_{side}"]
        ref = ndimage.uniform_filter1d(np.abs(sps.hilbert(d - d.mean())), period_samples, mode="nearest")
        np.testing.assert_allclose(env, 1e3 * ref, rtol=1e-9, atol=1e-12)
    # phase portrait: (d in mm, v in m/s) for every sample (stored as float32)
    times, pos = rrd.points("/phase/data/I")
    assert len(pos) == len(out["t"])
    np.testing.assert_allclose(pos[:, 0], out["d_I"] * 1e3, rtol=2e-7)
    np.testing.assert_allclose(pos[:, 1], out["v_I"], rtol=2e-7, atol=1e-9)


def test_poincare_points_are_once_per_drive_period(case_a_run):
    out, rrd = case_a_run
    times, pos = rrd.points("/poincare/data/I")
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
    plots = RrdPlots(rrd)
    spectra = plots.strips("/spectrum/data/d_I")
    # from the first window on: every 0.25 s from the start, the first ones over what there is
    assert spectra[0][0] * 1e-9 == pytest.approx(out["t"][0] + 0.25, abs=1e-6)
    assert len(spectra) == math.floor((out["t"][-1] - out["t"][0]) / 0.25 + 1e-9)
    at_ns, (curve,) = spectra[-1]
    at = at_ns * 1e-9
    freqs, amp = curve[:, 0], curve[:, 1]
    # independent: numpy FFT of the last second of d_I with a Hann window, amplitude-corrected
    window = (out["t"] > at - 1.0 - 1e-9) & (out["t"] <= at + 1e-9)
    x = out["d_I"][window]
    w = np.hanning(len(x))
    ref = 2e3 * np.abs(np.fft.rfft((x - x.mean()) * w)) / w.sum()
    ref_f = np.fft.rfftfreq(len(x), out["t"][1] - out["t"][0])
    np.testing.assert_allclose(freqs, ref_f[:len(freqs)], rtol=1e-6)     # float32 in the strip
    np.testing.assert_allclose(amp, ref[:len(freqs)], rtol=1e-5, atol=1e-7)
    # the x range: up to three times the drive frequency
    assert 3 * CASE_A_DRIVE_HZ - 1.5 <= freqs[-1] <= 3 * CASE_A_DRIVE_HZ
    # the primary response at the drive frequency dominates this spectrum
    assert abs(freqs[np.argmax(amp)] - CASE_A_DRIVE_HZ) <= 1.0
    # the marks are logged when they change and hold until then (what the viewer shows at a
    # time is the last one logged at or before it)
    (_, marks) = [m for m in plots.strips("/spectrum/data/marks/I") if m[0] <= at_ns][-1]
    names = [lab for t, _, lab in plots.labelled_points("/spectrum/data/marks/I/labels")
             if t <= at_ns][-1]
    assert names == ["f_I/2", "f_I", "2f_I"]
    for strip, ratio in zip(marks, (0.5, 1.0, 2.0)):
        assert abs(strip[0, 0] - ratio * CASE_A_DRIVE_HZ) < 0.05 * ratio
        assert strip[1, 1] >= 0.8 * amp.max()         # a line up to the top of the spectrum
    # membrane II is not driven: no marks for it
    assert not plots.strips("/spectrum/data/marks/II")
    # the peak of each spectrum is labelled with its frequency
    peaks = plots.labelled_points("/spectrum/data/d_I/peak")
    assert len(peaks) == len(spectra)
    at_peak, position, (label,) = peaks[-1]
    assert at_peak == at_ns and position[0, 0] == pytest.approx(freqs[np.argmax(amp)], rel=1e-6)
    assert label == f"d_I {amp.max():.3f} mm at {freqs[np.argmax(amp)]:.1f} Hz"


def _to_view(plots: RrdPlots, root: str, xy: np.ndarray) -> np.ndarray:
    translation, scale = plots.transform(root)
    return xy * scale[:2] + translation[:2]


@pytest.mark.parametrize("root", ["/phase", "/poincare"])
def test_phase_plots_have_axes_that_fit_the_data(case_a_run, root):
    """Every state lies inside the plot box and fills most of it; the tick
    labels sit where the transform puts their values."""
    from mcdea_sim.viz import plot2d
    _, rrd = case_a_run
    plots = RrdPlots(rrd)
    states = np.vstack([rrd.points(f"{root}/data/{side}")[1] for side in ("I", "II")])
    view = _to_view(plots, root, states)
    assert (view[:, 0] >= 0).all() and (view[:, 0] <= plot2d.BOX_W).all()
    assert (view[:, 1] >= 0).all() and (view[:, 1] <= plot2d.BOX_H).all()
    if root == "/phase":        # the orbit itself spans most of the box on both axes
        assert np.ptp(view[:, 0]) > 0.6 * plot2d.BOX_W and np.ptp(view[:, 1]) > 0.6 * plot2d.BOX_H
    (_, xticks, xlabels), = plots.labelled_points(f"{root}/axes/x_ticks", static=True)
    (_, yticks, ylabels), = plots.labelled_points(f"{root}/axes/y_ticks", static=True)
    values_x = np.array([float(v) for v in xlabels])
    values_y = np.array([float(v) for v in ylabels])
    np.testing.assert_allclose(_to_view(plots, root, np.column_stack([values_x, np.zeros_like(values_x)]))[:, 0],
                               xticks[:, 0], atol=1e-3)
    np.testing.assert_allclose(_to_view(plots, root, np.column_stack([np.zeros_like(values_y), values_y]))[:, 1],
                               yticks[:, 1], atol=1e-3)
    # y up: the largest velocity tick is the highest on screen (smallest view y)
    assert yticks[np.argmax(values_y), 1] < yticks[np.argmin(values_y), 1]
    titles = [plots.labelled_points(f"{root}/axes/{a}_title", static=True)[0][2][0] for a in ("x", "y")]
    assert titles == ["d (mm)", "v (m/s)"]


def test_series_are_drawn_with_min_max_aggregation(case_a_run):
    _, rrd = case_a_run
    plots = RrdPlots(rrd)
    series = [e for e in rrd.entities if e.startswith("/timeseries/")]
    assert len(series) == 8
    for entity in series:
        _, policy = plots.column(entity, "SeriesLines:aggregation_policy", static=True)
        assert policy == [[5]], entity         # rerun.components.AggregationPolicy.MinMax
        _, names = plots.column(entity, "SeriesLines:names", static=True)
        assert "(mm)" in names[0][0] or "(kV)" in names[0][0], entity


def test_beat_envelope_is_smooth(tmp_path):
    """Case (d): the response is at twice the 31/32 Hz drives and its
    analytic-signal magnitude ripples at the drive frequency; the logged
    envelope keeps the 2 Hz beat and loses that ripple."""
    npz, rrd_path = tmp_path / "d.npz", tmp_path / "d.rrd"
    cli("run", "paper_case_d", "--duration", "3", "--out", str(npz), "--rerun", str(rrd_path))
    out = np.load(npz)
    t, env = Rrd(rrd_path).scalars("/timeseries/envelope/d_I")
    raw = 1e3 * np.abs(sps.hilbert(out["d_I"] - out["d_I"].mean()))
    steady = t * 1e-9 > 0.5

    def line(x, f):      # amplitude of the spectral line at f (Hz) of x, mm
        tt = t[steady] * 1e-9
        return 2 * abs(np.mean((x[steady] - x[steady].mean()) * np.exp(-2j * np.pi * f * tt)))

    assert line(raw, 31.0) > 0.05                    # the ripple is there before the filter
    assert line(env, 31.0) < 0.1 * line(raw, 31.0)
    assert line(env, 2.0) > 0.9 * line(raw, 2.0)     # the beat keeps its swing


def _blueprint(rrd: Rrd) -> tuple[set[str], dict]:
    """(view origins, time panel settings) of the stored blueprint."""
    blueprints = rrd.reader.blueprints()
    assert len(blueprints) == 1
    store = rrd.reader.stream(store=blueprints[0]).collect()
    origins, panel = set(), {}
    for entity in store.schema().entity_paths():
        tbl = store.reader(index="blueprint", contents=entity).to_arrow_table()
        if entity.startswith("/view/") and entity.count("/") == 2:
            for cell in tbl[f"{entity}:ViewBlueprint:space_origin"].to_pylist():
                if cell:
                    origins.add(cell[0] if isinstance(cell, list) else cell)
        if entity == "/time_panel":
            for column in tbl.column_names:
                cells = [c for c in tbl[column].to_pylist() if c]
                if ":" in column and cells:
                    panel[column.rsplit(":", 1)[1]] = cells[-1][0] if isinstance(cells[-1], list) else cells[-1]
    return origins, panel


def test_run_blueprint_lays_out_the_run_views_only(case_a_run):
    _, rrd = case_a_run
    origins, panel = _blueprint(rrd)
    assert origins == {"/timeseries/displacement", "/timeseries/modes", "/timeseries/envelope",
                       "/timeseries/voltage", "/spectrum", "/phase", "/poincare", "/notes", "/events"}
    assert panel["timeline"] == "sim_time"
    assert panel["play_state"] == 3       # Following: a finished recording opens at its end
    # every view's entities are in the recording (no empty panels)
    for origin in origins - {"/events"}:
        assert any(e == origin or e.startswith(origin + "/") for e in rrd.entities), origin


def test_sweep_recording_labels_the_peaks_of_the_json(tmp_path):
    rrd_path, npz = tmp_path / "sweep.rrd", tmp_path / "sweep.npz"
    proc = cli("sweep", "paper_case_a", "--from", "20", "--to", "100", "--rate", "4",
               "--both-directions", "--json", "--rerun", str(rrd_path), "--out", str(npz))
    report = json.loads(proc.stdout)
    out = np.load(npz)       # the forward sweep's samples
    rrd = Rrd(rrd_path)
    plots = RrdPlots(rrd)
    expected = {"forward": report["peaks"], "backward": report["return_sweep"]["peaks"]}
    assert expected["forward"] and expected["backward"]
    # time series of both directions, each sweep from t = 0
    times, d_i = rrd.scalars("/forward/timeseries/displacement/d_I")
    np.testing.assert_allclose(d_i, out["d_I"] * 1e3, rtol=1e-15)
    back_t, back = rrd.scalars("/backward/timeseries/displacement/d_I")
    assert len(back) == len(d_i) and back_t[0] == times[0]
    assert not np.array_equal(back, d_i)
    _, f_fwd = rrd.scalars("/forward/timeseries/drive/f")
    _, f_bwd = rrd.scalars("/backward/timeseries/drive/f")
    assert f_fwd[0] < 21 and f_fwd[-1] > 99 and f_bwd[0] > 99 and f_bwd[-1] < 21
    (_, labels, texts), = plots.labelled_points("/frequency_response/data/labels", static=True)
    for direction, peaks in expected.items():
        (_, positions, _), = plots.labelled_points(f"/frequency_response/data/peaks/{direction}", static=True)
        np.testing.assert_allclose(positions, [[p["drive_hz"], p["amplitude_m"] * 1e3] for p in peaks],
                                   rtol=1e-6)
        (_, (curve,)), = plots.strips(f"/frequency_response/data/{direction}", static=True)
        for peak in peaks:
            # a label names the peak's frequency, harmonic and mode
            text = next(x for x in texts if f"{direction} {peak['drive_hz']:.2f} Hz" in x)
            assert peak["mode"] in text and {"super": "superharmonic", "primary": "primary"}[peak["harmonic"]] in text
            # the marker sits on the plotted curve: largest amplitude within 0.75 Hz
            # (the backward sweep rings after its jump: secondary peaks 1.4 Hz apart)
            near = np.abs(curve[:, 0] - peak["drive_hz"]) < 0.75
            assert curve[near, 1].max() == pytest.approx(peak["amplitude_m"] * 1e3, rel=0.15)
    # every label above its peak, inside the plot's y range
    from mcdea_sim.viz import plot2d
    translation, scale = plots.transform("/frequency_response")
    view_y = labels[:, 1] * scale[1] + translation[1]
    assert (view_y >= 0).all() and (view_y <= plot2d.BOX_H).all()
    _, (table,) = plots.column("/peak_table", "TextDocument:text", static=True)
    assert table[0].count("| forward |") == len(expected["forward"])
    assert table[0].count("| backward |") == len(expected["backward"])
    origins, _ = _blueprint(rrd)
    assert origins == {"/forward/timeseries/displacement", "/backward/timeseries/displacement", "/",
                       "/frequency_response", "/peak_table", "/notes", "/events"}
    assert not {"/spectrum", "/phase", "/poincare"} & {e.split("/data")[0] for e in rrd.entities}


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
    assert len(RrdPlots(rrd).strips("/spectrum/data/d_I")) >= 4      # from 0.25 s on, every 0.25 s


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


def _write_jittered_mcap(path: Path, t: np.ndarray, d: list[np.ndarray], sensor: LaserParams,
                         commands) -> None:
    """Laser I stamped at ``t``, laser II 0.4 ms later; each message logged
    0-2 ms after its stamp, in log-time order (so the stamps are a little out
    of order), in chunks of 4 kB (many chunks); REP 117 values on both."""
    from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    Range, Header = ts.types["sensor_msgs/msg/Range"], ts.types["std_msgs/msg/Header"]
    Time, Float64 = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Float64"]
    rng = np.random.default_rng(3)
    messages = []
    sign = (-1.0, 1.0)
    for side in (0, 1):
        for k, tk in enumerate(t):
            stamp = round((tk + 0.4e-3 * side) * 1e9)
            reading = sensor.standoff + sign[side] * d[side][k]
            if (side, k) in ((0, 7), (1, 900)):
                reading = (math.inf, math.nan)[side]
            msg = Range(Header(Time(stamp // 10**9, stamp % 10**9), f"laser_{side}"), 1,
                        sensor.field_of_view, sensor.min_range, sensor.max_range, reading, 0.0)
            log = stamp + int(rng.integers(0, 2_000_000))
            messages.append((log, f"/laser_{('I', 'II')[side]}/range",
                             ts.serialize_cdr(msg, "sensor_msgs/msg/Range")))
    for when, volts in commands:
        messages.append((round(when * 1e9), "/membrane_I/voltage",
                         ts.serialize_cdr(Float64(float(volts)), "std_msgs/msg/Float64")))
    messages.sort(key=lambda m: m[0])
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096)
        w.start(profile=Profile.ROS2, library="test_viz")
        channels = {}
        for msgtype, topics in (("sensor_msgs/msg/Range", ("/laser_I/range", "/laser_II/range")),
                                ("std_msgs/msg/Float64", ("/membrane_I/voltage",))):
            text, _ = ts.generate_msgdef(msgtype, ros_version=2)
            sid = w.register_schema(name=msgtype, encoding=SchemaEncoding.ROS2, data=text.encode())
            for topic in topics:
                channels[topic] = w.register_channel(topic=topic, message_encoding=MessageEncoding.CDR,
                                                     schema_id=sid)
        for log, topic, data in messages:
            w.add_message(channels[topic], log_time=log, publish_time=log, data=data)
        w.finish()


def test_rerun_convert_streams_the_values_of_the_whole_recording(tmp_path, monkeypatch):
    """A foreign recording in many small chunks, the lasers at different times and a
    little out of order, converted in blocks of 97 rows: every displacement,
    interpolated displacement, velocity and held voltage is what numpy gives on
    the whole recording at once, and the same as converting it in the default blocks."""
    pytest.importorskip("rosbags")
    from mcdea_sim.sensor import SIGN
    from mcdea_sim.viz import convert
    samples = _simulated(2.0, 1e-3).run(2.0)
    t, d = samples.t, [samples.column("d_I"), samples.column("d_II")]
    sensor = LaserParams()
    commands = [(0.3, 1000.0), (1.25, 2500.0)]
    _write_jittered_mcap(tmp_path / "in.mcap", t, d, sensor, commands)
    convert.convert(tmp_path / "in.mcap", tmp_path / "whole_blocks.rrd")
    monkeypatch.setattr(convert, "FEED_ROWS", 97)
    monkeypatch.setattr(convert, "HOLDBACK_S", 0.05)
    summary = convert.convert(tmp_path / "in.mcap", tmp_path / "small_blocks.rrd")
    assert summary["samples"] == len(t) and summary["late_readings"] == 0
    # the reference: numpy on the whole recording (float32 readings, as recorded)
    ranges = [np.float32(sensor.standoff + SIGN[k] * d[k]).astype(float) for k in (0, 1)]
    ranges[0][7], ranges[1][900] = math.inf, math.nan
    disp = [np.where(np.isfinite(r), (r - sensor.standoff) * SIGN[k], np.nan)
            for k, r in enumerate(ranges)]
    t_i, t_ii = np.rint(t * 1e9) * 1e-9, np.rint((t + 0.4e-3) * 1e9) * 1e-9   # the stamps, s
    ref_d = [disp[0], np.interp(t_i, t_ii, disp[1], left=np.nan, right=np.nan)]
    ref_v = [np.gradient(x, t_i) for x in ref_d]
    ref_phi = np.select([t >= 1.25, t >= 0.3], [2500.0, 1000.0], np.nan)
    small, whole = Rrd(tmp_path / "small_blocks.rrd"), Rrd(tmp_path / "whole_blocks.rrd")
    for side, name in enumerate(("d_I", "d_II")):
        times, values = small.scalars(f"/timeseries/displacement/{name}")
        assert np.abs(times - np.rint(t * 1e9)).max() <= 1
        np.testing.assert_array_equal(np.isnan(values), np.isnan(ref_d[side]))
        np.testing.assert_array_equal(values, ref_d[side] * 1e3, err_msg=name)
        _, positions = small.points(f"/phase/data/{('I', 'II')[side]}")
        finite = np.isfinite(ref_v[side])
        assert len(positions) == len(t)
        np.testing.assert_allclose(positions[finite, 1], ref_v[side][finite], rtol=2e-6, atol=1e-9)
        _, same = whole.scalars(f"/timeseries/displacement/{name}")
        np.testing.assert_array_equal(values, same)
        assert np.array_equal(small.points(f"/phase/data/{('I', 'II')[side]}")[1],
                              whole.points(f"/phase/data/{('I', 'II')[side]}")[1], equal_nan=True)
    _, phi = small.scalars("/timeseries/voltage/phi_I")
    np.testing.assert_array_equal(phi, ref_phi * 1e-3)


def test_rerun_convert_envelope_has_no_edge_at_the_block_boundaries(tmp_path, monkeypatch):
    """Converted in blocks of 0.5 s, the beat envelope is scipy's on the whole
    recording (away from its two ends): each block's envelope sees a second of
    what follows (without that, the analytic signal's edge effect made a spike
    of about 9 % at every block boundary)."""
    from mcdea_sim.recording import Recorder, record_run
    from mcdea_sim.viz import convert
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1e-3)
    with Recorder(tmp_path / "a.mcap", scene, sim) as recorder:
        record_run(sim, 6.0, recorder)
    monkeypatch.setattr(convert, "FEED_ROWS", 500)
    convert.convert(tmp_path / "a.mcap", tmp_path / "a.rrd")
    rrd = Rrd(tmp_path / "a.rrd")
    t, d = rrd.scalars("/timeseries/displacement/d_I")
    _, env = rrd.scalars("/timeseries/envelope/d_I")
    ref = ndimage.uniform_filter1d(np.abs(sps.hilbert(d - d.mean())), round(1 / CASE_A_DRIVE_HZ / 1e-3),
                                   mode="nearest")
    middle = (t > 2e9) & (t < t[-1] - 2e9)
    assert np.max(np.abs(env[middle] - ref[middle])) < 1e-3 * ref[middle].mean()


def test_rerun_convert_refuses_an_existing_output_and_leaves_no_partial_file(tmp_path, capsys):
    from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    from mcdea_sim.cli import main
    sim = _simulated(0.3, 1e-3)
    samples = sim.run(0.3)
    mcap_path, out = tmp_path / "in.mcap", tmp_path / "out.rrd"
    _write_mcap(mcap_path, samples.t, [samples.column("d_I"), samples.column("d_II")], [[], []],
                LaserParams())
    out.write_bytes(b"someone's file")
    assert main(["rerun-convert", str(mcap_path), str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "exists" in lines[0] and "--force" in lines[0], lines
    assert out.read_bytes() == b"someone's file"
    assert main(["rerun-convert", str(mcap_path), str(out), "--force"]) == 0
    assert len(Rrd(out).scalars("/timeseries/displacement/d_I")[1]) == len(samples.t)
    # a recording that fails while it is converted (a reading that does not decode) leaves
    # neither the output nor a temporary file
    text, _ = get_typestore(Stores.ROS2_JAZZY).generate_msgdef("sensor_msgs/msg/Range", ros_version=2)
    broken = tmp_path / "broken.mcap"
    with open(broken, "wb") as f:
        w = Writer(f)
        w.start(profile=Profile.ROS2, library="test_viz")
        sid = w.register_schema(name="sensor_msgs/msg/Range", encoding=SchemaEncoding.ROS2,
                                data=text.encode())
        cid = w.register_channel(topic="/laser_I/range", message_encoding=MessageEncoding.CDR,
                                 schema_id=sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00short")
        w.finish()
    capsys.readouterr()
    assert main(["rerun-convert", str(broken), str(tmp_path / "b.rrd")]) == 2
    err = capsys.readouterr().err
    assert "does not decode" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.mcap", "in.mcap", "out.rrd"]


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
    # one label (the backward twin is not repeated), on the peak, naming its frequency,
    # harmonic and mode
    (label,) = ax.texts
    assert label.xy == pytest.approx((peak.drive_hz, peak.amplitude_m * 1e3))
    freq_line, harmonic_line, mode_line = label.get_text().split("\n")
    assert float(freq_line.removesuffix(" Hz")) == pytest.approx(peak.drive_hz, abs=0.05)
    assert harmonic_line.startswith(peak.harmonic) and mode_line == peak.mode
    assert "Hz" in ax.get_xlabel() and "mm" in ax.get_ylabel()
    assert {"forward sweep (up)", "backward sweep (down)"} <= {t.get_text() for t in ax.get_legend().texts}
    path = tmp_path / "fr.png"
    fig.savefig(path, dpi=50)
    pixels = image.imread(path)
    assert pixels.shape[0] > 100 and pixels.shape[1] > 200
