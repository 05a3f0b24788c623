"""``mcdea-sim``: the offline command line of the simulator."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import experiments, scenes
from .model import SAMPLE_COLUMNS, mode_kind
from .outputs import SAMPLE_SUFFIXES, check_output_path, write_samples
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
        print(json.dumps(result, indent=2))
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
    return [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def cmd_run_each(args, scene, duration) -> int:
    """``run --each``: every combination as one lane of an ensemble (one compiled call)."""
    from .ensemble import Ensemble
    lanes = _lanes(args.each)
    if args.out:
        if Path(args.out).suffix != ".npz":
            raise ConfigError(f"--out {args.out}: with --each the output is .npz (a lane axis)")
        check_output_path("--out", args.out, (".npz",))
    experiments.check_sample_budget(duration * len(lanes), scene.run.sample_rate,
                                    f"an ensemble of {len(lanes)} lanes",
                                    "--each/--duration/run.sample_rate")
    ensemble = Ensemble.from_scene(scene, lanes)
    results = ensemble.run(duration)
    if args.out:
        path = Path(args.out)
        rows = max(len(r) for r in results)
        stacked = np.full((len(results), rows, len(SAMPLE_COLUMNS)), np.nan)
        for i, r in enumerate(results):
            stacked[i, :len(r)] = r.data
        np.savez(path, **{name: stacked[:, :, i] for i, name in enumerate(SAMPLE_COLUMNS)},
                 **{f"lane_{k}": np.array([lane[k] for lane in lanes]) for k in lanes[0]})
    summaries = []
    for lane, sim, samples in zip(lanes, ensemble.lanes, results):
        stats = SampleStats()
        stats.add(samples)
        summary = _summary(scene, sim, stats, {"overrides": lane})
        half = samples.data[len(samples) // 2:, 1:3]
        if len(half):
            summary["amplitude_m"] = {"I": float(np.nanmax(half[:, 0]) - np.nanmin(half[:, 0])) / 2,
                                      "II": float(np.nanmax(half[:, 1]) - np.nanmin(half[:, 1])) / 2}
        summaries.append(summary)
    if args.json:
        print(json.dumps({"scene": scene.name, "lanes": summaries}, indent=2))
    else:
        print(f"{scene.name}: {len(lanes)} lanes, {duration:g} s simulated each")
        keys = list(lanes[0])
        print("  ".join(f"{k:>22}" for k in keys) + "  amplitude I mm  amplitude II mm  events")
        for lane, summary in zip(lanes, summaries):
            amp = summary.get("amplitude_m", {"I": math.nan, "II": math.nan})
            print("  ".join(f"{lane[k]!s:>22}" for k in keys)
                  + f"  {amp['I'] * 1e3:14.4f}  {amp['II'] * 1e3:15.4f}  {len(summary['guard_events'])}")
    return 0


def cmd_run(args) -> int:
    overrides = _overrides(args.set)
    scene = scenes.load(args.scene, overrides)
    duration = _run_option("duration", args.duration if args.duration is not None
                           else scene.run.duration)
    if args.each:
        if args.record or args.rerun:
            raise ConfigError("--each runs an ensemble: --record and --rerun take a single run")
        return cmd_run_each(args, scene, duration)
    out = check_output_path("--out", args.out, SAMPLE_SUFFIXES) if args.out else None
    _check_rrd(args.rerun)
    if args.rerun:
        check_output_path("--rerun", args.rerun, (".rrd",))
    holding = [what for what, used in (("--out .npz", out is not None and out.suffix == ".npz"),
                                       ("--rerun", args.rerun), ("--record", args.record)) if used]
    if holding:
        experiments.check_sample_budget(duration, scene.run.sample_rate,
                                        f"a run with {', '.join(holding)}",
                                        "--duration/run.sample_rate")
    sim = scene.simulator()
    progress = Progress("run", not args.json)
    stats = SampleStats()
    record_error = None
    if holding:
        if args.record:
            from .recording.subcommands import run_recorded
            samples, record_error = run_recorded(args.record, scene, sim, duration, progress)
        else:
            samples = experiments.run_with_progress(sim, duration, progress)
        stats.add(samples)
        if out is not None:
            write_samples(out, samples)
        if args.rerun:
            from .viz import rerun_log
            rerun_log.record_run(args.rerun, scene, samples, sim.events)
    else:   # streamed: one chunk in memory at a time
        stream = CsvStream(out) if out is not None else None
        try:
            for chunk in experiments.run_chunks(sim, duration, progress=progress.callback()):
                stats.add(chunk)
                if stream is not None:
                    stream.add(chunk)
        finally:
            if stream is not None:
                stream.close()
    summary = _summary(scene, sim, stats)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{scene.name}: {duration:g} s simulated, {stats.count} samples, "
              f"finite={summary['finite']}, {len(sim.events)} guard events")
    if record_error is not None:   # the run's other outputs are written: report it last
        raise record_error
    return 0


def _check_rrd(path: str | None) -> None:
    if path is not None and Path(path).suffix != ".rrd":
        raise ConfigError(f"--rerun {path}: the file must end in .rrd")


def cmd_sweep(args) -> int:
    scene = scenes.load(args.scene, _overrides(args.set))
    _check_rrd(args.rerun)
    if args.rerun:
        check_output_path("--rerun", args.rerun, (".rrd",))
    if args.out:
        check_output_path("--out", args.out, SAMPLE_SUFFIXES)
    result = experiments.sweep(scene, args.f_from, args.f_to, args.rate,
                               sample_rate=args.sample_rate,
                               progress=Progress("sweep", not args.json))
    # the return sweep (--both-directions) starts afresh from the scene's initial state
    sweeps = {"forward" if args.f_to > args.f_from else "backward": result}
    if args.both_directions:
        sweeps["backward" if args.f_to > args.f_from else "forward"] = experiments.sweep(
            scene, args.f_to, args.f_from, args.rate, sample_rate=args.sample_rate,
            progress=Progress("return sweep", not args.json))
    if args.out:
        write_samples(Path(args.out), result.samples)
    if args.rerun:
        from .viz import rerun_log
        rerun_log.record_sweep(args.rerun, scene, sweeps)
    peaks = [p.as_dict() for p in result.peaks]
    if args.json:
        report = {"scene": scene.name, "from_hz": args.f_from, "to_hz": args.f_to,
                  "rate_hz_per_s": args.rate, "peaks": peaks,
                  "finite": bool(np.isfinite(result.samples.data[:, :5]).all()),
                  "guard_events": [e.as_dict() for e in result.simulator.events]}
        if args.both_directions:
            report["return_sweep"] = {"from_hz": args.f_to, "to_hz": args.f_from,
                                      "peaks": [p.as_dict() for p in list(sweeps.values())[1].peaks]}
        print(json.dumps(report, indent=2))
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
    return 0


def cmd_rerun_convert(args) -> int:
    from .viz import convert
    summary = convert.convert(args.mcap, args.rrd)
    print(f"{args.rrd}: {summary['samples']} samples from {len(summary['topics'])} topics "
          f"(sensor: {summary['sensor']})")
    return 0


#: seconds of a brute-force sweep left out of the orbits plot (start transient)
SWEEP_START_TRANSIENT_S = 2.0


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
    if args.follow:
        space.value(args.param2)
    step = args.step
    options = orbits.Options(ds=step, ds_max=max(step, args.max_step),
                             max_points=args.max_points, switch=not args.no_switch,
                             settle_s=args.settle, segments=args.segments)
    result = orbits.compute(space, args.param, args.p_from, args.p_to, options, progress=say)
    if args.follow:
        orbits.follow_bifurcations(result, args.follow, args.param2, args.to2, options, progress=say)
    sweeps = {}
    if args.sweep_rate > 0 and args.param == "drive.freq" and (args.plot or args.rerun):
        for direction, (a, b) in {"forward": (min(args.p_from, args.p_to), max(args.p_from, args.p_to)),
                                  "backward": (max(args.p_from, args.p_to),
                                               min(args.p_from, args.p_to))}.items():
            say(f"{direction} brute-force sweep {a:g} -> {b:g} Hz at {args.sweep_rate:g} Hz/s")
            swept = experiments.sweep(space.scene, a, b, args.sweep_rate)
            from .analysis import sweep_envelope
            window = min(1.0, max(0.1, 0.5 / args.sweep_rate))
            centre, freq, amp = sweep_envelope(swept.samples.t, swept.samples.column("d_I"),
                                               swept.drive_hz, window)
            settled = centre > SWEEP_START_TRANSIENT_S     # the start transient is no response
            sweeps[direction] = (freq[settled], amp[settled])
    title = f"{space.scene.name}: periodic orbits in {args.param}"
    if args.plot:
        from . import orbits_view
        orbits_view.save_figure(orbits_view.response_figure(result, title, sweeps), args.plot)
    if args.rerun:
        from . import orbits_view
        orbits_view.record(args.rerun, result, title, sweeps)
    report = {"scene": space.scene.name, **result.as_dict()}
    if args.json:
        print(json.dumps(report, indent=2))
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
            print(f"  {curve['kind']} curve from {curve['start']['param']:.6g}: {len(curve['points'])} "
                  f"points, {args.param2} {curve.get('param2_min', float('nan')):.6g} .. "
                  f"{curve.get('param2_max', float('nan')):.6g}; {curve['stopped']}")
    for failure in result.failures:
        where = "" if failure.where is None else f" at {args.param} = {failure.where:.6g}"
        print(f"mcdea-sim orbits: branch {failure.branch} stopped{where}: {failure.reason}",
              file=sys.stderr)
    return 0 if any(b.points for b in result.branches) else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
    p.add_argument("--duration", type=float, help="simulated seconds (default: the scene's run.duration)")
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
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", help="chirp frequency sweep and resonance peaks",
                       description="Sweep the drive frequency linearly (backward when --from > --to) "
                                   "and report the resonance peaks of d_I.")
    p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
    p.add_argument("--from", dest="f_from", type=float, required=True, help="start frequency, Hz")
    p.add_argument("--to", dest="f_to", type=float, required=True, help="end frequency, Hz")
    p.add_argument("--rate", type=float, default=1.0, help="sweep rate, Hz/s (default 1)")
    p.add_argument("--sample-rate", type=float, default=2000.0, help="output sample rate, Hz")
    p.add_argument("--out", help="write the samples to .csv or .npz")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field")
    p.add_argument("--json", action="store_true", help="print JSON with the peaks")
    p.add_argument("--rerun", metavar="OUT.rrd",
                   help="write a Rerun recording with the frequency response (open it with `rerun OUT.rrd`)")
    p.add_argument("--both-directions", action="store_true",
                   help="also sweep back from --to to --from (hysteresis; JSON key return_sweep)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("orbits", help="periodic orbits, their stability and bifurcations",
                       description="Find the periodic orbit a brute-force run settles to at --from by "
                                   "shooting, continue it to --to by pseudo-arclength continuation "
                                   "(through folds), with Floquet multipliers and stability; locate "
                                   "folds, period doublings and Neimark-Sacker points and follow the "
                                   "period-two branches. Exit 1 when no orbit was found.")
    p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
    p.add_argument("--param", default="drive.freq",
                   help="parameter: drive.freq (every AC-driven membrane), drive.I.<field> / "
                        "drive.II.<field> (ratio, phase, dc, ac), device.<field>, "
                        "effects.<effect>.<field> (all runtime data: no compile)")
    p.add_argument("--from", dest="p_from", type=float, required=True, help="start value")
    p.add_argument("--to", dest="p_to", type=float, required=True, help="end value")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field")
    p.add_argument("--json", action="store_true", help="print JSON: branches, bifurcations, failures")
    p.add_argument("--plot", metavar="OUT.png", help="write the response diagram")
    p.add_argument("--rerun", metavar="OUT.rrd", help="write the response diagram as a Rerun recording")
    p.add_argument("--step", type=float, default=0.01,
                   help="first continuation step (scaled: 1 is the whole parameter range; default 0.01)")
    p.add_argument("--max-step", type=float, default=0.05, help="largest continuation step (default 0.05)")
    p.add_argument("--max-points", type=int, default=1000, help="points per branch (default 1000)")
    p.add_argument("--settle", type=float, default=4.0,
                   help="brute-force run before shooting, s (default 4)")
    p.add_argument("--segments", type=int, default=0,
                   help="multiple-shooting segments (default 0: from the multipliers)")
    p.add_argument("--no-switch", action="store_true", help="do not follow period-two branches")
    p.add_argument("--sweep-rate", type=float, default=1.0,
                   help="brute-force sweeps drawn under the branches, Hz/s (0: none; drive.freq only)")
    p.add_argument("--follow", choices=("fold", "period_doubling"),
                   help="follow each bifurcation of this kind in a second parameter")
    p.add_argument("--param2", help="second parameter of --follow")
    p.add_argument("--to2", type=float, help="where --follow takes the second parameter")
    p.set_defaults(func=cmd_orbits)

    p = sub.add_parser("rerun-convert", help="convert an MCAP recording to a Rerun .rrd",
                       description="Convert a ROS 2 MCAP recording of the device (laser_*/range, "
                                   "membrane_*/voltage) to a Rerun recording; open it with `rerun OUT.rrd`.")
    p.add_argument("mcap", metavar="IN.mcap", help="the .mcap file or a bag directory holding one")
    p.add_argument("rrd", metavar="OUT.rrd", help="the Rerun recording to write")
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
    p.add_argument("--scene", help="scene of the device (required for a recording not made by "
                                   "mcdea-sim; its drive is replaced by the commands)")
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
    p.set_defaults(func=cmd_fit)


def cmd_fit(args) -> int:
    from . import fit
    fit.check_plot_path(args.plot)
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
        result = fit.fit(data, keys, args.bounds)
        if args.plot:
            fit.plot_time_series(data, result, args.plot)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2, default=float))
    else:
        print(fit.format_report(result))
    return 0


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
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default one per core; "
                                               "0: this process, no Dask)")
    p.add_argument("--chunk", type=int, help="points per chunk (one ensemble call; default 32)")
    p.add_argument("--settle", type=float, help="steady: settling time, s (default 1)")
    p.add_argument("--window", type=float, help="steady: analysis window, s (default 1)")
    p.add_argument("--sample-rate", type=float, help="samples per s analysed (default 2000)")
    p.add_argument("--from", dest="f_from", type=float, help="sweep: start frequency, Hz (default 0)")
    p.add_argument("--to", dest="f_to", type=float, help="sweep: end frequency, Hz (default 120)")
    p.add_argument("--rate", type=float, help="sweep: rate, Hz/s (default 1)")
    p.add_argument("--rerun", metavar="OUT.rrd", help="write a Rerun map of the amplitude over the "
                                                      "first two grid keys (hover: the point's values)")
    p.add_argument("--json", action="store_true", help="print a JSON summary (no progress bar)")
    p.set_defaults(func=cmd_campaign)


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
    try:
        report = campaign.run(spec, where["out"], scheduler=where["scheduler"],
                              workers=where["workers"], progress=Progress("campaign", not args.json))
    except KeyboardInterrupt:
        print(f"\nmcdea-sim: interrupted; the chunks finished are in {where['out']}: "
              "the same command again computes the rest", file=sys.stderr)
        return 130
    if args.rerun:
        from .viz import campaign_view
        campaign_view.record_campaign(args.rerun, campaign.open_result(where["out"]))
    if args.json:
        print(json.dumps({"scene": spec.scene.name, "experiment": spec.experiment,
                          "grid": {a.key: len(a.values) for a in spec.axes}, **report.as_dict()}, indent=2))
    else:
        rate = report.points_computed / report.wall_s if report.wall_s > 0 else 0.0
        print(f"{spec.scene.name} {spec.experiment}: {report.points} points "
              f"({report.points_stored_before} stored before), {report.points_computed} computed "
              f"in {report.blocks_computed} chunks on {report.engine} ({report.workers} workers), "
              f"{report.retries} retries, {report.points_failed} failed, {report.wall_s:.1f} s "
              f"({rate:.1f} points/s) -> {report.out}")
    return 0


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
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"mcdea-sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
