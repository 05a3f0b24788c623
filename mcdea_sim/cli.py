"""``mcdea-sim``: the offline command line of the simulator."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np

from . import checks, experiments, scenes, status
from .model import SAMPLE_COLUMNS, mode_kind
from .outputs import (
    BYTES_PER_SAMPLE,
    RRD_FAILURES,
    SAMPLE_SUFFIXES,
    Output,
    sample_output_size,
    write_samples,
)
from .params import ConfigError, check_field


def _overrides(items: list[str] | None) -> dict:
    return dict(scenes.parse_override(item) for item in (items or []))


class Progress:
    """A one-line progress bar on a terminal (stderr); silent otherwise."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()

    def callback(self):
        """``self`` when it shows anything, else None (no progress chunks)."""
        return self if self.enabled else None

    def __call__(self, fraction: float) -> None:
        if self.enabled:
            bar = "#" * int(30 * fraction)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * fraction:5.1f}%")
            if fraction >= 1.0:
                sys.stderr.write("\n")
            sys.stderr.flush()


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
    """The CSV of :func:`write_samples`, written chunk by chunk."""

    def __init__(self, path: Path) -> None:
        self.file = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self.file.write(",".join(SAMPLE_COLUMNS) + "\n")

    def add(self, samples) -> None:
        if len(samples):
            np.savetxt(self.file, samples.data, delimiter=",", fmt="%.17g")

    def close(self) -> None:
        self.file.close()


def _run_option(name: str, value) -> float:
    """A ``run`` option checked with the declaration of the scene's ``run.<name>``."""
    field = next(f for f in dataclasses.fields(scenes.RunParams) if f.name == name)
    return check_field(f"--{name}", value, field.metadata)


def cmd_scenes(args) -> int:
    for name, path in scenes.shipped_scenes().items():
        try:
            description = scenes.load(path).description.strip().splitlines()[0]
        except (ConfigError, IndexError):
            description = ""
        print(f"{name:32s} {description}")
    return 0


def cmd_equilibrium(args) -> int:
    scene = scenes.load(args.scene, _overrides(args.set))
    model = scene.model()
    rest = scene.equilibrium((0.0, 0.0), model)
    freqs, shapes = model.linear_modes(rest)
    result = {
        "scene": scene.name,
        "rest": {"d_I_m": rest[0], "d_II_m": rest[1],
                 "gap_m": scene.device.gap + rest[0] - rest[1]},
        "modes": [{"frequency_hz": float(f), "mode": mode_kind(shapes[:, i]),
                   "shape": [float(x) for x in shapes[:, i]]} for i, f in enumerate(freqs)],
    }
    if args.json:
        print(status.dumps(result))
    else:
        print(f"scene {scene.name}: rest d_I = {rest[0] * 1e3:.6f} mm, d_II = {rest[1] * 1e3:.6f} mm, "
              f"magnet distance {result['rest']['gap_m'] * 1e3:.6f} mm")
        for m in result["modes"]:
            print(f"  {m['mode']:9s} mode {m['frequency_hz']:8.3f} Hz  shape {m['shape']}")
    return 0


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


def _rrd_size(samples: float) -> float:
    return sample_output_size(".rrd", samples)


def cmd_run_each(args, scene, duration) -> int:
    """``run --each``: every combination as one lane of an ensemble (one compiled call)."""
    from .ensemble import Ensemble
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
    result_status = status.Status("run")     # one line per kind of problem, however many lanes
    for kind, (count, message) in first.items():
        result_status.add(kind, f"{count} of {len(lanes)} lanes; the first: {message}")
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
                  + f"  {amp['I'] * 1e3:14.4f}  {amp['II'] * 1e3:15.4f}  {len(summary['guard_events'])}")
    return result_status.warn()


