"""``mcdea-sim run``: a scene offline, its samples written or summarised.

One run streams its samples chunk by chunk (one chunk in memory at a
time) unless an output needs them all (``--out .npz``, ``--rerun``,
``--record``); ``--each`` runs every combination of values as one lane of
an ensemble (one compiled call). ``--record`` writes a ROS 2 bag the
replay and the readers of others open (:class:`RecordOutput`: whole or
not at all).
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import checks, scenes, status
from ..model import SAMPLE_COLUMNS
from ..outputs import (
    RRD_FAILURES,
    SAMPLE_SUFFIXES,
    Output,
    remove,
    sample_output_size,
    write_samples,
)
from ..params import ConfigError, check_field
from ..studies import experiments
from .base import Command, Progress, check_rrd, rrd_size, scene_overrides

if TYPE_CHECKING:
    from ..recording.bag import RecordingError


class RunCommand(Command):
    name = "run"
    position = 30
    help = "offline run of a scene"
    description = "Run a scene offline and write or summarise the response."

    def add_arguments(self, p) -> None:
        p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
        p.add_argument("--duration", type=checks.field("--duration", scenes.RunParams, "duration"),
                       help="simulated seconds (default: the scene's run.duration)")
        p.add_argument("--out",
                       help="write samples t,d_I,d_II,v_I,v_II,phi_I,phi_II (SI) to .csv or .npz")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a scene field, e.g. --set effects.viscosity.eta=100")
        p.add_argument("--json", action="store_true", help="print a JSON summary")
        p.add_argument("--each", action="append", metavar="KEY=V1,V2,...",
                       help="run one lane per value (repeat for a grid of every combination) as one "
                            "ensemble: one compiled call, lanes in parallel; summary per lane "
                            "(amplitude over the second half), --out .npz with a lane axis")
        p.add_argument("--rerun", metavar="OUT.rrd",
                       help="write a Rerun recording (open it with `rerun OUT.rrd`)")
        p.add_argument("--record", metavar="OUT.mcap",
                       help="record readings of every sample to a ROS 2 bag: OUT.mcap (one MCAP "
                            "file) or a new bag directory OUT (OUT/OUT_0.mcap + metadata.yaml)")
        p.add_argument("--commands", metavar="FILE.yaml",
                       help="timed commands as the device node takes them: a YAML list of "
                            "{time: S, membrane: I|II, volts: V} (held from then on) and "
                            "{time: S, membrane: I|II, waveform: {dc, amplitude, frequency, "
                            "phase, sweep_rate, sweep_to, ramp_time}} (a function generator's "
                            "setting from then on, continuing the running phase)")
        p.add_argument("--force", action="store_true",
                       help="replace an existing --out, --rerun or --record output")

    def run(self, args) -> int:
        scene = scenes.load(args.scene, scene_overrides(args.set))
        duration = _run_option("duration", args.duration if args.duration is not None
                               else scene.run.duration)
        if args.each:
            if args.record or args.rerun:
                raise ConfigError("--each runs an ensemble: --record and --rerun take a single run")
            return run_each(args, scene, duration)
        check_rrd(args.rerun)
        commands = (experiments.read_command_file(args.commands,
                                                max_frequency=0.5 * scene.run.sample_rate)
                    if args.commands else [])
        count = duration * scene.run.sample_rate
        holding = [what for what, used in
                   (("--out .npz", args.out and Path(args.out).suffix == ".npz"),
                    ("--rerun", args.rerun), ("--record", args.record),
                    ("--commands", commands)) if used]
        if holding:
            experiments.check_sample_budget(duration, scene.run.sample_rate,
                                            f"a run with {', '.join(holding)}",
                                            "--duration/run.sample_rate")
        # every output checked (writable, room, not there yet) before the run
        out = (Output("--out", args.out, SAMPLE_SUFFIXES, args.force,
                      sample_output_size(Path(args.out).suffix, count)) if args.out else None)
        rrd = (Output("--rerun", args.rerun, (".rrd",), args.force, rrd_size(count))
               if args.rerun else None)
        record = (RecordOutput(args.record, args.force, sample_output_size(".mcap", count))
                  if args.record else None)
        sim = scene.simulator()
        progress = Progress("run", not args.json)
        stats = SampleStats()
        record_error = None
        if holding:
            record_error = _run_held(scene, sim, duration, progress, stats, out, rrd, record,
                                     commands)
        else:
            _run_streamed(sim, duration, progress, stats, out)
        summary = _summary(scene, sim, stats)
        result_status = status.guard_status(status.Status("run"), sim.events, sim.failed_steps,
                                            summary["finite"])
        summary["status"] = result_status.as_dict()
        if args.json:
            print(status.dumps(summary))
        else:
            print(f"{scene.name}: {duration:g} s simulated, {stats.count} samples, "
                  f"finite={summary['finite']}, {len(sim.events)} guard events")
        if record_error is not None:   # the run's other outputs are written: report it last
            raise record_error
        return result_status.warn()


def _run_held(scene, sim, duration, progress, stats, out, rrd, record, commands=()):
    """The run with every sample in memory (for --out .npz, --rerun,
    --record), its outputs written; the recording's write error, if any
    (reported after the other outputs are written)."""
    from ..recording.replay import record_run  # the recording package: only when run

    record_error = None
    if record is not None:
        record.begin()
        try:
            samples, failure = run_recorded(record.target, scene, sim, duration, progress,
                                            commands)
        except (OSError, ConfigError) as exc:
            raise record.discard(exc) from None
        except BaseException as exc:    # Ctrl-C: nothing half-written stays either
            record.discard(exc)
            raise
        if failure is not None:
            record_error = record.discard(failure)
        else:
            record.commit()
    elif commands:
        samples = record_run(sim, duration, None, commands, progress=progress)
    else:
        samples = experiments.run_with_progress(sim, duration, progress)
    stats.add(samples)
    if out is not None:
        with out.writing() as tmp:
            write_samples(tmp, samples)
    if rrd is not None:
        from ..viz import rerun_log
        with rrd.writing(RRD_FAILURES) as tmp:
            rerun_log.record_run(tmp, scene, samples, sim.events)
    return record_error


def _run_streamed(sim, duration, progress, stats, out) -> None:
    """The run one chunk in memory at a time (a CSV --out written as it goes)."""
    with contextlib.ExitStack() as stack:
        stream = None
        if out is not None:
            stream = CsvStream(stack.enter_context(out.writing()))
            stack.callback(stream.close)
        for chunk in experiments.run_chunks(sim, duration, progress=progress.callback()):
            stats.add(chunk)
            if stream is not None:
                stream.add(chunk)


def run_each(args, scene, duration) -> int:
    """``run --each``: every combination as one lane of an ensemble (one compiled call)."""
    from ..ensemble import Ensemble
    lanes = _lanes(args.each)
    experiments.check_sample_budget(duration * len(lanes), scene.run.sample_rate,
                                    f"an ensemble of {len(lanes)} lanes",
                                    "--each/--duration/run.sample_rate")
    out = None
    if args.out:
        if Path(args.out).suffix != ".npz":
            raise ConfigError(f"--out {args.out}: with --each the output is .npz (a lane axis)")
        out = Output("--out", args.out, (".npz",), args.force,
                     sample_output_size(".npz", duration * scene.run.sample_rate * len(lanes)))
    ensemble = Ensemble.from_scene(scene, lanes)
    results = ensemble.run(duration)
    if out is not None:
        rows = max(len(r) for r in results)
        stacked = np.full((len(results), rows, len(SAMPLE_COLUMNS)), np.nan)
        for i, r in enumerate(results):
            stacked[i, :len(r)] = r.data
        with out.writing() as tmp:
            np.savez(tmp, **{name: stacked[:, :, i] for i, name in enumerate(SAMPLE_COLUMNS)},
                     **{f"lane_{k}": np.array([lane[k] for lane in lanes]) for k in lanes[0]})
    summaries, result_status = _lane_summaries(scene, lanes, ensemble, results)
    if args.json:
        print(status.dumps({"scene": scene.name, "lanes": summaries,
                            "status": result_status.as_dict()}))
    else:
        print(f"{scene.name}: {len(lanes)} lanes, {duration:g} s simulated each")
        keys = list(lanes[0])
        print("  ".join(f"{k:>22}" for k in keys) + "  amplitude I mm  amplitude II mm  events")
        for lane, summary in zip(lanes, summaries):
            amp = summary.get("amplitude_m", {"I": math.nan, "II": math.nan})
            print("  ".join(f"{lane[k]!s:>22}" for k in keys)
                  + f"  {amp['I'] * 1e3:14.4f}  {amp['II'] * 1e3:15.4f}  "
                    f"{len(summary['guard_events'])}")
    return result_status.warn()


def _lane_summaries(scene, lanes, ensemble, results) -> tuple[list[dict], status.Status]:
    """Each lane's summary (with its status and amplitude over the second
    half), and the ensemble's status: one line per kind of problem, however
    many lanes have it."""
    summaries = []
    first: dict[str, tuple[int, str]] = {}       # problem kind -> (lanes with it, the first's message)
    for lane, sim, samples in zip(lanes, ensemble.lanes, results):
        stats = SampleStats()
        stats.add(samples)
        summary = _summary(scene, sim, stats, {"overrides": lane})
        where = "lane " + ", ".join(f"{k}={v}" for k, v in lane.items())
        lane_status = status.guard_status(status.Status("run"), sim.events, sim.failed_steps,
                                          summary["finite"], where)
        summary["status"] = lane_status.as_dict()
        for p in lane_status.problems:
            count, message = first.get(p.kind, (0, p.message))
            first[p.kind] = (count + 1, message)
        half = samples.data[len(samples) // 2:, 1:3]
        if len(half):
            with np.errstate(all="ignore"):
                summary["amplitude_m"] = {
                    "I": float(np.nanmax(half[:, 0]) - np.nanmin(half[:, 0])) / 2,
                    "II": float(np.nanmax(half[:, 1]) - np.nanmin(half[:, 1])) / 2}
        summaries.append(summary)
    result_status = status.Status("run")
    for kind, (count, message) in first.items():
        result_status.add(kind, f"{count} of {len(lanes)} lanes; the first: {message}")
    return summaries, result_status


def _lanes(items: list[str]) -> list[dict]:
    """``--each KEY=v1,v2,...`` (repeatable): one lane per combination."""
    keys, values = [], []
    for item in items:
        key, raw = scenes.parse_override(item)
        listed = raw if isinstance(raw, list) else [scenes.parse_override(f"{key}={v}")[1]
                                                    for v in str(raw).split(",")]
        if not listed:
            raise ConfigError(f"--each {item}: no values")
        keys.append(key)
        values.append(listed)
    checks.check_points("--each", "the ensemble", math.prod(len(v) for v in values))
    return [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def _run_option(name: str, value) -> float:
    """A ``run`` option checked with the declaration of the scene's ``run.<name>``."""
    field = next(f for f in dataclasses.fields(scenes.RunParams) if f.name == name)
    return check_field(f"--{name}", value, field.metadata)


