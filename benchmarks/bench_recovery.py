"""Reading recordings back: peak memory and time against the recording's length.

For each length (minutes of 2 lasers at ``--rate``, default 40 kHz) a recording is made
(``--source node``: ``mcdea_sim_node`` in free run as fast as it goes,
``record_path`` set, stopped by SIGINT once its sim time passes the length;
``--source offline``: ``mcdea-sim run paper_case_a --record``), then each
reader command runs ``--runs`` times as its own process under GNU ``time``:

* ``mcdea-sim replay BAG --compare`` (must say bit-identical),
* ``mcdea-sim recover BAG OUT.mcap``,
* ``mcdea-sim rerun-convert BAG OUT.rrd`` (streams: memory flat in the
  length; ``--convert-max`` minutes at most, default all),

and prints the median wall time, CPU time (user + system: on a shared
machine the wall time includes waiting for a core), peak resident memory,
and the real-time factors (recorded seconds per wall / CPU second). Baselines measured in
the same run: the peak memory of a process that only imports the reader and
loads the scene's kernel (what every command costs before it reads a byte),
and the ``mcap`` library's ``StreamReader`` iterating the shortest
recording's records (messages per second; our scan's rate beside it).

Run: ``.venv/bin/python benchmarks/bench_recovery.py [--minutes 1 5 20] [--runs 3]
[--rate 40000] [--source node|offline] [--dir DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VENV_BIN = Path(sys.executable).parent
RATE = 40_000.0


def timed(cmd: list[str]) -> tuple[float, int, str, float]:
    """Wall s, peak RSS kB, stdout and CPU s (user + system) of ``cmd``
    run under GNU time."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as out:
        proc = subprocess.run(["/usr/bin/time", "-o", out.name, "-f", "%e %M %U %S"] + cmd,
                              capture_output=True, text=True, check=False)
        wall, rss, user, system = out.read().split()[-4:]
    if proc.returncode not in (0,):
        raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}: {proc.stderr[-500:]}")
    return float(wall), int(rss), proc.stdout, float(user) + float(system)


def make_offline(path: Path, minutes: float, rate: float) -> float:
    start = time.monotonic()
    subprocess.run([str(VENV_BIN / "mcdea-sim"), "run", "paper_case_a", "--duration",
                    str(60 * minutes), "--set", f"run.sample_rate={rate:g}", "--record", str(path)],
                   check=True, capture_output=True)
    return time.monotonic() - start


def make_node(path: Path, minutes: float, rate: float) -> float:
    sys.path.insert(0, str(Path(__file__).parent))
    from node_session import Session
    start = time.monotonic()
    session = Session({"clock_mode": "free_run", "real_time_factor": "0.0",
                       "internal_rate": str(rate), "sensor_rate": str(min(rate, 1000.0)),
                       "record_path": str(path)}, subscribe_lasers=False)
    try:
        session.spin_until(lambda: float(session.diag.get("sim_time", "0")) >= 60 * minutes,
                           timeout=3600 * 4)
        dropped = session.diag.get("record_dropped_samples", "?")
    finally:
        session.close(timeout_s=120)
    print(f"  node recording: {dropped} samples dropped", flush=True)
    return time.monotonic() - start


