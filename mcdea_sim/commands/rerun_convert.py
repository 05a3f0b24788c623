"""``mcdea-sim rerun-convert``: an MCAP recording of the device as a Rerun recording."""

from __future__ import annotations

from pathlib import Path

from ..outputs import BYTES_PER_SAMPLE, RRD_FAILURES, Output
from .base import Command, check_rrd


class RerunConvertCommand(Command):
    name = "rerun-convert"
    position = 60
    help = "convert an MCAP recording to a Rerun .rrd"
    description = ("Convert a ROS 2 MCAP recording of the device (laser_*/range, "
                   "membrane_*/voltage) to a Rerun recording; open it with `rerun OUT.rrd`.")

    def add_arguments(self, p) -> None:
        p.add_argument("mcap", metavar="IN.mcap", help="the .mcap file or a bag directory holding one")
        p.add_argument("rrd", metavar="OUT.rrd", help="the Rerun recording to write")
        p.add_argument("--force", action="store_true", help="replace an existing OUT.rrd")

    def run(self, args) -> int:
        from ..viz import convert
        check_rrd(args.rrd, "OUT.rrd")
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
