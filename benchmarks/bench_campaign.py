#!/usr/bin/env python3
"""Points per second of a campaign of steady points (2 simulated s each).

paper_case_b over a grid of AC/DC ratio x drive frequency, steady
experiment with 1 s settling and a 1 s window (2 s simulated per point, its
analysis included). Each way is timed ``--runs`` times (median, min, max),
all of them on the same points, in this order each round so load on this
shared machine hits all alike:

- serial: one simulator per point, run and analysed one after the other,
  in this process;
- ensemble, 1 thread: blocks of ``--chunk`` points, one ensemble call each
  (``campaign.compute_block``), in this process on one core;
- ensemble, all threads: the same with numba's threads on every core;
- LocalCluster: ``campaign.run`` on a LocalCluster of one worker process
  per core (started once, outside the timing; the store written as the
  command writes it);

then the Dask overhead per chunk (a no-op task of the same size through the
same cluster, and the client's store write of one block), the command
itself on ``--goal`` points (``mcdea-sim campaign ... --workers 2``, wall
time of the whole process: start-up, LocalCluster, compute, store), and an
estimate for 10^6 points on K machines from these numbers.

Usage: ``source scripts/env.sh; python benchmarks/bench_campaign.py [--runs 3]``
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mcdea_sim import scenes
from mcdea_sim.studies import campaign


def _grid(points: int) -> list[campaign.Axis]:
    freqs = max(1, round(math.sqrt(points / 2)))
    ratios = max(1, points // freqs)
    return [campaign.parse_grid(f"drive.I.ratio=0.05:1.0:{ratios}"),
            campaign.parse_grid(f"drive.freq=30:90:{freqs}")]


def serial(spec: campaign.Campaign) -> None:
    """One simulator per point, as a loop over single runs would do."""
    opts = spec.options
    sizes = campaign.spec.extra_sizes(spec.experiment, opts)
    variables = campaign.result_variables(spec.experiment, opts)
    out = {name: np.full((1, *(sizes[d] for d in dims)), fill, dtype=dtype)
           for name, (dims, dtype, fill, _) in variables.items()}
    for index in np.ndindex(*spec.shape):
        overrides = {a.key: a.values[i] for a, i in zip(spec.axes, index)}
        scene = scenes.with_overrides(spec.scene, overrides)
        sim = scene.simulator(sample_period=1.0 / opts.sample_rate)
        samples = sim.run(opts.settle + opts.window)
        campaign.runner._steady_point(samples, sim, scene, opts, out, 0)


def ensemble(spec: campaign.Campaign, threads: int | None) -> None:
    payload = spec.payload()
    for block in campaign.blocks(spec.shape, spec.block_shape()):
        campaign.compute_block(payload, block, threads=threads or os.cpu_count())


def _noop_block(payload, block):
    """A task of a block's size that computes nothing (Dask's own cost)."""
    n = int(np.prod([e - s for s, e in block]))
    return {"amplitude": np.zeros((n, 2)), "done": np.ones(n, dtype=bool)}


def stats(values: list[float]) -> str:
    return f"median {statistics.median(values):7.3f} s (min {min(values):.3f}, max {max(values):.3f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--points", type=int, default=200, help="points per timed way")
    parser.add_argument("--chunk", type=int, default=32)
    parser.add_argument("--goal", type=int, default=1000, help="points of the command run (0: skip)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    cores = os.cpu_count() or 1
    spec = campaign.build("paper_case_b", {}, _grid(args.points), "steady",
                          {"settle": 1.0, "window": 1.0}, args.chunk)
    n = spec.size
    print(f"paper_case_b steady, 2 simulated s per point, {n} points ({spec.shape[0]} ratios x "
          f"{spec.shape[1]} frequencies), chunks of {args.chunk}, {cores} cores, "
          f"load average {os.getloadavg()[0]:.1f} at start")
    ensemble(campaign.build("paper_case_b", {}, _grid(4), "steady", {}, 4), 1)   # compile or load
    client, cluster = campaign.connect(None, cores)
    client.run(ensemble, campaign.build("paper_case_b", {}, _grid(4), "steady", {}, 4), 1)
    times: dict[str, list[float]] = {"serial": [], "ensemble, 1 thread": [],
                                     f"ensemble, {cores} threads": [],
                                     f"LocalCluster, {cores} workers": []}
    try:
        for run in range(args.runs):
            for label, call in (("serial", lambda: serial(spec)),
                                ("ensemble, 1 thread", lambda: ensemble(spec, 1)),
                                (f"ensemble, {cores} threads", lambda: ensemble(spec, cores))):
                start = time.perf_counter()
                call()
                times[label].append(time.perf_counter() - start)
            out = work / f"local{run}.zarr"
            start = time.perf_counter()
            campaign.run(spec, out, client=client)
            times[f"LocalCluster, {cores} workers"].append(time.perf_counter() - start)
            shutil.rmtree(out)
        base = statistics.median(times["serial"])
        print(f"\n{'way':28s} {'time':44s} {'points/s':>9s} {'x serial':>9s}")
        rates = {}
        for label, values in times.items():
            rates[label] = n / statistics.median(values)
            print(f"{label:28s} {stats(values):44s} {rates[label]:9.1f} {base / statistics.median(values):9.2f}")

        # Dask's overhead per chunk: no-op tasks of a block's size, one
        # after the other through the same cluster, and the client's write
        blocks = campaign.blocks(spec.shape, spec.block_shape())
        payload = spec.payload()
        per_task = []
        for _ in range(args.runs):
            start = time.perf_counter()
            futures = [client.submit(_noop_block, payload, b, pure=False) for b in blocks]
            client.gather(futures)
            per_task.append((time.perf_counter() - start) / len(blocks))
        out = work / "write.zarr"
        campaign.check_output(spec, out)
        campaign.create_store(spec, out)
        store = campaign.Store(out)
        arrays = campaign.compute_block(payload, blocks[0])
        start = time.perf_counter()
        for _ in range(20):
            store.write(blocks[0], arrays)
        write_s = (time.perf_counter() - start) / 20
        task_s = statistics.median(per_task)
        print(f"\nDask per chunk ({args.chunk} points): {task_s * 1e3:.1f} ms per no-op task "
              f"(median of {args.runs} rounds of {len(blocks)} tasks, {cores} workers), "
              f"{write_s * 1e3:.1f} ms to write a block into the store (client)")
    finally:
        client.close()
        cluster.close()

    if args.goal:
        goal = campaign.build("paper_case_b", {}, _grid(args.goal), "steady", {}, args.chunk)
        cmd = [str(Path(sys.executable).parent / "mcdea-sim"), "campaign", "paper_case_b",
               "--grid", f"drive.I.ratio=0.05:1.0:{goal.shape[0]}",
               "--grid", f"drive.freq=30:90:{goal.shape[1]}", "--chunk", str(args.chunk),
               "--workers", str(cores), "--out", str(work / "goal.zarr"), "--json"]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        print(f"\nthe command, {goal.size} steady points of 2 s on {cores} workers: {wall:.1f} s "
              f"wall (start-up and LocalCluster included; goal < 30 s)")

    per_core = rates["ensemble, 1 thread"]
    print(f"\nestimate for 10^6 points (one ensemble call per {args.chunk} points, "
          f"{per_core:.0f} points/s per core measured here, {cores} cores a machine;\n"
          f"the client writes every block: {write_s * 1e3:.1f} ms each, and the scheduler "
          f"about {task_s * 1e3:.1f} ms of overhead a task, so at most "
          f"{1 / (write_s + task_s):.0f} chunks/s whatever K):")
    chunks = 1e6 / args.chunk
    floor = chunks * (write_s + task_s)
    for k in (1, 10, 100, 1000):
        compute = 1e6 / (k * cores * per_core)
        print(f"  K = {k:4d}: compute {compute / 3600:8.2f} h, client/scheduler floor "
              f"{floor / 3600:.2f} h -> about {max(compute, floor) / 3600:.2f} h")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
