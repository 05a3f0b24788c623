"""Recording benchmark: 2 x 40 kHz laser readings, lossless, in real time.

1. Writer throughput (free running): 10 s of 40 kHz samples in 1 ms ticks
   (40 samples per call, as the node delivers them) through
   :class:`mcdea_sim.recording.Recorder` (background thread) against the
   baseline measured in the same run: ``mcap.writer.Writer`` with
   struct-packed CDR (the fastest path with the mcap library).
2. Real time: the simulator (paper_case_a, rk4) paced to the wall clock at
   40 kHz samples with 1 kHz ticks (:func:`mcdea_sim.pacing.run_paced`, the
   node's realtime loop), recorded; dropped samples (must be 0),
   largest writer backlog, CPU used per wall second with and without the
   recorder, file size per minute.

Run: ``.venv/bin/python benchmarks/bench_recording.py [--runs 3] [--realtime 10]``.
Prints medians of ``--runs`` runs.
"""

from __future__ import annotations

import argparse
import io
import statistics
import struct
import tempfile
import time
from pathlib import Path

import numpy as np

from mcdea_sim import scenes
from mcdea_sim.pacing import run_paced
from mcdea_sim.recording import Recorder, cdr, read
from mcdea_sim.simulator import Samples

RATE = 40_000.0
TICK = 0.001


def synthetic_ticks(seconds: float) -> list[Samples]:
    n = int(seconds * RATE)
    t = np.arange(1, n + 1) / RATE
    data = np.zeros((n, 7))
    data[:, 0] = t
    data[:, 1] = 1e-3 * np.sin(2 * np.pi * 63 * t)
    data[:, 2] = 0.8e-3 * np.sin(2 * np.pi * 63 * t + 0.3)
    per = int(RATE * TICK)
    return [Samples(data[i:i + per], np.ones(len(data[i:i + per]), bool)) for i in range(0, n, per)]


def bench_recorder(ticks, tmp: Path, k: int) -> dict:
    scene = scenes.load("paper_case_a")
    sim = scene.simulator(sample_period=1.0 / RATE)
    path = tmp / f"w{k}.mcap"
    t0 = time.perf_counter()
    rec = Recorder(path, scene, sim)
    caller = 0.0
    for s in ticks:
        c0 = time.perf_counter()
        rec.on_samples(s)
        caller += time.perf_counter() - c0
    rec.close()
    wall = time.perf_counter() - t0
    n = sum(len(s) for s in ticks)
    assert rec.dropped_samples == 0 and rec.samples_written == n
    return {"msgs_per_s": 2 * n / wall, "caller_us_per_tick": caller / len(ticks) * 1e6,
            "bytes": path.stat().st_size}


