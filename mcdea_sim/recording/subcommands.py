"""The recording subcommands of ``mcdea-sim`` (``run --record``, ``replay``, ``recover``).

Errors are :class:`~mcdea_sim.recording.bag.RecordingError` (a
``ConfigError``): ``mcdea-sim`` prints the message and exits with code 2.
``replay --compare`` exits with 0 when the replay reproduces the recorded
readings (within ``--tolerance``, default 0: bit for bit), 1 when not.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .. import checks, scenes, status
from ..outputs import (
    SAMPLE_SUFFIXES,
    Output,
    check_output_path,
    check_space,
    remove,
    sample_output_size,
    write_samples,
)
from .bag import RecordingError
from .reader import read
from .recorder import Recorder
from .recover import recover
from .replay import compare, record_run, resimulate


def run_recorded(path: str, scene, sim, duration: float, progress=None):
    """``mcdea-sim run SCENE --record PATH``: the offline run, recorded;
    ``(samples, error)``: a write error (disk full) does not stop the run,
    it is returned (a :class:`RecordingError`, None if none) once the
    recording is closed."""
    recorder = Recorder(path, scene, sim, source="offline", wait_when_behind=True)
    error = None
    try:
        samples = record_run(sim, duration, recorder, progress=progress)
    finally:
        try:
            recorder.close()
        except RecordingError as exc:
            error = exc
            error.write_error = recorder.error      # the OSError behind it (disk full)
    return samples, error


def _is_bag(path: Path) -> bool:
    """Whether a directory holds a bag and nothing else (metadata.yaml, .mcap files)."""
    entries = list(path.iterdir())
    return bool(entries) and all(e.is_file() and (e.name == "metadata.yaml" or e.suffix == ".mcap")
                                 for e in entries)


class RecordOutput:
    """The output of ``run --record PATH``, checked before the run and
    written whole or not at all: ``NAME.mcap`` is written to a temporary
    file and renamed; a bag directory ``NAME`` is made new and removed again
    when the recording fails. An existing recording is replaced only with
    ``force`` (the old one is kept until the new one is complete)."""

    def __init__(self, path: str | Path, force: bool = False, size: float = 0.0) -> None:
        self.path = Path(path)
        self.file = None
        self._old = None
        if self.path.suffix == ".mcap":
            self.file = Output("--record", self.path, (".mcap",), force, size)
            self.target = self.file.temporary
            return
        if self.path.exists():
            if not self.path.is_dir() or (any(self.path.iterdir()) and not _is_bag(self.path)):
                raise RecordingError(f"--record {path}: exists and is not a bag directory; choose "
                                     "a new bag name (or NAME.mcap for one file)")
            if any(self.path.iterdir()) and not force:
                raise RecordingError(f"--record {path}: a recording exists there; add --force to "
                                     "replace it")
        # the directory's parent must take a new directory (probe with the checks of a file)
        Output("--record", self.path.parent / f"{self.path.name}.mcap", (".mcap",), True, size)
        self.target = self.path

    def begin(self) -> None:
        """Move an old bag directory aside (restored if the new one fails)."""
        if self.file is None and self.path.exists():
            if any(self.path.iterdir()):
                self._old = self.path.with_name(f".{self.path.name}.old-{os.getpid()}")
                os.replace(self.path, self._old)
            else:
                self.path.rmdir()

    def commit(self) -> None:
        if self.file is not None:
            self.file.commit()
        elif self._old is not None:
            remove(self._old)

    def discard(self, error: BaseException) -> RecordingError:
        """Remove what was written (restore an old bag); the one-line error."""
        remove(self.target)
        if self._old is not None:
            os.replace(self._old, self.path)
        cause = getattr(error, "write_error", None) or error
        reason = cause.strerror if isinstance(cause, OSError) and cause.strerror else str(cause)
        return RecordingError(f"--record {self.path}: writing failed ({reason}); nothing written")


def _overrides(items) -> dict:
    return dict(scenes.parse_override(item) for item in (items or []))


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


def cmd_replay(args) -> int:
    out = None
    if args.out and not args.compare:   # checked before the re-simulation, not after it
        out = Output("--out", args.out, SAMPLE_SUFFIXES, args.force)
    recording = read(args.bag)
    if out is not None:     # room for the replayed samples, before the re-simulation
        check_space("--out", args.out, sample_output_size(
            out.path.suffix, max([span[2] for span in recording.reading_span] or [0])))
    overrides = _overrides(args.set)
    summary = _describe(recording)
    code = 0
    if args.compare:
        result = compare(recording, overrides)
        summary["comparison"] = result.as_dict()
        within = result.identical or (sum(result.missing) == 0 and sum(result.compared) > 0
                                      and result.max_difference_m <= args.tolerance)
        code = 0 if within else 1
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
    if args.compare:
        c = summary["comparison"]
        verdict = "bit-identical" if c["identical"] else "DIFFERENT"
        print(f"replay with {c['integrator']} (recorded: {c['recorded_integrator']}): {verdict}; "
              f"largest difference {c['max_difference_m']:.3e} m over {sum(c['compared'])} readings "
              f"({sum(c['different'])} differ, {sum(c['missing'])} recorded samples not replayed"
              + (f", first at t = {c['first_difference_s']:.6f} s" if c["first_difference_s"] is not None
                 else "") + ")")
    return code


def cmd_recover(args) -> int:
    out = Path(args.output)
    if out.suffix == ".mcap" or not out.exists():
        # checked before the input is read; recover checks an existing bag directory itself
        check_output_path("OUTPUT", out)
        if out.exists() and out.resolve() == Path(args.input).resolve():
            raise RecordingError(f"OUTPUT {out}: is the input; write the recovered copy elsewhere")
        if out.exists() and not args.force:
            raise RecordingError(f"OUTPUT {out}: exists; add --force to replace it")
        check_space("OUTPUT", out, _size(args.input))
    result = recover(args.input, args.output)
    if args.json:
        print(status.dumps(result))
        return 0
    state = "was complete" if result["complete_input"] else f"not complete: {result['stopped_at']}"
    print(f"{args.output}: {result['messages']} messages recovered, log time "
          f"{result['start_time_ns'] / 1e9:.6f} .. {result['end_time_ns'] / 1e9:.6f} s "
          f"(input {state})")
    if result["skipped_regions"] or result["dropped_messages_undefined_channel"]:
        print(f"skipped {result['skipped_bytes']} damaged bytes in {result['skipped_regions']} "
              f"region(s): {result['skipped_chunks']} chunks with "
              f"{result['skipped_messages_indexed']} messages (per their indexes); "
              f"{result['dropped_messages_undefined_channel']} messages on channels defined "
              "nowhere intact")
        for line in result["damage"]:
            print(f"  {line}")
    return 0


def _size(path: str) -> int:
    """Bytes of a recording (file or directory) to copy."""
    p = Path(path)
    try:
        if p.is_dir():
            return sum(f.stat().st_size for f in p.iterdir() if f.is_file())
        return p.stat().st_size
    except OSError:
        return 0


def add_parsers(sub) -> None:
    """Add ``replay`` and ``recover`` to the ``mcdea-sim`` subcommands."""
    p = sub.add_parser(
        "replay", help="re-simulate a recording (lockstep) and compare with it",
        description="Re-simulate a recording (a .mcap file or bag directory written by "
                    "`run --record` or the node's record_path) from its scene and recorded "
                    "commands. With --compare, report the largest difference from the recorded "
                    "readings; exit code 0 when they match within --tolerance, 1 when not.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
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
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser(
        "recover", help="rebuild a truncated recording (after a crash)",
        description="Copy every complete record of a truncated or damaged recording into a new, "
                    "indexed one (OUTPUT.mcap or a bag directory with metadata.yaml).")
    p.add_argument("input", help="the damaged recording (.mcap file or bag directory)")
    p.add_argument("output", help="the new recording: NAME.mcap or a new bag directory")
    p.add_argument("--force", action="store_true", help="replace an existing OUTPUT.mcap")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_recover)
