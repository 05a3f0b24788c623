"""``mcdea-sim control``: a controller closed around the simulated device, offline.

The controller (:mod:`mcdea_sim.studies.control`) reads the simulated
displacement window by window and commands waveforms as the device node
takes them; the run is in simulated time, so it is deterministic. It
prints the state once a simulated second, and says whether the controller
ended locked (exit 0) or not (exit 3).
"""

from __future__ import annotations

import math

from .. import checks, scenes, status
from ..params import ConfigError
from .base import Command, scene_overrides

#: the controllers this command runs
CONTROLLERS = ("resonance",)
#: the reachable amplitude is estimated by a forward sweep this far (Hz) on
#: each side of the start frequency, within the tracker's frequency range
REACH_SPAN = 5.0
#: a set-point this much above the sweep's largest amplitude is out of reach
#: (the sweep lags a steady state by a few per cent)
REACH_MARGIN = 1.1


class ControlCommand(Command):
    name = "control"
    position = 45
    help = "close a controller around the simulated device (resonance tracking)"
    description = ("Run a controller against the scene's device in simulated time: "
                   "--controller resonance tracks a resonance of one magnet by the phase "
                   "between drive and response (a phase-locked loop on the drive frequency) "
                   "and holds its amplitude at --setpoint with the AC amplitude. Prints the "
                   "frequency, amplitude, phase error and lock state once a simulated second. "
                   "Exit 0 when it ends locked, 3 when not, 2 for bad input.")

    def add_arguments(self, p) -> None:
        from ..studies.control import TrackerParams

        p.add_argument("scene", help="shipped scene name or path to a scene YAML file")
        p.add_argument("--controller", choices=CONTROLLERS, default="resonance",
                       help="the controller (default resonance)")
        p.add_argument("--duration", type=checks.field("--duration", scenes.RunParams, "duration"),
                       help="simulated seconds (default: the scene's run.duration)")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a scene field, e.g. --set drive.freq=60")
        p.add_argument("--mode", choices=("in_phase", "anti_phase"), default="in_phase",
                       help="mode tracked: with both membranes driven, the phase between their "
                            "drives (180 deg in phase, 0 anti-phase); also the sign of the phase "
                            "target (default in_phase)")
        p.add_argument("--setpoint", type=checks.field("--setpoint", TrackerParams, "setpoint"),
                       default=TrackerParams.setpoint, metavar="AMPLITUDE_M",
                       help=f"amplitude to hold, half peak-to-peak, m (default "
                            f"{TrackerParams.setpoint:g})")
        p.add_argument("--measure", choices=("I", "II"), default="I",
                       help="magnet whose displacement is read (default I)")
        p.add_argument("--f-max", type=checks.field("--f-max", TrackerParams, "f_max"),
                       metavar="HZ", help="highest drive frequency, never passed (a fold, when "
                                          "known; default: none below 10 kHz)")
        p.add_argument("--json", action="store_true", help="print a JSON report")

    def run(self, args) -> int:
        from ..studies import control

        scene = scenes.load(args.scene, scene_overrides(args.set))
        duration = args.duration if args.duration is not None else scene.run.duration
        start = control.Drive.from_scene(scene).frequency
        if args.f_max is not None and args.f_max < start:
            raise ConfigError(f"--f-max {args.f_max:g} Hz: below the start frequency {start:g} Hz "
                              "(the scene's drive.freq; --set drive.freq=... moves it)")
        extra = {"f_max": args.f_max} if args.f_max is not None else {}
        params = control.TrackerParams(setpoint=args.setpoint, mode=args.mode,
                                       measure=args.measure, **extra)
        tracker = control.tracker_for_scene(scene, params)
        f_start = tracker.frequency
        f_from = max(params.f_min, f_start - REACH_SPAN)
        f_to = min(tracker.f_max, f_start + REACH_SPAN)
        reach = control.reachable_amplitude(scene, tracker, f_from, f_to) if f_to > f_from else 0.0
        if args.setpoint > REACH_MARGIN * reach:
            raise ConfigError(f"--setpoint {args.setpoint:g} m: beyond what the drive limits reach "
                              f"(at most about {reach:.3g} m for magnet {args.measure} with an AC "
                              f"amplitude of {tracker.ac_max:g} V from {f_from:g} to {f_to:g} Hz)")
        sim = scene.simulator()
        printer = None if args.json else SecondPrinter()
        if printer is not None:
            print(f"{scene.name}: tracking the {args.mode.replace('_', '-')} resonance of magnet "
                  f"{args.measure} at {args.setpoint * 1e3:g} mm from {f_start:g} Hz for "
                  f"{duration:g} s (reachable about {reach * 1e3:.3g} mm)")
            printer.header()
        seconds = PerSecond()

        def on_update(state) -> None:
            seconds.add(state)
            if printer is not None:
                printer.add(state)

        states, _ = control.run_tracker(sim, tracker, duration, on_update=on_update,
                                        keep_states=False)
        if printer is not None:
            printer.finish()
        result = status.Status("control")
        final = states[-1] if states else None
        if final is None or not final.locked:
            why = final.why_not if final is not None else "no update in the run (too short)"
            result.add("not_locked", f"the controller ended unlocked at t = {sim.t:g} s: {why}")
        status.guard_status(result, sim.events, sim.failed_steps, seconds.finite)
        if args.json:
            print(status.dumps({
                "scene": scene.name, "controller": args.controller, "mode": args.mode,
                "measure": args.measure, "setpoint_m": args.setpoint, "duration_s": duration,
                "start_frequency_hz": f_start, "reachable_amplitude_m": reach,
                "ac_max_v": tracker.ac_max, "phase_target_deg": math.degrees(tracker.phase_target),
                "updates": seconds.updates, "lock_time_s": tracker.lock_time,
                "locked_since_s": tracker.locked_since,
                "drops_s": tracker.drops, "f_max_hz": tracker.f_max,
                "per_second": [s.as_dict() for s in seconds.rows()],
                "final": final.as_dict() if final is not None else None,
                "guard_events": [e.as_dict() for e in sim.events],
                "status": result.as_dict()}))
        else:
            lock = (f"locked since {tracker.locked_since:.3f} s"
                    if final is not None and final.locked else "not locked")
            if tracker.lock_time is not None and tracker.lock_time != tracker.locked_since:
                lock += f" (first locked at {tracker.lock_time:.3f} s)"
            print(f"{scene.name}: {seconds.updates} updates, {lock}")
        return result.warn()


