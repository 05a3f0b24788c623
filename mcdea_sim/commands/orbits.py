"""``mcdea-sim orbits``: periodic orbits, their stability and bifurcations.

The orbit found at ``--from`` by shooting, continued to ``--to``
(:mod:`mcdea_sim.studies.orbits`), optionally each bifurcation of a kind followed
in a second parameter, drawn (``--plot``, ``--rerun``) over brute-force
sweeps and reported; exit 3 when no orbit was found or a branch stopped
before the end of its range.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import checks, status
from ..outputs import RRD_FAILURES, Output
from ..params import ConfigError
from ..studies import experiments
from .base import PLOT_BYTES, Command, check_rrd, scene_overrides

#: orbits option limits: points per branch, brute-force settling (s; about 20 s
#: of stepping for the paper's scenes), multiple-shooting segments (the
#: multipliers ask for at most 8 per period)
MAX_BRANCH_POINTS = 100_000
MAX_SETTLE_S = 1.0e4
MAX_SEGMENTS = 64
#: seconds of a brute-force sweep left out of the orbits plot (start transient)
SWEEP_START_TRANSIENT_S = 2.0
#: sample rate of the brute-force sweeps drawn under the branches, Hz
ORBITS_SWEEP_SAMPLE_RATE = 2000.0
#: largest fixed steps per drive period of the shooting (a low frequency
#: asks for many: 1 / (f * 2.5e-4 s)); past it a continuation takes hours
MAX_STEPS_PER_PERIOD = 200_000
#: bytes of an orbits .rrd per point
ORBITS_RRD_BYTES_PER_POINT = 400


class OrbitsCommand(Command):
    name = "orbits"
    position = 50
    help = "periodic orbits, their stability and bifurcations"
    description = ("Find the periodic orbit a brute-force run settles to at --from by "
                   "shooting, continue it to --to by pseudo-arclength continuation "
                   "(through folds), with Floquet multipliers and stability; locate "
                   "folds, period doublings and Neimark-Sacker points and follow the "
                   "period-two branches. Exit 3 when no orbit was found or a "
                   "branch stopped early (docs/cli.md).")

    def add_arguments(self, p) -> None:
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

    def run(self, args) -> int:
        from ..studies import orbits

        quiet = args.json

        def say(text: str) -> None:
            if not quiet:
                print(text, file=sys.stderr)

        space, draw_sweeps = _checked_request(args)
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
        sweeps = _brute_force_sweeps(args, space, say) if draw_sweeps else {}
        title = f"{space.scene.name}: periodic orbits in {args.param}"
        if plot is not None:
            from ..viz import orbits_view
            with plot.writing() as tmp:
                orbits_view.save_figure(orbits_view.response_figure(result, title, sweeps), tmp)
        if rrd is not None:
            from ..viz import orbits_view
            with rrd.writing(RRD_FAILURES) as tmp:
                orbits_view.record(tmp, result, title, sweeps)
        result_status = _orbits_status(result, args.param, args.param2)
        report = {"scene": space.scene.name, **result.as_dict(), "status": result_status.as_dict()}
        if args.json:
            print(status.dumps(report))
        else:
            _print_report(result, args.param, args.param2)
        return result_status.warn()


def _checked_request(args):
    """The parameter space of the scene and whether brute-force sweeps are
    drawn, every option checked (one line) before any work: the values of
    the parameters, the shooting's steps per period, the sweeps' samples."""
    from ..studies import orbits
    if args.follow and not (args.param2 and args.to2 is not None):
        raise ConfigError("--follow needs --param2 KEY and --to2 VALUE")
    if args.plot and Path(args.plot).suffix != ".png":
        raise ConfigError(f"--plot {args.plot}: the file must end in .png")
    check_rrd(args.rerun)
    space = orbits.ParameterSpace(args.scene, scene_overrides(args.set))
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
    return space, draw_sweeps


def _brute_force_sweeps(args, space, say) -> dict:
    """The forward and backward sweeps drawn under the branches: direction ->
    (drive frequency, amplitude of d_I) after the start transient."""
    from ..analysis import sweep_envelope
    sweeps = {}
    for direction, (a, b) in {"forward": (min(args.p_from, args.p_to), max(args.p_from, args.p_to)),
                              "backward": (max(args.p_from, args.p_to),
                                           min(args.p_from, args.p_to))}.items():
        say(f"{direction} brute-force sweep {a:g} -> {b:g} Hz at {args.sweep_rate:g} Hz/s")
        swept = experiments.sweep(space.scene, a, b, args.sweep_rate,
                                  sample_rate=ORBITS_SWEEP_SAMPLE_RATE)
        window = min(1.0, max(0.1, 0.5 / args.sweep_rate))
        centre, freq, amp = sweep_envelope(swept.samples.t, swept.samples.column("d_I"),
                                           swept.drive_hz, window)
        settled = centre > SWEEP_START_TRANSIENT_S     # the start transient is no response
        sweeps[direction] = (freq[settled], amp[settled])
    return sweeps


def _print_report(result, param: str, param2: str | None) -> None:
    """The branches, bifurcations and curves for a person."""
    for branch in result.branches:
        pts = branch.points
        if not pts:
            continue
        stable = sum(p.stable for p in pts)
        print(f"branch {branch.id}: period x{branch.period_multiple}, {len(pts)} points "
              f"({stable} stable), {param} {pts[0].param:.6g} .. {pts[-1].param:.6g}; "
              f"from {branch.origin}; {branch.stopped}")
    for bif in result.bifurcations:
        print(f"  {bif.kind:16s} {param} = {bif.param:10.5f}  branch {bif.branch}  "
              f"amplitude d_I {bif.amplitude_m[0] * 1e3:.4f} mm, d_II {bif.amplitude_m[1] * 1e3:.4f} mm")
    for curve in result.curves:
        print(f"  {curve.kind} curve from {curve.start['param']:.6g}: {len(curve.points)} "
              f"points, {param2} {curve.param2_min:.6g} .. "
              f"{curve.param2_max:.6g}; {curve.stopped}")

def _orbit_value(space, key: str, value: float, option: str) -> None:
    """Refuse (one line) a parameter value its field does not allow, before any work."""
    from ..studies.orbits import OrbitFailure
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
