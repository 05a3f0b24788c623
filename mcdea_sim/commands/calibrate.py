"""``mcdea-sim calibrate``: measure the device against published targets, or fit it to them.

The targets, their measurement and the fit are :mod:`mcdea_sim.studies.calibrate`;
this is the command line: which targets, which parameters and bounds,
where the report and the evaluated points go. A SIGTERM or Ctrl-C stops
the workers and says where the evaluated points are (exit 130).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .. import checks, scenes, status
from ..keys import keyed_items, span_of
from ..outputs import Output, check_output_path, check_space
from ..params import ConfigError
from ..studies import defaults
from .base import Command

if TYPE_CHECKING:
    from ..studies import targets

#: bytes of one evaluated point in --cache (a JSON line of its values and measurements)
CACHE_LINE_BYTES = 4096


class CalibrateCommand(Command):
    name = "calibrate"
    position = 120
    help = "measure the device against published targets, or fit it to them"
    description = ("Measure every target of a target file (default: the paper's) at the "
                   "scenes' values and print each residual; with --fit, fit the file's "
                   "parameters within their physical bounds from its starting points. Exit "
                   "0 when done, 3 when the fit did not converge or ended at a bound, 2 for "
                   "bad input, 130 when interrupted.")

    def add_arguments(self, p) -> None:
        p.add_argument("targets", nargs="?", default="paper",
                       help="shipped target file name (paper) or a path to one")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="set a scene field on every target's scene (not a fitted one)")
        p.add_argument("--only", metavar="NAME[,NAME...]", help="only these targets")
        p.add_argument("--skip", metavar="NAME[,NAME...]", help="all targets but these")
        p.add_argument("--fit", action="store_true", help="fit the parameters to the targets")
        p.add_argument("--params", metavar="KEY[,KEY...]",
                       help="parameters to fit (default: those of the file with fit: true)")
        p.add_argument("--bounds", action="append", metavar="KEY=LO:HI",
                       help="replace a parameter's bounds from the file (to see what lies beyond "
                            "its physical bounds)")
        p.add_argument("--starts", type=checks.whole("--starts", "starting points used", 1, 1000),
                       help="use the first N starting points of the file")
        p.add_argument("--start", action="append", metavar="KEY=V[,KEY=V...]",
                       help="a starting point instead of the file's (repeat for more)")
        p.add_argument("--refine", type=checks.whole("--refine", "starts refined", 1, 1000),
                       default=defaults.CALIBRATE_REFINE,
                       help=f"starts refined by least squares after screening (default {defaults.CALIBRATE_REFINE})")
        p.add_argument("--max-evaluations",
                       type=checks.whole("--max-evaluations", "evaluations per start", 1, 100000),
                       default=defaults.CALIBRATE_MAX_EVALUATIONS,
                       help=f"evaluations per refined start (default {defaults.CALIBRATE_MAX_EVALUATIONS})")
        p.add_argument("--workers", type=checks.whole("--workers", "worker processes", 0, 256),
                       default=defaults.CALIBRATE_WORKERS,
                       help=f"worker processes (default {defaults.CALIBRATE_WORKERS}; 0: this process)")
        p.add_argument("--cache", metavar="FILE.jsonl",
                       help="evaluated points are appended here and reused (default with --out: "
                            "OUT.evaluations.jsonl)")
        p.add_argument("--out", metavar="RESULT.json", help="write the JSON report here")
        p.add_argument("--force", action="store_true", help="replace an existing --out")
        p.add_argument("--json", action="store_true", help="print the JSON report (strict JSON)")

    def run(self, args) -> int:
        """The subcommand: a SIGTERM or Ctrl-C stops the workers and says where
        the evaluated points are (exit 130)."""
        import signal
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            return _run(args)
        finally:
            signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    from ..studies import calibrate, targets  # the studies: only when run

    tfile = targets.load(args.targets)
    only = _names(args.only, "--only", tfile)
    skip = _names(args.skip, "--skip", tfile)
    if only and skip:
        raise ConfigError("--only and --skip: give one of them")
    if skip:
        only = [t.name for t in tfile.targets if t.name not in skip]
        if not only:
            raise ConfigError("--skip: every target left out")
    tfile = tfile.subset(only)
    fixed = dict(scenes.parse_override(item) for item in (args.set or []))
    for t in tfile.targets:
        scenes.load(t.scene, {**t.overrides, **fixed})      # a bad --set: one line, exit 2
    out = Output("--out", args.out, (".json",), args.force) if args.out else None
    cache = args.cache or (f"{args.out}.evaluations.jsonl" if args.out else None)
    if cache:       # appended to and reused: an existing cache is no overwrite
        check_output_path("--cache", cache, exists="append")
        check_space("--cache", cache, CACHE_LINE_BYTES)
    say = (lambda text: print(text, file=sys.stderr, flush=True)) if not args.json else None
    evaluator = calibrate.Evaluator(tfile, fixed, args.workers if args.fit else 0, cache)
    try:
        if not args.fit:
            found = evaluator.evaluate([{}])[0]
            rows = calibrate.target_rows(tfile, found, fixed)
            found = calibrate.rows_status(rows)
            report = {"targets": str(tfile.path), "values": fixed, "rows": rows,
                      "status": found.as_dict()}
            _write_report(out, report)
            print(status.dumps(report) if args.json else calibrate.table_text(rows))
            return found.warn()
        return _fit(args, tfile, fixed, evaluator, out, say)
    except KeyboardInterrupt:
        evaluator.close(wait=False)
        where = (f"; the {evaluator.computed} points evaluated are in {cache}: the same command "
                 "again reuses them") if cache else ""
        print(f"mcdea-sim calibrate: interrupted{where}", file=sys.stderr)
        return status.EXIT_INTERRUPTED
    finally:
        evaluator.close()


def _fit(args, tfile: targets.TargetFile, fixed: dict, evaluator, out: Output | None,
         say) -> int:
    """``--fit``: the parameters checked (fitted ones among the file's, none
    also set), their bounds and starts, the fit and its report."""
    from ..studies import calibrate
    known = {p.key: p for p in tfile.parameters}
    if args.params:
        keys = [k.strip() for k in args.params.split(",") if k.strip()]
    else:
        keys = [p.key for p in tfile.parameters if p.fit]
    if not keys:
        raise ConfigError("--params: no parameter to fit (the file lists none with fit: true)")
    for k in keys:
        if k not in known:
            raise ConfigError(f"--params {k}: not a parameter of {tfile.path.name}; allowed: "
                              f"{', '.join(known) or '(none)'}")
        if k in fixed:
            raise ConfigError(f"--params {k}: also given with --set; a fitted parameter "
                              "starts at the file's starting points")
    if len(set(keys)) != len(keys):
        raise ConfigError(f"--params {args.params}: a parameter is named twice")
    tfile = _with_bounds(tfile, args.bounds or [], keys)
    given = [_start(text, keys) for text in (args.start or [])]
    result = calibrate.fit(tfile, keys, evaluator, args.starts, args.refine, args.max_evaluations,
                 progress=say, given=given)
    rows = calibrate.target_rows(tfile, result.found, {**fixed, **result.best})
    found = calibrate.rows_status(rows, calibrate.fit_status(result))
    report = {"targets": str(tfile.path), "fixed": fixed, "parameters": keys,
              "bounds": {k: [float(lo), float(hi)] for k, lo, hi in
                         zip(keys, result.lower, result.upper)},
              "best": result.best, "converged": result.converged,
              "message": result.message, "evaluations": result.evaluations,
              "points_computed": evaluator.computed, "points_reused": evaluator.reused,
              "wall_s": result.wall_s,
              "starts": [dataclasses.asdict(s) for s in result.starts],
              **result.analysis, "rows": rows, "status": found.as_dict()}
    _write_report(out, report)
    print(status.dumps(report) if args.json else calibrate.fit_text(result, rows))
    return found.warn()


def _names(text: str | None, option: str, tfile: targets.TargetFile) -> list[str]:
    if text is None:
        return []
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = [t.name for t in tfile.targets]
    for n in names:
        if n not in known:
            raise ConfigError(f"{option} {n}: no such target; allowed: {', '.join(known)}")
    return names


def _with_bounds(tfile: targets.TargetFile, items: Sequence[str], keys: Sequence[str]
                 ) -> targets.TargetFile:
    """The file with ``KEY=LO:HI`` bounds replacing its own (KEY fitted)."""
    params = {p.key: p for p in tfile.parameters}
    for item, key, text in keyed_items(items, keys, "--bounds", "KEY=LO:HI",
                                              among="the fitted parameters"):
        low, high = span_of(text, "--bounds", item)
        if not 0.0 < low < high or not math.isfinite(high):
            raise ConfigError(f"--bounds {item!r}: need 0 < LO < HI (the fit works in the "
                              "logarithm of the parameter)")
        params[key] = dataclasses.replace(params[key], low=low, high=high,
                                          why=f"--bounds {low:g}:{high:g} (the file: "
                                              f"{params[key].low:g}:{params[key].high:g})")
    return dataclasses.replace(tfile, parameters=tuple(params.values()))


def _start(text: str, keys: Sequence[str]) -> dict[str, float]:
    """``KEY=V,KEY=V`` -> a starting point (keys among the fitted ones)."""
    point = {}
    for item, key, raw in keyed_items([text], keys, "--start", "KEY=V[,KEY=V...]",
                                             among="the fitted parameters"):
        try:
            point[key] = float(raw)
        except ValueError:
            raise ConfigError(f"--start {item!r}: {raw!r} is not a number") from None
    return point


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _write_report(out: Output | None, report: dict) -> None:
    """The report as strict JSON, written whole or not at all."""
    if out is None:
        return
    with out.writing() as tmp:
        tmp.write_text(status.dumps(report) + "\n", encoding="utf-8")
