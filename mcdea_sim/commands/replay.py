"""``mcdea-sim replay``: re-simulate a recording (lockstep) and compare with it.

Errors are :class:`~mcdea_sim.recording.bag.RecordingError` (a
``ConfigError``): ``mcdea-sim`` prints the message and exits with code 2.
``replay --compare`` exits with 0 when the replay reproduces the recorded
readings (within ``--tolerance``, default 0: bit for bit), 1 when not
(:data:`~mcdea_sim.status.EXIT_OK`, :data:`~mcdea_sim.status.EXIT_DIFFERENT`);
its ``--json`` is strict JSON and carries the same verdict
(``comparison.reproduced``, ``exit_code``).
"""

from __future__ import annotations

import argparse
from typing import ClassVar

from .. import checks, status
from ..outputs import (
    SAMPLE_SUFFIXES,
    Output,
    check_space,
    sample_output_size,
    write_samples,
)
from .base import Command, scene_overrides


class ReplayCommand(Command):
    name = "replay"
    position = 90
    help = "re-simulate a recording (lockstep) and compare with it"
    description = ("Re-simulate a recording (a .mcap file or bag directory written by "
                   "`run --record` or the node's record_path) from its scene and recorded "
                   "commands. With --compare, report the largest difference from the recorded "
                   "readings. Exit codes: 0 the replay reproduces the recording (within --tolerance), "
                   "1 it differs, 2 the input cannot be read. --json prints strict JSON (no "
                   "NaN/Infinity: null with a reason).")
    parser_options: ClassVar = {"formatter_class": argparse.ArgumentDefaultsHelpFormatter}

    def add_arguments(self, p) -> None:
        p.add_argument("bag", help="recording: NAME.mcap or a bag directory with metadata.yaml")
        p.add_argument("--compare", action="store_true", help="compare the replayed readings with the recorded ones")
        p.add_argument("--tolerance", type=checks.number("--tolerance", "m", "largest accepted difference",
                                                         0.0, 1.0), default=0.0,
                       help="largest accepted difference, m")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="change the recorded scene, e.g. --set integrator.method=dopri5")
        p.add_argument("--out", help="write the replayed samples to .csv or .npz")
        p.add_argument("--force", action="store_true", help="replace an existing --out")
        p.add_argument("--json", action="store_true", help="print JSON")

    def run(self, args) -> int:
        from ..recording.reader import read  # the recording package: only here
        from ..recording.replay import compare, resimulate

        out = None
        if args.out and not args.compare:   # checked before the re-simulation, not after it
            out = Output("--out", args.out, SAMPLE_SUFFIXES, args.force)
        recording = read(args.bag)
        if out is not None:     # room for the replayed samples, before the re-simulation
            check_space("--out", args.out, sample_output_size(
                out.path.suffix, max([span[2] for span in recording.reading_span] or [0])))
        overrides = scene_overrides(args.set)
        summary = _describe(recording)
        code = status.EXIT_OK
        result = None
        if args.compare:
            result = compare(recording, overrides)
            summary["comparison"] = result.as_dict()
            within = result.identical or (sum(result.missing) == 0 and sum(result.compared) > 0
                                          and result.commands_late == 0
                                          and result.max_difference_m <= args.tolerance)
            code = status.EXIT_OK if within else status.EXIT_DIFFERENT
            summary["comparison"]["reproduced"] = within
            summary["exit_code"] = code
        elif out is not None:
            _, _, samples = resimulate(recording, overrides)
            with out.writing() as tmp:
                write_samples(tmp, samples)
            summary["replayed_samples"] = len(samples)
        if args.json:
            print(status.dumps(summary))
            return code
        print(f"{summary['recording']}: scene {summary['scene']}, {summary['integrator']}, "
              f"samples {summary['first_sample_s']} .. {summary['last_sample_s']} s, "
              f"{summary['commands_applied']} commands applied")
        for topic, t in summary["topics"].items():
            print(f"  {topic:32s} {t['type']:34s} {t['messages']:9d} messages")
        if result is not None:
            verdict = "bit-identical" if result.identical else "DIFFERENT"
            if not result.identical and code == status.EXIT_OK:
                verdict = f"within --tolerance {args.tolerance:g} m"
            late = (f", {result.commands_late} commands applied after their time"
                    if result.commands_late else "")
            first = (f", first at t = {result.first_difference_s:.6f} s"
                     if result.first_difference_s is not None else "")
            print(f"replay with {result.integrator} (recorded: {result.recorded_integrator}): {verdict}; "
                  f"largest difference {result.max_difference_m:.3e} m over {sum(result.compared)} "
                  f"readings ({sum(result.different)} differ, {sum(result.missing)} recorded samples "
                  f"not replayed{late}{first})")
        return code


def _describe(recording) -> dict:
    info = recording.info or {}
    ends = [span[1] for span in recording.reading_span if span[2]]
    starts = [span[0] for span in recording.reading_span if span[2]]
    return {"recording": str(recording.mcap_path), "complete": recording.complete,
            "profile": recording.profile, "scene": info.get("scene_name"),
            "integrator": info.get("integrator"), "internal_rate_hz": info.get("internal_rate_hz"),
            "source": info.get("source"),
            "topics": {t: {"type": ty, "messages": n} for t, (ty, n) in recording.topics.items()},
            "first_sample_s": min(starts) / 1e9 if starts else None,
            "last_sample_s": max(ends) / 1e9 if ends else None,
            "commands_applied": recording.commands_applied}
