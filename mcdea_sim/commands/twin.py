"""``mcdea-sim twin``: the digital twin over a recording, faster than real time.

The twin's run over the recording is :mod:`mcdea_sim.studies.twin_offline`; exit
codes: 0 the twin followed the recording (OK at the end); 3 its estimates are
no result (it ended in WARN or ERROR, or no reading could be assimilated: a
warning line, and the JSON's ``status``, say which); 2 bad input (one line).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .. import checks, scenes, status
from ..outputs import RRD_FAILURES, Output
from ..studies import defaults
from .base import Command, Progress, check_rrd

#: estimated bytes of the twin's Rerun view (a few series per update and per
#: reading used; a 60 s recording's view is about 1 MB)
TWIN_RRD_BYTES = 1 << 20

if TYPE_CHECKING:
    from ..studies.twin import TwinSettings


class TwinCommand(Command):
    name = "twin"
    position = 130
    help = "run the digital twin over a recording (estimates with uncertainty)"
    description = ("Follow a recorded device with the digital twin (an ensemble Kalman filter "
                   "whose members are the lanes of one ensemble): estimate its state and the "
                   "--params with their standard deviations at every update, and say when the "
                   "device stops matching its model. Exit 0: followed (OK at the end); 3: no "
                   "result (WARN or ERROR at the end, or nothing to assimilate); 2: bad input.")

    def add_arguments(self, p) -> None:
        p.add_argument("recording", help="NAME.mcap or a bag directory")
        p.add_argument("--params", required=True, metavar="KEY[,KEY...]",
                       help="parameters to estimate, e.g. device.gap,effects.viscosity.eta")
        p.add_argument("--scene", help="scene of the device (required for a recording not made by "
                                       "mcdea-sim)")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="change a scene field (also the start value of an estimated one)")
        p.add_argument("--twin", action="append", metavar="FIELD=VALUE",
                       help="a filter setting (members, update_period, walk, spread, boost, noise_std, "
                            "alpha, window, warn_after, clear_after, seed, threads, ...); see docs/twin.md")
        p.add_argument("--walk", action="append", metavar="KEY=VALUE",
                       help="random walk of one parameter, relative std per sqrt(s), in [0, 1]")
        p.add_argument("--spread", action="append", metavar="KEY=VALUE",
                       help="initial relative std of one parameter, in (0, 1]")
        p.add_argument("--noise", type=checks.number("--noise", "m", "white noise added to the "
                                                     "readings", 0.0, defaults.TWIN_NOISE_MAX),
                       help=f"white noise added to the readings, m, in [0, "
                            f"{defaults.TWIN_NOISE_MAX:g}] (default: the recorded scene's "
                            "sensor.noise_std for our noise-free recordings, 0 for others)")
        low, high = defaults.TWIN_RATE_RANGE
        p.add_argument("--rate", type=checks.number("--rate", "Hz", "readings used per laser at "
                                                    "most", low, high),
                       default=defaults.TWIN_RATE,
                       help=f"readings used per laser at most, Hz, in [{low:g}, {high:g}] (a rate "
                            "above the recording's takes every reading; default %(default)g)")
        p.add_argument("--topics", action="append", metavar="ROLE=TOPIC",
                       help="topic of laser_I, laser_II, membrane_I or membrane_II (default: ours)")
        p.add_argument("--window", metavar="T0:T1", help="only this stretch of the recording, s")
        p.add_argument("--json", action="store_true", help="print JSON")
        p.add_argument("--rerun", metavar="OUT.rrd", help="write the estimates and their bands as a "
                                                          "Rerun recording")
        p.add_argument("--force", action="store_true", help="replace an existing --rerun output")

    def run(self, args) -> int:
        from ..studies import (
            fit,
            twin_offline,  # the twin: only when run
        )
        from ..studies.twin import parse_keys, parse_per_key
        check_rrd(args.rerun)
        # checked as every output: not replaced without --force, written whole or not at all
        rrd = (Output("--rerun", args.rerun, (".rrd",), args.force, TWIN_RRD_BYTES)
               if args.rerun else None)
        keys = parse_keys(args.params)
        settings = settings_from(args.twin)
        overrides = dict(scenes.parse_override(item) for item in (args.set or []))
        result = twin_offline.run(args.recording, keys, settings, scene=args.scene,
                                  overrides=overrides, topics=fit.parse_topics(args.topics),
                                  window=fit.parse_window(args.window),
                                  noise=args.noise, rate=args.rate,
                                  walk=parse_per_key(args.walk, keys, "--walk"),
                                  spread=parse_per_key(args.spread, keys, "--spread"),
                                  progress=Progress("twin", not args.json).callback(),
                                  say=lambda note: print(f"mcdea-sim twin: {note}",
                                                         file=sys.stderr))
        if rrd is not None:
            from ..viz import twin_view
            with rrd.writing(RRD_FAILURES) as tmp:
                twin_view.record(tmp, result, stem=rrd.path.stem)
        result_status = status.Status.of("twin", result.problems)
        if args.json:
            print(status.dumps({**result.as_dict(), "status": result_status.as_dict()}))
        else:
            print(twin_offline.format_report(result))
        return result_status.warn()


def settings_from(items: Sequence[str] | None) -> TwinSettings:
    """``FIELD=VALUE`` items (``--twin``) -> settings (an error names the field)."""
    from ..studies.twin import TwinSettings
    values = {}
    for item in items or []:
        key, value = scenes.parse_override(item)
        values[key] = value
    return TwinSettings.from_mapping(values, "--twin")