def _summary(scene, sim, stats: SampleStats, extra=None) -> dict:
    out = {
        "scene": scene.name,
        "effects": list(scene.effect_names()),
        "integrator": scene.integrator.label(),
        "t_end_s": sim.t,
        "samples": stats.count,
        "invalid_samples": stats.invalid,
        "finite": stats.finite and bool(np.isfinite(sim.y).all()),
        "steps": sim.integrator.steps,
        "rejected_steps": sim.integrator.rejected,
        "guard_events": [e.as_dict() for e in sim.events],
        "event_counts": sim.event_counts,
    }
    if stats.count:
        out["max_abs_d_m"] = dict(stats.max_abs)
    out.update(extra or {})
    return out


class SampleStats:
    """What the run summary says about the samples, gathered chunk by chunk."""

    def __init__(self) -> None:
        self.count = 0
        self.invalid = 0
        self.finite = True
        self.max_abs = {"I": 0.0, "II": 0.0}

    def add(self, samples) -> None:
        if len(samples) == 0:
            return
        self.count += len(samples)
        self.invalid += int((~samples.valid).sum())
        self.finite = self.finite and bool(np.isfinite(samples.data[:, :5]).all())
        with np.errstate(all="ignore"):
            for side in ("I", "II"):
                column = np.abs(samples.column(f"d_{side}"))
                if np.isfinite(column).any():
                    self.max_abs[side] = max(self.max_abs[side], float(np.nanmax(column)))


