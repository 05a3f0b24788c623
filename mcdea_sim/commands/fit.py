"""``mcdea-sim fit``: scene parameters identified from a recording or from sweep peaks."""

from __future__ import annotations

import sys

from .. import checks, scenes, status
from ..outputs import Output
from ..params import ConfigError
from ..studies import experiments
from .base import PLOT_BYTES, Command, scene_overrides

#: bytes held per simulated sample of a fit lane (the samples, their
#: interpolation and the residuals)
FIT_BYTES_PER_SAMPLE = 4 * experiments.SAMPLE_BYTES


class FitCommand(Command):
    name = "fit"
    position = 110
    help = "fit scene parameters to a recording (or to sweep peaks)"
    description = ("Fit scene parameters by bounded least squares: to the laser readings of a "
                   "ROS 2 MCAP recording (bag directory or .mcap) with its voltage commands "
                   "replayed, or with --target-peaks to the case-(a) sweep peaks.")

    def add_arguments(self, p) -> None:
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

    def run(self, args) -> int:
        from ..studies import fit
        fit.check_plot_path(args.plot)
        plot = Output("--plot", args.plot, fit.PLOT_SUFFIXES, args.force, PLOT_BYTES) if args.plot else None
        keys = args.params.split(",")
        if args.target_peaks is not None:
            if args.recording or args.plot or args.window or args.topics:
                raise ConfigError("--target-peaks fits a sweep: no recording, --plot, --window or --topics")
            targets = fit.parse_peaks(args.target_peaks)
            scene = scenes.load(args.scene or "paper_case_a", scene_overrides(args.set))
            result = fit.fit_peaks(scene, keys, targets, args.bounds)
        else:
            if not args.recording:
                raise ConfigError("fit: give a RECORDING (or --target-peaks)")
            data = fit.read_measurements(args.recording, args.scene, scene_overrides(args.set),
                                         fit.parse_topics(args.topics), fit.parse_window(args.window))
            if data.note:
                print(f"mcdea-sim fit: {data.note}", file=sys.stderr)
            # the lanes of one evaluation hold the whole simulated record each
            lanes = len(fit.unique_keys(keys)) + 1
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


def fit_status(result) -> status.Status:
    """A fit's problems (:attr:`mcdea_sim.studies.fit.FitResult.problems`) as a status."""
    return status.Status.of("fit", result.problems)
