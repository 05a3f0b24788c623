#!/usr/bin/env python3
"""Samples of every shipped scene, saved in one checkout and compared in another.

A change of the numerics (a method, the right-hand side's arithmetic, a
default tolerance) should move the shipped scenes' samples by no more than
it says. This runs each shipped scene for its own duration (``hard/one_hour``:
its first 60 s) with its own integrator and either saves the samples and
guard events (``save OUT.npz``) or compares them with a file saved before
(``compare OLD.npz``): the largest difference of the magnet positions, m,
whether the same samples are invalid, and the events (kinds and order, and
how far their times moved).

Usage, e.g. before and after a change::

    git stash; .venv/bin/python scripts/scene_samples.py save /tmp/before.npz
    git stash pop; .venv/bin/python scripts/scene_samples.py compare /tmp/before.npz

Exit code 1 when a scene's positions differ by more than ``--tolerance`` m
(default 1e-8) or its events are not the same kinds in the same order;
with ``--exact``, also when any column or event time differs in any bit
(a change that only moves code).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from mcdea_sim import scenes

#: longest simulated time of a scene here, s
LONGEST = 60.0


def run_all() -> dict[str, np.ndarray]:
    out = {}
    for name in scenes.shipped_scenes():
        scene = scenes.load(name)
        sim = scene.simulator()
        samples = sim.run(min(scene.run.duration, LONGEST))
        out[name] = samples.data
        out[name + ":events"] = np.array([f"{e.time!r} {e.kind} {e.side}" for e in sim.events])
    return out


def compare(now: dict[str, np.ndarray], before, tolerance: float, exact: bool = False) -> bool:
    ok = True
    for name in [k for k in now if not k.endswith(":events")]:
        a, b = now[name], before[name]
        ev_now = [e.split() for e in now[name + ":events"]]
        ev_before = [e.split() for e in before[name + ":events"]]
        same_kinds = [e[1:] for e in ev_now] == [e[1:] for e in ev_before]
        moved = max((abs(float(x[0]) - float(y[0])) for x, y in zip(ev_now, ev_before)),
                    default=0.0)
        if a.shape != b.shape:
            print(f"{name:24s} {a.shape[0]} samples, before {b.shape[0]}")
            ok = False
            continue
        finite = np.isfinite(a[:, 1:3]) & np.isfinite(b[:, 1:3])
        diff = float(np.max(np.abs(a[:, 1:3] - b[:, 1:3])[finite], initial=0.0))
        same_invalid = np.array_equal(np.isfinite(a), np.isfinite(b))
        print(f"{name:24s} max |d - d_before| {diff:8.2g} m; invalid samples "
              f"{'same' if same_invalid else 'DIFFER'}; {len(ev_now)} events, "
              f"{'same kinds and order' if same_kinds else 'OTHER KINDS'}"
              + (f", times moved by at most {moved:.2g} s" if same_kinds and ev_now else ""))
        ok &= diff <= tolerance and same_invalid and same_kinds
        if exact:
            identical = (np.array_equal(a, b, equal_nan=True)
                         and list(now[name + ":events"]) == list(before[name + ":events"]))
            print(f"{'':24s} every column and event time {'bit for bit the same' if identical else 'NOT IDENTICAL'}")
            ok &= identical
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("save", "compare"))
    parser.add_argument("path")
    parser.add_argument("--tolerance", type=float, default=1e-8, help="m (compare)")
    parser.add_argument("--exact", action="store_true",
                        help="compare: every column and every event time bit for bit")
    args = parser.parse_args()
    now = run_all()
    if args.mode == "save":
        np.savez(args.path, **now)
        return 0
    return 0 if compare(now, np.load(args.path), args.tolerance, args.exact) else 1


if __name__ == "__main__":
    sys.exit(main())