def cmd_run(args) -> int:
    overrides = _overrides(args.set)
    scene = scenes.load(args.scene, overrides)
    duration = _run_option("duration", args.duration if args.duration is not None
                           else scene.run.duration)
    if args.each:
        if args.record or args.rerun:
            raise ConfigError("--each runs an ensemble: --record and --rerun take a single run")
        return cmd_run_each(args, scene, duration)
    _check_rrd(args.rerun)
    count = duration * scene.run.sample_rate
    holding = [what for what, used in (("--out .npz", args.out and Path(args.out).suffix == ".npz"),
                                       ("--rerun", args.rerun), ("--record", args.record)) if used]
    if holding:
        experiments.check_sample_budget(duration, scene.run.sample_rate,
                                        f"a run with {', '.join(holding)}",
                                        "--duration/run.sample_rate")
    # every output checked (writable, room, not there yet) before the run
    out = (Output("--out", args.out, SAMPLE_SUFFIXES, args.force,
                  sample_output_size(Path(args.out).suffix, count)) if args.out else None)
    rrd = Output("--rerun", args.rerun, (".rrd",), args.force, _rrd_size(count)) if args.rerun else None
    record = None
    if args.record:
        from .recording.subcommands import RecordOutput
        record = RecordOutput(args.record, args.force, sample_output_size(".mcap", count))
    sim = scene.simulator()
    progress = Progress("run", not args.json)
    stats = SampleStats()
    record_error = None
    if holding:
        if record is not None:
            from .recording.subcommands import run_recorded
            record.begin()
            try:
                samples, failure = run_recorded(record.target, scene, sim, duration, progress)
            except (OSError, ConfigError) as exc:
                raise record.discard(exc) from None
            except BaseException as exc:    # Ctrl-C: nothing half-written stays either
                record.discard(exc)
                raise
            if failure is not None:
                record_error = record.discard(failure)
            else:
                record.commit()
        else:
            samples = experiments.run_with_progress(sim, duration, progress)
        stats.add(samples)
        if out is not None:
            with out.writing() as tmp:
                write_samples(tmp, samples)
        if rrd is not None:
            from .viz import rerun_log
            with rrd.writing(RRD_FAILURES) as tmp:
                rerun_log.record_run(tmp, scene, samples, sim.events)
    else:   # streamed: one chunk in memory at a time
        with contextlib.ExitStack() as stack:
            stream = None
            if out is not None:
                stream = CsvStream(stack.enter_context(out.writing()))
                stack.callback(stream.close)
            for chunk in experiments.run_chunks(sim, duration, progress=progress.callback()):
                stats.add(chunk)
                if stream is not None:
                    stream.add(chunk)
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


def _check_rrd(path: str | None, option: str = "--rerun") -> None:
    if path is not None and Path(path).suffix != ".rrd":
        raise ConfigError(f"{option} {path}: the file must end in .rrd")


def cmd_sweep(args) -> int:
    scene = scenes.load(args.scene, _overrides(args.set))
    _check_rrd(args.rerun)
    # the sweep's own checks (rates, frequencies, sample budget) before the outputs'
    count = experiments.check_sweep(args.f_from, args.f_to, args.rate, args.sample_rate) * args.sample_rate
    directions = 2 if args.both_directions else 1
    rrd = (Output("--rerun", args.rerun, (".rrd",), args.force, _rrd_size(count * directions))
           if args.rerun else None)
    out = (Output("--out", args.out, SAMPLE_SUFFIXES, args.force,
                  sample_output_size(Path(args.out).suffix, count)) if args.out else None)
    result = experiments.sweep(scene, args.f_from, args.f_to, args.rate,
                               sample_rate=args.sample_rate,
                               progress=Progress("sweep", not args.json))
    # the return sweep (--both-directions) starts afresh from the scene's initial state
    sweeps = {"forward" if args.f_to > args.f_from else "backward": result}
    if args.both_directions:
        sweeps["backward" if args.f_to > args.f_from else "forward"] = experiments.sweep(
            scene, args.f_to, args.f_from, args.rate, sample_rate=args.sample_rate,
            progress=Progress("return sweep", not args.json))
    if out is not None:
        with out.writing() as tmp:
            write_samples(tmp, result.samples)
    if rrd is not None:
        from .viz import rerun_log
        with rrd.writing(RRD_FAILURES) as tmp:
            rerun_log.record_sweep(tmp, scene, sweeps)
    result_status = status.Status("sweep")
    for label, swept in sweeps.items():
        sim = swept.simulator
        finite = bool(np.isfinite(swept.samples.data[:, :5]).all() and np.isfinite(sim.y).all())
        status.guard_status(result_status, sim.events, sim.failed_steps, finite,
                            f"the {label} sweep")
    peaks = [p.as_dict() for p in result.peaks]
    if args.json:
        report = {"scene": scene.name, "from_hz": args.f_from, "to_hz": args.f_to,
                  "rate_hz_per_s": args.rate, "peaks": peaks,
                  "finite": bool(np.isfinite(result.samples.data[:, :5]).all()),
                  "guard_events": [e.as_dict() for e in result.simulator.events]}
        if args.both_directions:
            report["return_sweep"] = {"from_hz": args.f_to, "to_hz": args.f_from,
                                      "peaks": [p.as_dict() for p in list(sweeps.values())[1].peaks]}
        report["status"] = result_status.as_dict()
        print(status.dumps(report))
    else:
        direction = "forward" if args.f_to > args.f_from else "backward"
        print(f"{scene.name}: {direction} sweep {args.f_from:g} -> {args.f_to:g} Hz at {args.rate:g} Hz/s")
        print(f"{'drive Hz':>9} {'amplitude mm':>13} {'response Hz':>12}  harmonic  mode")
        for label, swept in sweeps.items():
            if args.both_directions:
                print(f"-- {label}")
            for p in swept.peaks:
                print(f"{p.drive_hz:9.2f} {p.amplitude_m * 1e3:13.4f} {p.response_hz:12.2f}  "
                      f"{p.harmonic:8s}  {p.mode}")
    return result_status.warn()


