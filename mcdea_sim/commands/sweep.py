"""``mcdea-sim sweep``: a chirp of the drive frequency and its resonance peaks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import checks, scenes, status
from ..outputs import (
    RRD_FAILURES,
    SAMPLE_SUFFIXES,
    Output,
    sample_output_size,
    write_samples,
)
from ..studies import experiments
from .base import Command, Progress, check_rrd, rrd_size, scene_overrides


class SweepCommand(Command):
    name = "sweep"
    position = 40
    help = "chirp frequency sweep and resonance peaks"
    description = ("Sweep the drive frequency linearly (backward when --from > --to) "
                   "and report the resonance peaks of d_I.")

    def add_arguments(self, p) -> None:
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

    def run(self, args) -> int:
        scene = scenes.load(args.scene, scene_overrides(args.set))
        check_rrd(args.rerun)
        # the sweep's own checks (rates, frequencies, sample budget) before the outputs'
        count = experiments.check_sweep(args.f_from, args.f_to, args.rate, args.sample_rate) * args.sample_rate
        directions = 2 if args.both_directions else 1
        rrd = (Output("--rerun", args.rerun, (".rrd",), args.force, rrd_size(count * directions))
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
            from ..viz import sweep_log
            with rrd.writing(RRD_FAILURES) as tmp:
                sweep_log.record_sweep(tmp, scene, sweeps)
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
