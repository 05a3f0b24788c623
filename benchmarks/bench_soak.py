"""Soak: the device node in real time with recording and the live Rerun view, for a long time.

``mcdea_sim_node`` runs in ``realtime`` with ``internal_rate`` = ``sensor_rate``
(default 1 kHz), ``record_path`` (one ``.mcap`` file) and ``rerun_path``
(the live Rerun sink writing a ``.rrd``) for ``--minutes``, while this
process sends voltage commands at ``--command-rate`` (and, with
``--subscribe``, counts the readings of both lasers it receives over DDS:
a Python subscriber at 2 kHz of messages costs a good part of a core and,
on a loaded machine, loses readings itself, so it is off by default). It prints:

* the load average at the start and the end (2 shared cores: the wall-clock
  figures depend on it);
* the resident memory of the node process and of its Rerun worker process
  after ``--warmup`` seconds and at the end, and every ``--sample-every``
  seconds in between (flat, or growing how fast);
* loss: samples missing from the recording (gaps in the internal-sample
  index), the recorder's and the live view's dropped counts (and with
  ``--subscribe`` the readings this process received against those published);
* late ticks and slips (the node's diagnostics), beside those of the same
  node without recording or live view run for ``--baseline`` minutes just
  before (the machine's own share of late ticks at that load);
* then, on the recording: ``mcdea-sim replay FILE --compare`` (must be
  bit-identical) and ``mcdea-sim rerun-convert FILE OUT.rrd``, each its own
  process under GNU ``time``: wall and CPU time, x real time, peak memory.

Run: ``.venv/bin/python benchmarks/bench_soak.py [--minutes 30] [--internal-rate 1000]
[--command-rate 20] [--baseline 2] [--subscribe] [--dir DIR] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from node_session import SUB_QOS, VENV_BIN, Session


def timed(cmd: list[str]) -> tuple[float, int, str, float, int]:
    """Wall s, peak RSS kB, stdout, CPU s (user + system) and exit code of
    ``cmd`` run under GNU time (``replay --compare`` exits 1 when it differs)."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as out:
        proc = subprocess.run(["/usr/bin/time", "-o", out.name, "-f", "%e %M %U %S"] + cmd,
                              capture_output=True, text=True, check=False)
        wall, rss, user, system = out.read().split()[-4:]
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}: {proc.stderr[-500:]}")
    return float(wall), int(rss), proc.stdout, float(user) + float(system), proc.returncode