class PerSecond:
    """The last state of each whole simulated second (and the last of all),
    gathered update by update."""

    def __init__(self) -> None:
        self.done: list = []
        self.pending = None
        self.updates = 0
        self.finite = True

    def add(self, state) -> None:
        self.updates += 1
        self.finite = self.finite and math.isfinite(state.amplitude)
        if self.pending is not None and math.floor(state.time) > math.floor(self.pending.time):
            self.done.append(self.pending)
        self.pending = state

    def rows(self) -> list:
        return self.done + ([self.pending] if self.pending is not None else [])


class SecondPrinter:
    """Prints the last state of each whole simulated second as a table row,
    and the update of each drop to the lower branch."""

    def __init__(self) -> None:
        self.pending = None

    @staticmethod
    def header() -> None:
        print(f"{'t s':>7} {'f Hz':>9} {'amp mm':>8} {'phase err deg':>13} {'ac V':>7}  locked")

    def add(self, state) -> None:
        if self.pending is not None and math.floor(state.time) > math.floor(self.pending.time):
            self.show(self.pending)
        self.pending = state
        if state.why_not.startswith("dropped"):     # a drop is shown when it happens
            self.show(state)

    def finish(self) -> None:
        """Print the run's last state."""
        if self.pending is not None:
            self.show(self.pending)
            self.pending = None

    @staticmethod
    def show(state) -> None:
        why = "" if state.locked else f"  ({state.why_not})"
        print(f"{state.time:7.3f} {state.frequency:9.3f} {state.amplitude * 1e3:8.4f} "
              f"{math.degrees(state.phase_error):13.2f} {state.ac:7.1f}  "
              f"{'yes' if state.locked else 'no'}{why}")