def cmd_rerun_convert(args) -> int:
    from .viz import convert
    _check_rrd(args.rrd, "OUT.rrd")
    try:
        size = (sum(f.stat().st_size for f in Path(args.mcap).iterdir() if f.is_file())
                if Path(args.mcap).is_dir() else Path(args.mcap).stat().st_size)
    except OSError:
        size = 0   # a missing input: convert says so
    # a run's .rrd holds about 6 times the bytes of its MCAP recording (outputs.BYTES_PER_SAMPLE)
    rrd = Output("OUT.rrd", args.rrd, (".rrd",), args.force,
                 size * BYTES_PER_SAMPLE[".rrd"] / BYTES_PER_SAMPLE[".mcap"] * 2)
    with rrd.writing(RRD_FAILURES) as tmp:
        summary = convert.convert(args.mcap, tmp)
    print(f"{args.rrd}: {summary['samples']} samples from {len(summary['topics'])} topics "
          f"(sensor: {summary['sensor']})")
    return 0


#: orbits option limits: points per branch, brute-force settling (s; about 20 s
#: of stepping for the paper's scenes), multiple-shooting segments (the
#: multipliers ask for at most 8 per period)
MAX_BRANCH_POINTS = 100_000
MAX_SETTLE_S = 1.0e4
MAX_SEGMENTS = 64
#: campaign: most LocalCluster worker processes (the memory budget may allow fewer)
MAX_WORKERS = 1024


def _campaign_option(option: str, experiment: str, name: str):
    """A campaign option checked with its experiment's declaration (without
    importing Dask to build the parser)."""
    def parse(text: str):
        from . import campaign
        return checks.field(option, campaign.EXPERIMENTS[experiment], name)(text)
    parse.__name__ = "number"
    return parse


#: seconds of a brute-force sweep left out of the orbits plot (start transient)
SWEEP_START_TRANSIENT_S = 2.0
#: sample rate of the brute-force sweeps drawn under the branches, Hz
ORBITS_SWEEP_SAMPLE_RATE = 2000.0
#: largest fixed steps per drive period of the shooting (a low frequency
#: asks for many: 1 / (f * 2.5e-4 s)); past it a continuation takes hours
MAX_STEPS_PER_PERIOD = 200_000
#: bytes of a response-diagram figure (--plot), and of an orbits .rrd per point
PLOT_BYTES = 1 << 20
ORBITS_RRD_BYTES_PER_POINT = 400


def _orbit_value(space, key: str, value: float, option: str) -> None:
    """Refuse (one line) a parameter value its field does not allow, before any work."""
    from .orbits import OrbitFailure
    if key == "drive.freq" and not value > 0:
        raise ConfigError(f"{option} = {value!r}: drive.freq must be above 0 Hz for a periodic orbit")
    try:
        space.scene_at({key: value})
    except OrbitFailure as exc:
        cause = exc.__cause__ if isinstance(exc.__cause__, ConfigError) else exc.reason
        raise ConfigError(f"{option} = {value!r}: {cause}") from None
    except ConfigError as exc:
        raise ConfigError(f"{option} = {value!r}: {exc}") from None


def _as_param2(exc: ConfigError) -> ConfigError:
    text = str(exc)
    return ConfigError("--param2 " + text[len("--param "):] if text.startswith("--param ") else text)


def _orbits_status(result, param: str, param2: str | None) -> status.Status:
    """The problems of an orbits result: no start orbit, branches and curves
    that stopped before the end of their range."""
    found = status.Status("orbits")
    for failure in result.failures:
        where = "" if failure.where is None else f" at {param} = {failure.where:.6g}"
        if failure.reason.startswith("no start orbit"):
            found.add("no_start_orbit", f"no periodic orbit{where}: {failure.reason}")
        else:
            found.add("branch_stopped", f"branch {failure.branch} stopped{where}: {failure.reason}")
    for branch in result.branches:
        if branch.stopped.startswith("reached"):
            found.add("branch_stopped", f"branch {branch.id} stopped at "
                      f"{param} = {branch.points[-1].param:.6g}: {branch.stopped} (--max-points)")
    for curve in result.curves:
        stopped = curve.stopped
        if stopped.startswith(("failed", "reached")):
            found.add("branch_stopped", f"the {curve.kind} curve from {param} = "
                      f"{curve.start['param']:.6g} stopped before {param2} reached --to2: {stopped}")
    return found