def rss_mb(pid: int) -> float | None:
    """Resident memory of process ``pid``, MB (None: gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    """Direct children of ``pid`` (the node's Rerun worker)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[1]) == pid:
                    out.append(int(entry))
            except (OSError, IndexError, ValueError):
                continue
    return out


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bare_node(rate: float, minutes: float) -> dict:
    """Late ticks of the node without recording or live view for ``minutes``."""
    session = Session({"internal_rate": str(rate), "sensor_rate": str(rate), "command_timeout": "0.0"},
                      subscribe_lasers=False)
    try:
        session.spin_until(lambda: float(session.diag.get("sim_time", "0")) > 0.0, timeout=300)
        first = dict(session.diag)
        session.spin_for(60.0 * minutes)
        last = dict(session.diag)
    finally:
        session.close()
    ticks = int(last["ticks"]) - int(first["ticks"])
    late = int(last["late_ticks"]) - int(first["late_ticks"])
    return {"ticks": ticks, "late_ticks": late, "late_fraction": late / ticks if ticks else None,
            "slips": int(last["slips"]) - int(first["slips"]), "load_average": os.getloadavg()[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="how long the node runs")
    parser.add_argument("--internal-rate", type=float, default=1000.0,
                        help="the node's internal (recorded) and sensor rate, Hz")
    parser.add_argument("--command-rate", type=float, default=20.0,
                        help="voltage commands per second over DDS (0: none)")
    parser.add_argument("--warmup", type=float, default=30.0, help="s before the first memory figure")
    parser.add_argument("--sample-every", type=float, default=60.0, help="s between memory samples")
    parser.add_argument("--baseline", type=float, default=2.0,
                        help="minutes of the bare node first (no recording, no live view; 0: none)")
    parser.add_argument("--subscribe", action="store_true",
                        help="count the readings received over DDS (costs CPU on this machine)")
    parser.add_argument("--dir", help="where the files go (default: a temporary directory, removed)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if not (args.minutes > 0 and args.internal_rate > 0 and args.command_rate >= 0):
        parser.error("--minutes and --internal-rate must be positive, --command-rate not negative")
    work = Path(args.dir or tempfile.mkdtemp(prefix="mcdea_bench_soak_"))
    work.mkdir(parents=True, exist_ok=True)
    mcap, live = work / "soak.mcap", work / "soak_live.rrd"
    for old in (mcap, live, work / "soak_converted.rrd"):
        if old.exists():
            old.unlink()
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from mcdea_ros.ros_interface import qos_profile
    from mcdea_sim.interface import COMMAND_QOS

    out: dict = {"minutes": args.minutes, "internal_rate_hz": args.internal_rate,
                 "command_rate_hz": args.command_rate}
    if args.baseline > 0:
        out["baseline"] = bare_node(args.internal_rate, args.baseline)
        b = out["baseline"]
        print(f"baseline {args.baseline:g} min, bare node: {b['late_ticks']} of {b['ticks']} ticks late "
              f"({b['late_fraction']:.2%}), {b['slips']} slips, load average {b['load_average']:.1f}",
              flush=True)
    out["load_average_start"] = os.getloadavg()
    session = Session({"internal_rate": str(args.internal_rate), "sensor_rate": str(args.internal_rate),
                       "record_path": str(mcap), "rerun_path": str(live),
                       "command_timeout": "0.0"}, subscribe_lasers=False)
    received = [0, 0]
    for side, name in enumerate(("I", "II") if args.subscribe else ()):
        session.node.create_subscription(   # raw: counted, not deserialized
            Range, f"laser_{name}/range", lambda m, side=side: received.__setitem__(side, received[side] + 1),
            SUB_QOS, raw=True)
    pub_ii = session.node.create_publisher(Float64, "membrane_II/voltage", qos_profile(COMMAND_QOS))
    pubs = [session.cmd, pub_ii]
    memory: list[tuple[float, float | None, float | None]] = []   # (s, node MB, worker MB)
    try:
        session.spin_until(lambda: float(session.diag.get("sim_time", "0")) > 0.0, timeout=300)
        start = time.monotonic()
        node_cpu0 = cpu_s(session.proc.pid)
        next_command, next_sample, sent = start, start + args.warmup, 0
        period = 1.0 / args.command_rate if args.command_rate > 0 else math.inf
        end = start + 60.0 * args.minutes
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_command:
                pubs[sent % 2].publish(Float64(data=1500.0 + 1000.0 * math.sin(0.7 * sent)))
                sent += 1
                next_command += period
            if now >= next_sample:
                workers = children(session.proc.pid)
                memory.append((now - start, rss_mb(session.proc.pid),
                               sum(rss_mb(w) or 0.0 for w in workers) if workers else None))
                print(f"  {now - start:7.0f} s: node {memory[-1][1]:.0f} MB, Rerun worker "
                      f"{memory[-1][2] or 0:.0f} MB, late ticks {session.diag.get('late_ticks')}, "
                      f"live view dropped {session.diag.get('rerun_dropped_rows')} rows", flush=True)
                next_sample += args.sample_every
            session.executor.spin_once(timeout_sec=min(0.005, max(0.0, next_command - now)))
        workers = children(session.proc.pid)
        memory.append((time.monotonic() - start, rss_mb(session.proc.pid),
                       sum(rss_mb(w) or 0.0 for w in workers) if workers else None))
        session.spin_for(1.5)            # the last diagnostics
        diag = dict(session.diag)
        node_cpu = cpu_s(session.proc.pid) - node_cpu0
        wall = time.monotonic() - start
    finally:
        session.close(timeout_s=300)
    out["load_average_end"] = os.getloadavg()
    out["memory_mb"] = [{"s": s, "node": n, "rerun_worker": w} for s, n, w in memory]
    out["node_cpu_per_wall_s"] = node_cpu / wall
    published = int(diag.get("samples_published", "0"))
    keys = ("late_ticks", "ticks", "slips", "slipped_time", "max_backlog_ms", "samples_published",
            "commands_received", "commands_accepted", "record_dropped_samples", "record_samples_written",
            "rerun_dropped_rows", "rerun_rows_sent", "rerun_rows_logged", "rerun_errors")
    out["diagnostics"] = {k: diag.get(k) for k in keys}
    out["dds_received"] = received if args.subscribe else None
    out["dds_loss_fraction"] = (1.0 - min(received) / published) if published and args.subscribe else None
    out["commands_sent"] = sent

    from mcdea_sim.recording import read
    recording = read(mcap)
    ns, _ = recording.readings[0]
    k = np.rint(ns * args.internal_rate / 1e9).astype(np.int64)
    recorded_s = float(ns[-1] - ns[0]) / 1e9 if len(ns) else 0.0
    out["recording"] = {"file_mb": mcap.stat().st_size / 1e6, "readings_per_laser": len(ns),
                        "recorded_s": recorded_s, "first_index": int(k[0]) if len(k) else None,
                        "missing_samples": int(k[-1] - k[0] + 1 - len(k)) if len(k) else None,
                        "commands_applied": recording.commands_applied,
                        "live_rrd_mb": live.stat().st_size / 1e6 if live.exists() else None}
    cli = str(VENV_BIN / "mcdea-sim")
    for name, cmd in (("replay --compare", [cli, "replay", str(mcap), "--compare"]),
                      ("rerun-convert", [cli, "rerun-convert", str(mcap), str(work / "soak_converted.rrd"),
                                         "--force"])):
        t_wall, rss, stdout, cpu, code = timed(cmd)
        row = {"wall_s": t_wall, "cpu_s": cpu, "peak_rss_mb": rss / 1024,
               "times_real_time_wall": recorded_s / t_wall, "times_real_time_cpu": recorded_s / cpu,
               "load_average": os.getloadavg()[0]}
        if name.startswith("replay"):
            row["bit_identical"] = code == 0 and "bit-identical" in stdout
            row["verdict"] = stdout.strip().splitlines()[-1]
        out[name] = row
    first, last = memory[0], memory[-1]
    print(f"soak {args.minutes:g} min, node at {args.internal_rate:g} Hz with record_path and rerun_path, "
          f"{sent} commands at {args.command_rate:g} Hz; load average {out['load_average_start'][0]:.1f} "
          f"-> {out['load_average_end'][0]:.1f} on {os.cpu_count()} cores")
    print(f"memory: node {first[1]:.0f} MB at {first[0]:.0f} s -> {last[1]:.0f} MB at {last[0]:.0f} s; "
          f"Rerun worker {first[2] or 0:.0f} -> {last[2] or 0:.0f} MB; node CPU "
          f"{out['node_cpu_per_wall_s']:.2f} core")
    d = out["diagnostics"]
    late_fraction = int(d["late_ticks"]) / int(d["ticks"]) if int(d["ticks"] or 0) else 0.0
    out["late_fraction"] = late_fraction
    print(f"ticks {d['ticks']}, late {d['late_ticks']} ({late_fraction:.2%}"
          + (f"; bare node {out['baseline']['late_fraction']:.2%}" if "baseline" in out else "")
          + f"), slips {d['slips']} ({d['slipped_time']} s), max backlog {d['max_backlog_ms']} ms")
    r = out["recording"]
    print(f"loss: recording {r['missing_samples']} samples missing of {r['readings_per_laser']} "
          f"({r['recorded_s']:.0f} s, {r['file_mb']:.0f} MB), recorder dropped "
          f"{d['record_dropped_samples']}, live view dropped {d['rerun_dropped_rows']} rows "
          f"(.rrd {r['live_rrd_mb'] or 0:.0f} MB)"
          + (f", DDS received {received} of {published} published (loss "
             f"{out['dds_loss_fraction']:.2e})" if out["dds_loss_fraction"] is not None else ""))
    for name in ("replay --compare", "rerun-convert"):
        row = out[name]
        extra = f", {'bit-identical' if row.get('bit_identical') else 'NOT bit-identical'}" \
            if "bit_identical" in row else ""
        print(f"{name}: {row['wall_s']:.1f} s wall ({row['times_real_time_wall']:.1f}x real time), "
              f"{row['cpu_s']:.1f} s CPU ({row['times_real_time_cpu']:.1f}x), peak {row['peak_rss_mb']:.0f} MB, "
              f"load {row['load_average']:.1f}{extra}")
    if args.json:
        print(json.dumps(out, indent=2))
    if not args.dir:
        shutil.rmtree(work)


if __name__ == "__main__":
    main()