class CsvStream:
    """The CSV of :func:`~mcdea_sim.outputs.write_samples`, written chunk by chunk."""

    def __init__(self, path: Path) -> None:
        self.file = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self.file.write(",".join(SAMPLE_COLUMNS) + "\n")

    def add(self, samples) -> None:
        if len(samples):
            np.savetxt(self.file, samples.data, delimiter=",", fmt="%.17g")

    def close(self) -> None:
        self.file.close()


# ---- --record ---------------------------------------------------------------
def run_recorded(path: str, scene, sim, duration: float, progress=None, commands=()):
    """``mcdea-sim run SCENE --record PATH``: the offline run, recorded;
    ``(samples, error)``: a write error (disk full) does not stop the run,
    it is returned (a :class:`RecordingError`, None if none) once the
    recording is closed."""
    from ..recording.bag import RecordingError
    from ..recording.recorder import Recorder
    from ..recording.replay import record_run

    recorder = Recorder(path, scene, sim, source="offline", wait_when_behind=True)
    error = None
    try:
        samples = record_run(sim, duration, recorder, commands, progress=progress)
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
        from ..recording.bag import (
            RecordingError,  # the recording package: only with --record
        )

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
        from ..recording.bag import RecordingError

        remove(self.target)
        if self._old is not None:
            os.replace(self._old, self.path)
        cause = getattr(error, "write_error", None) or error
        reason = cause.strerror if isinstance(cause, OSError) and cause.strerror else str(cause)
        return RecordingError(f"--record {self.path}: writing failed ({reason}); nothing written")