def cmd_orbits(args) -> int:
    from . import orbits

    quiet = args.json

    def say(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr)

    if args.follow and not (args.param2 and args.to2 is not None):
        raise ConfigError("--follow needs --param2 KEY and --to2 VALUE")
    if args.plot and Path(args.plot).suffix != ".png":
        raise ConfigError(f"--plot {args.plot}: the file must end in .png")
    _check_rrd(args.rerun)
    space = orbits.ParameterSpace(args.scene, _overrides(args.set))
    space.value(args.param)
    if args.p_from == args.p_to:
        raise ConfigError(f"--from/--to = {args.p_from!r}: need two different values")
    _orbit_value(space, args.param, args.p_from, "--from")
    _orbit_value(space, args.param, args.p_to, "--to")
    if args.follow:
        if args.param2 == args.param:
            raise ConfigError(f"--param2 {args.param2}: the same as --param; follow in another parameter")
        try:
            space.value(args.param2)
        except ConfigError as exc:
            raise _as_param2(exc) from None
        _orbit_value(space, args.param2, args.to2, "--to2")
        if args.to2 == space.value(args.param2):
            raise ConfigError(f"--to2 = {args.to2!r}: equals the start value of {args.param2}")
    # budgets before work: the shooting's steps per period, the brute-force sweeps' samples
    steps = orbits.steps_per_period(space, args.param, (args.p_from, args.p_to), {})
    if steps > MAX_STEPS_PER_PERIOD:
        raise ConfigError(f"--from/--to: the lowest drive frequency needs {steps} integration steps "
                          f"per period (at most {MAX_STEPS_PER_PERIOD}); start the range at a "
                          "higher frequency")
    draw_sweeps = args.sweep_rate > 0 and args.param == "drive.freq" and (args.plot or args.rerun)
    if draw_sweeps:
        try:
            experiments.check_sweep(args.p_from, args.p_to, args.sweep_rate, ORBITS_SWEEP_SAMPLE_RATE)
        except ConfigError as exc:
            raise ConfigError(f"--sweep-rate {args.sweep_rate:g}: the brute-force sweeps drawn "
                              f"under the branches: {exc} (--sweep-rate 0 draws none)") from None
    plot = Output("--plot", args.plot, (".png",), args.force, PLOT_BYTES) if args.plot else None
    rrd = (Output("--rerun", args.rerun, (".rrd",), args.force,
                  ORBITS_RRD_BYTES_PER_POINT * args.max_points * 4) if args.rerun else None)
    step = args.step
    options = orbits.ContinuationOptions(ds=step, ds_max=max(step, args.max_step),
                                         max_points=args.max_points, switch=not args.no_switch,
                                         settle_s=args.settle, segments=args.segments)
    result = orbits.compute(space, args.param, args.p_from, args.p_to, options, progress=say)
    if args.follow:
        orbits.follow_bifurcations(result, args.follow, args.param2, args.to2, options, progress=say)
    sweeps = {}
    if draw_sweeps:
        for direction, (a, b) in {"forward": (min(args.p_from, args.p_to), max(args.p_from, args.p_to)),
                                  "backward": (max(args.p_from, args.p_to),
                                               min(args.p_from, args.p_to))}.items():
            say(f"{direction} brute-force sweep {a:g} -> {b:g} Hz at {args.sweep_rate:g} Hz/s")
            swept = experiments.sweep(space.scene, a, b, args.sweep_rate,
                                      sample_rate=ORBITS_SWEEP_SAMPLE_RATE)
            from .analysis import sweep_envelope
            window = min(1.0, max(0.1, 0.5 / args.sweep_rate))
            centre, freq, amp = sweep_envelope(swept.samples.t, swept.samples.column("d_I"),
                                               swept.drive_hz, window)
            settled = centre > SWEEP_START_TRANSIENT_S     # the start transient is no response
            sweeps[direction] = (freq[settled], amp[settled])
    title = f"{space.scene.name}: periodic orbits in {args.param}"
    if plot is not None:
        from . import orbits_view
        with plot.writing() as tmp:
            orbits_view.save_figure(orbits_view.response_figure(result, title, sweeps), tmp)
    if rrd is not None:
        from . import orbits_view
        with rrd.writing(RRD_FAILURES) as tmp:
            orbits_view.record(tmp, result, title, sweeps)
    result_status = _orbits_status(result, args.param, args.param2)
    report = {"scene": space.scene.name, **result.as_dict(), "status": result_status.as_dict()}
    if args.json:
        print(status.dumps(report))
    else:
        for branch in result.branches:
            pts = branch.points
            if not pts:
                continue
            stable = sum(p.stable for p in pts)
            print(f"branch {branch.id}: period x{branch.period_multiple}, {len(pts)} points "
                  f"({stable} stable), {args.param} {pts[0].param:.6g} .. {pts[-1].param:.6g}; "
                  f"from {branch.origin}; {branch.stopped}")
        for bif in result.bifurcations:
            print(f"  {bif.kind:16s} {args.param} = {bif.param:10.5f}  branch {bif.branch}  "
                  f"amplitude d_I {bif.amplitude_m[0] * 1e3:.4f} mm, d_II {bif.amplitude_m[1] * 1e3:.4f} mm")
        for curve in result.curves:
            print(f"  {curve.kind} curve from {curve.start['param']:.6g}: {len(curve.points)} "
                  f"points, {args.param2} {curve.param2_min:.6g} .. "
                  f"{curve.param2_max:.6g}; {curve.stopped}")
    return result_status.warn()