def stream_reader_rate(path: Path) -> tuple[float, float]:
    """Messages per second: the mcap library's StreamReader, and our scan."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    from mcdea_sim.recording.mcap_scan import Chunk, walk
    start = time.perf_counter()
    with open(path, "rb") as f:
        n_lib = sum(1 for r in StreamReader(f).records if isinstance(r, Message))
    lib = n_lib / (time.perf_counter() - start)
    start = time.perf_counter()
    n_ours = sum(len(e) for e in walk(path) if isinstance(e, Chunk))
    ours = n_ours / (time.perf_counter() - start)
    assert n_lib == n_ours, (n_lib, n_ours)
    return lib, ours


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 5.0, 20.0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--source", choices=("node", "offline"), default="node")
    parser.add_argument("--rate", type=float, default=RATE,
                        help="internal (recorded) sample rate of the recordings, Hz")
    parser.add_argument("--convert-max", type=float, default=float("inf"),
                        help="longest recording (min) to run rerun-convert on")
    parser.add_argument("--dir", help="where the recordings go (default: a temporary directory)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    work = Path(args.dir or tempfile.mkdtemp(prefix="mcdea_bench_recovery_"))
    work.mkdir(parents=True, exist_ok=True)
    cli = str(VENV_BIN / "mcdea-sim")
    base = [sys.executable, "-c", ("from mcdea_sim import scenes; import mcdea_sim.recording, "
            "mcdea_sim.viz.convert; s = scenes.load('paper_case_a'); "
            f"s.simulator(sample_period=1 / {args.rate:g}).advance(0.001)")]
    baseline = [timed(base) for _ in range(args.runs)]
    out = {"load_average_start": os.getloadavg(), "rate_hz": args.rate,
           "baseline_import_and_kernel": {"wall_s": statistics.median(b[0] for b in baseline),
                                          "cpu_s": statistics.median(b[3] for b in baseline),
                                          "peak_rss_mb": statistics.median(b[1] for b in baseline) / 1024},
           "source": args.source, "rows": []}
    b = out["baseline_import_and_kernel"]
    print(f"baseline (imports + kernel): {b['wall_s']:.2f} s wall, {b['cpu_s']:.2f} s CPU, "
          f"{b['peak_rss_mb']:.0f} MB", flush=True)
    for minutes in args.minutes:
        bag = work / f"rec_{minutes:g}min_{args.rate:g}Hz_{args.source}.mcap"
        if not bag.exists():
            made = (make_node if args.source == "node" else make_offline)(bag, minutes, args.rate)
            print(f"{minutes:g} min: recorded in {made:.0f} s, {bag.stat().st_size / 1e6:.0f} MB",
                  flush=True)
        size_mb = bag.stat().st_size / 1e6
        from mcdea_sim.recording import read
        recording = read(bag)
        recorded_s = max(span[1] for span in recording.reading_span) / 1e9
        samples = recording.reading_span[0][2]
        print(f"{minutes:g} min: {recorded_s:.1f} s recorded, {samples} samples per laser "
              f"({samples / recorded_s:.0f} Hz)", flush=True)
        commands = {"replay --compare": [cli, "replay", str(bag), "--compare"],
                    "recover": [cli, "recover", str(bag), str(work / "recovered.mcap")]}
        if minutes <= args.convert_max:
            commands["rerun-convert"] = [cli, "rerun-convert", str(bag), str(work / "out.rrd")]
        for name, cmd in commands.items():
            runs = []
            for _ in range(args.runs):
                for leftover in (work / "recovered.mcap", work / "out.rrd"):
                    if leftover.exists():
                        leftover.unlink()
                runs.append(timed(cmd))
            if name.startswith("replay"):
                assert "bit-identical" in runs[-1][2], runs[-1][2]
            wall = statistics.median(r[0] for r in runs)
            rss = statistics.median(r[1] for r in runs) / 1024
            cpu = statistics.median(r[3] for r in runs)
            row = {"minutes": minutes, "recorded_s": recorded_s, "file_mb": size_mb,
                   "command": name, "wall_s": wall, "cpu_s": cpu, "peak_rss_mb": rss,
                   "times_real_time_wall": recorded_s / wall,
                   "times_real_time_cpu": recorded_s / cpu,
                   "walls": [r[0] for r in runs]}
            out["rows"].append(row)
            print(f"{recorded_s:7.0f} s {size_mb:7.0f} MB  {name:18s} {wall:7.1f} s wall "
                  f"({row['times_real_time_wall']:5.1f}x real time), {cpu:7.1f} s CPU "
                  f"({row['times_real_time_cpu']:5.1f}x)  peak {rss:6.0f} MB", flush=True)
        for leftover in (work / "recovered.mcap", work / "out.rrd"):
            if leftover.exists():
                leftover.unlink()
    shortest = work / f"rec_{min(args.minutes):g}min_{args.rate:g}Hz_{args.source}.mcap"
    lib, ours = stream_reader_rate(shortest)
    out["messages_per_s"] = {"mcap_stream_reader": lib, "mcdea_scan": ours}
    print(f"messages per second on {shortest.name}: mcap StreamReader {lib:,.0f}, "
          f"our scan {ours:,.0f} ({ours / lib:.0f}x)")
    out["load_average_end"] = os.getloadavg()
    print(f"load average {out['load_average_start'][0]:.1f} at the start, "
          f"{out['load_average_end'][0]:.1f} at the end ({os.cpu_count()} cores)")
    if args.json:
        print(json.dumps(out, indent=2))
    if not args.dir:
        shutil.rmtree(work)


if __name__ == "__main__":
    main()