def bench_mcap_library(ticks) -> dict:
    """Baseline: mcap.writer.Writer, each Range packed with struct (the fastest
    way with the mcap library)."""
    from mcap.writer import CompressionType, Writer
    scene = scenes.load("paper_case_a")
    sensor = scene.sensor
    out = io.BytesIO()
    t0 = time.perf_counter()
    w = Writer(out, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    w.start(profile="ros2", library="baseline")
    sid = w.register_schema("sensor_msgs/msg/Range", "ros2msg", cdr.DEFINITIONS[cdr.RANGE].encode())
    packers, channels = [], []
    for side, fid in enumerate(("laser_I", "laser_II")):
        raw = fid.encode() + b"\x00"
        pad = (-(12 + len(raw) + 1)) % 4
        packers.append((struct.Struct(f"<4siiI{len(raw)}sB{pad}x5f"), raw))
        channels.append(w.register_channel(f"/laser_{('I', 'II')[side]}/range", "cdr", sid))
    from mcdea_sim.sensor import displacement_to_range
    n = 0
    for s in ticks:
        ns = np.rint(s.t * 1e9).astype(np.int64)
        readings = [displacement_to_range(s.data[:, 1 + side], side, sensor, s.valid)
                    for side in (0, 1)]
        for row in range(len(s)):
            t_ns = int(ns[row])
            sec, nsec = divmod(t_ns, 1_000_000_000)
            for side in (0, 1):
                st, raw = packers[side]
                data = st.pack(b"\x00\x01\x00\x00", sec, nsec, len(raw), raw, 1,
                               sensor.field_of_view, sensor.min_range, sensor.max_range,
                               readings[side][row], 0.0)
                w.add_message(channels[side], t_ns, data, t_ns, n)
                n += 1
    w.finish()
    wall = time.perf_counter() - t0
    return {"msgs_per_s": n / wall, "bytes": len(out.getvalue())}


def realtime(seconds: float, record: Path | None) -> dict:
    scene = scenes.load("paper_case_a")
    warm = scene.simulator(sample_period=1.0 / RATE)
    warm.advance(0.002)
    sim = scene.simulator(sample_period=1.0 / RATE)
    rec = Recorder(record, scene, sim) if record is not None else None
    cpu0 = time.process_time()
    # the node's realtime loop (mcdea_sim.pacing), catching up fully: nothing skipped
    run = run_paced(sim, seconds, rec.on_samples if rec is not None else None, publish_period=TICK)
    samples, worst_lag = run.samples, run.worst_lag
    loop_cpu = time.process_time() - cpu0
    out = {"samples": samples, "worst_lag_ms": worst_lag * 1e3, "cpu_per_wall_s": loop_cpu / seconds}
    if rec is not None:
        rec.close()
        out.update(dropped=rec.dropped_samples, max_backlog=rec.max_backlog_seen,
                   written=rec.samples_written, bytes=record.stat().st_size,
                   cpu_per_wall_s=(time.process_time() - cpu0) / seconds)
        recording = read(record)
        out["read_back"] = len(recording.readings[0][0])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=10.0, help="throughput data, s at 40 kHz")
    parser.add_argument("--realtime", type=float, default=10.0, help="real-time run, wall s")
    args = parser.parse_args()
    ticks = synthetic_ticks(args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ours = [bench_recorder(ticks, tmp, k) for k in range(args.runs)]
        base = [bench_mcap_library(ticks) for _ in range(args.runs)]
        m_ours = statistics.median(r["msgs_per_s"] for r in ours)
        m_base = statistics.median(r["msgs_per_s"] for r in base)
        print(f"throughput, {args.seconds:g} s of 2 x 40 kHz ({2 * args.seconds * RATE:.0f} msgs), "
              f"median of {args.runs}:")
        print(f"  mcdea_sim Recorder       {m_ours:12,.0f} msg/s  "
              f"({m_ours / (2 * RATE):.1f}x real time; caller {statistics.median(r['caller_us_per_tick'] for r in ours):.1f} us per 1 ms tick)")
        print(f"  mcap.writer.Writer base  {m_base:12,.0f} msg/s  ({m_base / (2 * RATE):.1f}x real time)")
        print(f"  ratio                    {m_ours / m_base:12.1f}x")
        print(f"  file: ours {ours[0]['bytes'] / (2 * args.seconds * RATE):.1f} B/msg, "
              f"baseline {base[0]['bytes'] / (2 * args.seconds * RATE):.1f} B/msg (zstd)")
        plain = [realtime(args.realtime, None) for _ in range(args.runs)]
        recorded = [realtime(args.realtime, tmp / f"rt{k}.mcap") for k in range(args.runs)]
        print(f"real time: paper_case_a rk4, 40 kHz samples, 1 kHz ticks, {args.realtime:g} s wall, "
              f"median of {args.runs}:")
        for r in recorded:
            print(f"  recorded {r['written']} samples, read back {r['read_back']}, dropped {r['dropped']}, "
                  f"max backlog {r['max_backlog']} samples, worst lag {r['worst_lag_ms']:.1f} ms")
        cpu_plain = statistics.median(r["cpu_per_wall_s"] for r in plain)
        cpu_rec = statistics.median(r["cpu_per_wall_s"] for r in recorded)
        print(f"  CPU per wall second: simulation alone {cpu_plain:.3f}, with recording {cpu_rec:.3f} "
              f"(recording costs {cpu_rec - cpu_plain:.3f} core)")
        mb_min = statistics.median(r["bytes"] / r["written"] for r in recorded) * RATE * 60 / 1e6
        print(f"  file size: {mb_min:.1f} MB per minute (both lasers at 40 kHz, zstd)")
        print(f"  dropped samples, all runs: {sum(r['dropped'] for r in recorded)}")


if __name__ == "__main__":
    main()