def build_parser() -> argparse.ArgumentParser:
    parser = checks.OneLineParser(
        prog="mcdea-sim",
        description="Simulator of a magnetically coupled dielectric elastomer actuator (MCDEA).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenes", help="list the shipped scenes",
                       description="List the shipped scenes with their descriptions.")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser("equilibrium", help="rest state and linear mode frequencies",
                       description="Print the no-voltage rest state and the linear mode frequencies.")
    p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_equilibrium)

    p = sub.add_parser("run", help="offline run of a scene",
                       description="Run a scene offline and write or summarise the response.")
    p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
    p.add_argument("--duration", type=checks.field("--duration", scenes.RunParams, "duration"),
                   help="simulated seconds (default: the scene's run.duration)")
    p.add_argument("--out", help="write samples t,d_I,d_II,v_I,v_II,phi_I,phi_II (SI) to .csv or .npz")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scene field, e.g. --set effects.viscosity.eta=100")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--each", action="append", metavar="KEY=V1,V2,...",
                   help="run one lane per value (repeat for a grid of every combination) as one "
                        "ensemble: one compiled call, lanes in parallel; summary per lane "
                        "(amplitude over the second half), --out .npz with a lane axis")
    p.add_argument("--rerun", metavar="OUT.rrd", help="write a Rerun recording (open it with `rerun OUT.rrd`)")
    p.add_argument("--record", metavar="OUT.mcap",
                   help="record readings of every sample to a ROS 2 bag: OUT.mcap (one MCAP file) or "
                        "a new bag directory OUT (OUT/OUT_0.mcap + metadata.yaml)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out, --rerun or --record output")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", help="chirp frequency sweep and resonance peaks",
                       description="Sweep the drive frequency linearly (backward when --from > --to) "
                                   "and report the resonance peaks of d_I.")
    p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
    p.add_argument("--from", dest="f_from", required=True, help="start frequency, Hz",
                   type=checks.number("--from", "Hz", "start frequency", 0.0, experiments.MAX_SWEEP_HZ))
    p.add_argument("--to", dest="f_to", required=True, help="end frequency, Hz",
                   type=checks.number("--to", "Hz", "end frequency", 0.0, experiments.MAX_SWEEP_HZ))
    p.add_argument("--rate", default=1.0, help="sweep rate, Hz/s (default 1)",
                   type=checks.number("--rate", "Hz/s", "sweep rate", 0.0, experiments.MAX_SWEEP_RATE,
                                      low_open=True))
    p.add_argument("--sample-rate", default=2000.0, help="output sample rate, Hz",
                   type=checks.number("--sample-rate", "Hz", "output sample rate", 0.0, 1.0e7,
                                      low_open=True))
    p.add_argument("--out", help="write the samples to .csv or .npz")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field")
    p.add_argument("--json", action="store_true", help="print JSON with the peaks")
    p.add_argument("--rerun", metavar="OUT.rrd",
                   help="write a Rerun recording with the frequency response (open it with `rerun OUT.rrd`)")
    p.add_argument("--both-directions", action="store_true",
                   help="also sweep back from --to to --from (hysteresis; JSON key return_sweep)")
    p.add_argument("--force", action="store_true", help="replace an existing --out or --rerun output")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("orbits", help="periodic orbits, their stability and bifurcations",
                       description="Find the periodic orbit a brute-force run settles to at --from by "
                                   "shooting, continue it to --to by pseudo-arclength continuation "
                                   "(through folds), with Floquet multipliers and stability; locate "
                                   "folds, period doublings and Neimark-Sacker points and follow the "
                                   "period-two branches. Exit 3 when no orbit was found or a "
                                   "branch stopped early (docs/cli.md).")
    p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
    p.add_argument("--param", default="drive.freq",
                   help="parameter: drive.freq (every AC-driven membrane), drive.I.<field> / "
                        "drive.II.<field> (ratio, phase, dc, ac), device.<field>, "
                        "effects.<effect>.<field> (all runtime data: no compile)")
    p.add_argument("--from", dest="p_from", required=True, help="start value",
                   type=checks.number("--from", "", "start value of --param"))
    p.add_argument("--to", dest="p_to", required=True, help="end value",
                   type=checks.number("--to", "", "end value of --param"))
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field")
    p.add_argument("--json", action="store_true", help="print JSON: branches, bifurcations, failures")
    p.add_argument("--plot", metavar="OUT.png", help="write the response diagram")
    p.add_argument("--rerun", metavar="OUT.rrd", help="write the response diagram as a Rerun recording")
    p.add_argument("--step", default=0.01,
                   type=checks.number("--step", "", "first continuation step, scaled", 0.0, 1.0,
                                      low_open=True),
                   help="first continuation step (scaled: 1 is the whole parameter range; default 0.01)")
    p.add_argument("--max-step", default=0.05,
                   type=checks.number("--max-step", "", "largest continuation step, scaled", 0.0, 1.0,
                                      low_open=True),
                   help="largest continuation step (default 0.05)")
    p.add_argument("--max-points", default=1000,
                   type=checks.whole("--max-points", "points per branch", 2, MAX_BRANCH_POINTS),
                   help=f"points per branch (default 1000, at most {MAX_BRANCH_POINTS})")
    p.add_argument("--settle", default=4.0,
                   type=checks.number("--settle", "s", "brute-force run before shooting", 0.0,
                                      MAX_SETTLE_S),
                   help=f"brute-force run before shooting, s (default 4, at most {MAX_SETTLE_S:g})")
    p.add_argument("--segments", default=0,
                   type=checks.whole("--segments", "multiple-shooting segments", 0, MAX_SEGMENTS),
                   help=f"multiple-shooting segments (default 0: from the multipliers; at most "
                        f"{MAX_SEGMENTS})")
    p.add_argument("--no-switch", action="store_true", help="do not follow period-two branches")
    p.add_argument("--sweep-rate", default=1.0,
                   type=checks.number("--sweep-rate", "Hz/s", "rate of the brute-force sweeps", 0.0,
                                      experiments.MAX_SWEEP_RATE),
                   help="brute-force sweeps drawn under the branches, Hz/s (0: none; drive.freq only)")
    p.add_argument("--follow", choices=("fold", "period_doubling"),
                   help="follow each bifurcation of this kind in a second parameter")
    p.add_argument("--param2", help="second parameter of --follow")
    p.add_argument("--to2", type=checks.number("--to2", "", "end value of --param2"),
                   help="where --follow takes the second parameter")
    p.add_argument("--force", action="store_true", help="replace an existing --plot or --rerun output")
    p.set_defaults(func=cmd_orbits)

    p = sub.add_parser("rerun-convert", help="convert an MCAP recording to a Rerun .rrd",
                       description="Convert a ROS 2 MCAP recording of the device (laser_*/range, "
                                   "membrane_*/voltage) to a Rerun recording; open it with `rerun OUT.rrd`.")
    p.add_argument("mcap", metavar="IN.mcap", help="the .mcap file or a bag directory holding one")
    p.add_argument("rrd", metavar="OUT.rrd", help="the Rerun recording to write")
    p.add_argument("--force", action="store_true", help="replace an existing OUT.rrd")
    p.set_defaults(func=cmd_rerun_convert)

    p = sub.add_parser("bench", help="benchmarks (accuracy against cost)",
                       description="Benchmarks of the simulator (from the source checkout).")
    bench_sub = p.add_subparsers(dest="bench_command", required=True)
    # every argument, --help too, goes to benchmarks/bench_accuracy.py: its parser is the one
    p = bench_sub.add_parser(
        "accuracy", help="work-precision table of every integrator, scipy beside it "
                         "(benchmarks/bench_accuracy.py)",
        add_help=False, prefix_chars="\0")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_bench_accuracy)
    _add_campaign_parser(sub)
    from .recording.subcommands import add_parsers as add_recording_parsers
    add_recording_parsers(sub)
    add_fit_parser(sub)
    from .calibrate import add_parser as add_calibrate_parser
    add_calibrate_parser(sub)
    from .twin_cli import add_parser as add_twin_parser
    add_twin_parser(sub)
    return parser


