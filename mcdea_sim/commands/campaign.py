"""``mcdea-sim campaign``: a grid of scene values, one experiment per point, on Dask.

The command line (or a spec file, with the flags added to it) becomes a
checked :class:`~mcdea_sim.studies.campaign.Campaign` (:func:`from_command`), run
into its zarr store (:func:`mcdea_sim.studies.campaign.run`); the same command
again computes only the points not yet stored. Dask, xarray and zarr (the
``campaign`` extra) are imported only when a campaign runs.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import checks, scenes, status
from ..outputs import RRD_FAILURES, Output
from ..params import ConfigError
from .base import Command, Progress, check_rrd

if TYPE_CHECKING:
    from ..studies.campaign import Campaign

#: most LocalCluster worker processes (the memory budget may allow fewer)
MAX_WORKERS = 1024
#: bytes of a campaign map (.rrd) per grid point
CAMPAIGN_RRD_BYTES_PER_POINT = 200


class CampaignCommand(Command):
    name = "campaign"
    position = 80
    help = "a grid of parameter values, one experiment per point, on Dask"
    description = ("Run an experiment at every point of a grid of scene values (an ensemble "
                   "call per chunk of points, on a LocalCluster, an existing Dask scheduler "
                   "or in this process) into an xarray Dataset in zarr; the same command "
                   "again computes only the points not yet stored.")

    def add_arguments(self, p) -> None:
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

    def run(self, args) -> int:
        try:
            from ..studies import campaign
            campaign.check_installed()
        except ImportError as exc:
            raise ConfigError(f"campaign needs the 'campaign' extra ({exc.name} is missing): "
                              "pip install -e '.[campaign]'") from None
        options = {"settle": args.settle, "window": args.window, "sample_rate": args.sample_rate,
                   "f_from": args.f_from, "f_to": args.f_to, "rate": args.rate}
        spec, where = from_command(args.scene, args.grid, args.set, args.experiment, options,
                                   args.out, args.chunk, args.workers, args.scheduler)
        check_rrd(args.rerun)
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
            from ..viz import campaign_view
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


def _campaign_option(option: str, experiment: str, name: str):
    """A campaign option checked with its experiment's declaration (without
    importing Dask to build the parser)."""
    def parse(text: str):
        from ..studies import campaign
        return checks.field(option, campaign.EXPERIMENTS[experiment], name)(text)
    parse.__name__ = "number"
    return parse


def from_command(target: str, grid: Sequence[str] | None = None, fixed: Sequence[str] | None = None,
                 experiment: str | None = None, options: Mapping[str, Any] | None = None,
                 out: str | None = None, chunk: int | None = None, workers: int | None = None,
                 scheduler: str | None = None) -> tuple[Campaign, dict]:
    """The campaign of a command line: ``target`` a scene or a spec file
    (``is_spec``); flags add grid axes and fixed overrides to the spec's and
    replace its other values. Returns (campaign, {out, workers, scheduler})."""
    from ..studies import campaign
    spec = campaign.load_spec(target) if campaign.is_spec(target) else {
        "scene": target, "set": {}, "axes": [], "experiment": "steady", "options": {},
        "out": None, "chunk": None, "workers": None, "scheduler": None}
    for item in fixed or []:
        key, value = scenes.parse_override(item)
        spec["set"][key] = value
    axes = list(spec["axes"]) + [campaign.parse_grid(item) for item in grid or []]
    name = experiment or spec["experiment"]
    given = {k: v for k, v in (options or {}).items() if v is not None}
    known = {campaign.OPTION_ALIASES.get(k, k) for k in given}
    if name in campaign.EXPERIMENTS:
        fields = {f.name for f in dataclasses.fields(campaign.EXPERIMENTS[name])}
        wrong = sorted(k for k in known if k not in fields)
        if wrong:
            raise ConfigError(f"--{wrong[0].replace('_', '-').removeprefix('f-')}: not an option "
                              f"of --experiment {name}")
    merged = {**(spec["options"] if name == spec["experiment"] else {}), **given}
    checked = campaign.build(spec["scene"], spec["set"], axes, name, merged,
                             chunk if chunk is not None else spec["chunk"])
    where = {"out": out or spec["out"], "workers": workers if workers is not None else spec["workers"],
             "scheduler": scheduler or spec["scheduler"]}
    if not where["out"]:
        raise ConfigError("campaign: --out RESULT.zarr is required (or out: in the spec)")
    if where["workers"] is not None and (isinstance(where["workers"], bool)
                                         or not isinstance(where["workers"], int) or where["workers"] < 0):
        raise ConfigError(f"--workers {where['workers']!r}: a whole number, 0 for this process without Dask")
    if where["scheduler"] and where["workers"] is not None:
        raise ConfigError("--workers is for a LocalCluster or this process: it does not go with --scheduler")
    if where["workers"] is not None:
        checks.check_whole("--workers", where["workers"], "LocalCluster worker processes", 0, MAX_WORKERS)
    campaign.check_budget(checked, where["workers"], where["scheduler"])
    return checked, where