def add_fit_parser(sub) -> None:
    """``mcdea-sim fit``: identify scene parameters from a recording or from sweep peaks."""
    p = sub.add_parser(
        "fit", help="fit scene parameters to a recording (or to sweep peaks)",
        description="Fit scene parameters by bounded least squares: to the laser readings of a "
                    "ROS 2 MCAP recording (bag directory or .mcap) with its voltage commands "
                    "replayed, or with --target-peaks to the case-(a) sweep peaks.")
    p.add_argument("recording", nargs="?", help="NAME.mcap or a bag directory (not with --target-peaks)")
    p.add_argument("--params", required=True, metavar="KEY[,KEY...]",
                   help="scene fields to fit, e.g. device.gap,effects.viscosity.eta")
    p.add_argument("--scene", help="scene of the device: required for a recording not made by "
                                   "mcdea-sim (its drive is replaced by the commands); for one of "
                                   "ours it replaces only the device and effect values, keeping the "
                                   "recorded drive, commands, integrator and sensor")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change a scene field (also the start value of a fitted one)")
    p.add_argument("--bounds", action="append", metavar="KEY=LO:HI",
                   help="bounds of a fitted parameter (default: a factor 3 around the start)")
    p.add_argument("--topics", action="append", metavar="ROLE=TOPIC",
                   help="topic of laser_I, laser_II, membrane_I or membrane_II (default: ours)")
    p.add_argument("--window", metavar="T0:T1", help="fit only readings in this time span, s")
    p.add_argument("--target-peaks", nargs="?", const="", metavar="F1,F2,F3,F4",
                   help="fit the sweep peaks (super/primary, in-phase/antiphase, Hz) instead; "
                        "default the paper's model peaks 31,41.8,62.3,87")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="OUT.png", help="measured against simulated, before and after")
    p.add_argument("--force", action="store_true", help="replace an existing --plot")
    p.set_defaults(func=cmd_fit)


#: bytes held per simulated sample of a fit lane (the samples, their
#: interpolation and the residuals)
FIT_BYTES_PER_SAMPLE = 4 * experiments.SAMPLE_BYTES


def fit_status(result) -> status.Status:
    """A fit's problems (:attr:`mcdea_sim.fit.FitResult.problems`) as a status."""
    found = status.Status("fit")
    for kind, message in result.problems:
        found.add(kind, message)
    return found


def cmd_fit(args) -> int:
    from . import fit
    fit.check_plot_path(args.plot)
    plot = Output("--plot", args.plot, fit.PLOT_SUFFIXES, args.force, PLOT_BYTES) if args.plot else None
    keys = args.params.split(",")
    if args.target_peaks is not None:
        if args.recording or args.plot or args.window or args.topics:
            raise ConfigError("--target-peaks fits a sweep: no recording, --plot, --window or --topics")
        targets = fit.parse_peaks(args.target_peaks)
        scene = scenes.load(args.scene or "paper_case_a", _overrides(args.set))
        result = fit.fit_peaks(scene, keys, targets, args.bounds)
    else:
        if not args.recording:
            raise ConfigError("fit: give a RECORDING (or --target-peaks)")
        data = fit.read_measurements(args.recording, args.scene, _overrides(args.set),
                                     fit.parse_topics(args.topics), fit.parse_window(args.window))
        if data.note:
            print(f"mcdea-sim fit: {data.note}", file=sys.stderr)
        # the lanes of one evaluation hold the whole simulated record each
        lanes = len(fit._unique(keys)) + 1
        samples = (data.t_end - data.t0) / data.sample_period + 1
        checks.check_memory("--params/--window", f"a fit of {lanes - 1} parameters "
                            f"({lanes} lanes of {samples:.3g} samples)",
                            lanes * samples * FIT_BYTES_PER_SAMPLE,
                            "fit fewer parameters or a shorter --window")
        result = fit.fit(data, keys, args.bounds)
        if plot is not None:
            with plot.writing() as tmp:
                fit.plot_time_series(data, result, tmp)
    result_status = fit_status(result)
    if args.json:
        print(status.dumps({**result.as_dict(), "status": result_status.as_dict()},
                           reasons=result.null_reasons()))
    else:
        print(fit.format_report(result))
    return result_status.warn()


def _add_campaign_parser(sub) -> None:
    p = sub.add_parser(
        "campaign", help="a grid of parameter values, one experiment per point, on Dask",
        description="Run an experiment at every point of a grid of scene values (an ensemble "
                    "call per chunk of points, on a LocalCluster, an existing Dask scheduler "
                    "or in this process) into an xarray Dataset in zarr; the same command "
                    "again computes only the points not yet stored.")
    p.add_argument("scene", help="shipped scene name, scene YAML, or a campaign spec YAML (with grid:)")
    p.add_argument("--grid", action="append", metavar="KEY=FROM:TO:N",
                   help="a grid axis: N values from FROM to TO, or KEY=V1,V2,... (repeat for more axes)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field everywhere")
    p.add_argument("--experiment", help="steady (default) or sweep")
    p.add_argument("--out", metavar="RESULT.zarr", help="the zarr store to write (or resume)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--workers", type=checks.whole("--workers", "LocalCluster worker processes",
                                                  0, MAX_WORKERS),
                   help="LocalCluster worker processes (default one per core; 0: this process, no Dask)")
    p.add_argument("--chunk", type=checks.whole("--chunk", "points per chunk", 1, 1_000_000),
                   help="points per chunk (one ensemble call; default 32)")
    p.add_argument("--settle", type=_campaign_option("--settle", "steady", "settle"),
                   help="steady: settling time, s (default 1)")
    p.add_argument("--window", type=_campaign_option("--window", "steady", "window"),
                   help="steady: analysis window, s (default 1)")
    p.add_argument("--sample-rate", type=_campaign_option("--sample-rate", "steady", "sample_rate"),
                   help="samples per s analysed (default 2000)")
    p.add_argument("--from", dest="f_from", type=_campaign_option("--from", "sweep", "f_from"),
                   help="sweep: start frequency, Hz (default 0)")
    p.add_argument("--to", dest="f_to", type=_campaign_option("--to", "sweep", "f_to"),
                   help="sweep: end frequency, Hz (default 120)")
    p.add_argument("--rate", type=_campaign_option("--rate", "sweep", "rate"),
                   help="sweep: rate, Hz/s (default 1)")
    p.add_argument("--rerun", metavar="OUT.rrd", help="write a Rerun map of the amplitude over the "
                                                      "first two grid keys (hover: the point's values)")
    p.add_argument("--json", action="store_true", help="print a JSON summary (no progress bar)")
    p.add_argument("--force", action="store_true", help="replace an existing --rerun output")
    p.set_defaults(func=cmd_campaign)


#: bytes of a campaign map (.rrd) per grid point, and fixed
CAMPAIGN_RRD_BYTES_PER_POINT = 200


def cmd_campaign(args) -> int:
    try:
        from . import campaign
        campaign.check_installed()
    except ImportError as exc:
        raise ConfigError(f"campaign needs the 'campaign' extra ({exc.name} is missing): "
                          "pip install -e '.[campaign]'") from None
    options = {"settle": args.settle, "window": args.window, "sample_rate": args.sample_rate,
               "f_from": args.f_from, "f_to": args.f_to, "rate": args.rate}
    spec, where = campaign.from_command(args.scene, args.grid, args.set, args.experiment, options,
                                        args.out, args.chunk, args.workers, args.scheduler)
    _check_rrd(args.rerun)
    rrd = (Output("--rerun", args.rerun, (".rrd",), args.force,
                  spec.size * CAMPAIGN_RRD_BYTES_PER_POINT) if args.rerun else None)
    try:
        report = campaign.run(spec, where["out"], scheduler=where["scheduler"],
                              workers=where["workers"], progress=Progress("campaign", not args.json))
    except KeyboardInterrupt:
        print(f"\nmcdea-sim: interrupted; the chunks finished are in {where['out']}: "
              "the same command again computes the rest", file=sys.stderr)
        return status.EXIT_INTERRUPTED
    except OSError as exc:         # the store's disk filled up (its chunks are written whole)
        kept = ("the chunks finished are kept: free some space and run the same command again "
                "to compute the rest" if Path(where["out"]).exists() else "nothing written")
        raise ConfigError(f"--out {where['out']}: writing failed ({exc.strerror or exc}); "
                          f"{kept}") from None
    if rrd is not None:
        from .viz import campaign_view
        with rrd.writing(RRD_FAILURES) as tmp:
            campaign_view.record_campaign(tmp, campaign.open_result(where["out"]))
    result_status = status.Status("campaign")
    failed = campaign.points_failed(where["out"])
    if failed:
        result_status.add("points_failed", f"{failed} of {report.points} points could not be "
                          f"computed (their reason is in the store's error variable, {where['out']})")
    if args.json:
        print(status.dumps({"scene": spec.scene.name, "experiment": spec.experiment,
                            "grid": {a.key: len(a.values) for a in spec.axes}, **report.as_dict(),
                            "points_failed_in_store": failed, "status": result_status.as_dict()}))
    else:
        rate = report.points_computed / report.wall_s if report.wall_s > 0 else 0.0
        print(f"{spec.scene.name} {spec.experiment}: {report.points} points "
              f"({report.points_stored_before} stored before), {report.points_computed} computed "
              f"in {report.blocks_computed} chunks on {report.engine} ({report.workers} workers), "
              f"{report.retries} retries, {report.points_failed} failed, {report.wall_s:.1f} s "
              f"({rate:.1f} points/s) -> {report.out}")
    return result_status.warn()


#: the benchmarks of the source checkout: beside the package in an editable
#: install, absent from an installed wheel
BENCHMARKS_DIR = Path(__file__).resolve().parents[1] / "benchmarks"


def cmd_bench_accuracy(args) -> int:
    script = BENCHMARKS_DIR / "bench_accuracy.py"
    if not script.is_file():
        print(f"mcdea-sim: error: bench accuracy runs the source checkout's "
              f"benchmarks/bench_accuracy.py, and this install has none ({script} is missing)",
              file=sys.stderr)
        return 2
    if str(BENCHMARKS_DIR) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS_DIR))
    import bench_accuracy
    return bench_accuracy.main(args.args, prog="mcdea-sim bench accuracy")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:      # --help (0) or a malformed argument (2, one line)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"mcdea-sim: error: {exc}", file=sys.stderr)
        return status.EXIT_REFUSED
    except KeyboardInterrupt:      # outputs being written were removed on the way out
        print("\nmcdea-sim: interrupted", file=sys.stderr)
        return status.EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
