"""Resonance tracking: a phase-locked loop on a resonance of the device, and its offline run.

:class:`ResonanceTracker` is a controller without ROS. It drives the
membranes as a function generator does (:class:`~mcdea_sim.waveforms.WaveformCommand`:
DC, AC amplitude, frequency and phase per membrane, the commands the
device node accepts) and reads one magnet's displacement. Every update
covers a whole number of drive periods (:attr:`TrackerParams.periods`):

- **phase loop**: the displacement is demodulated against the cosine and
  sine of the drive phase (a least-squares fit of a mean, the first and the
  second harmonic over the window, so the window need not hold a whole
  number of samples); the phase of the first harmonic behind the drive is
  about -90 deg at a primary resonance (0 well below it, -180 deg well
  above). A PI law on the phase error moves the drive frequency; every new
  frequency continues the running phase (:func:`~mcdea_sim.waveforms.continue_segment`),
  so the voltage never jumps;
- **amplitude loop**: the amplitude (half the peak-to-peak over a drive
  period of the window's fitted mean and two harmonics: between the
  samples, where a 1 kHz laser's samples miss the peaks)
  is held at a set-point by the AC amplitude. Near a resonance the
  amplitude answers the AC amplitude with a lag (``response_time``, about
  ``|dphase/dfrequency| / 2 pi``); from the window's amplitude and the AC
  amplitude through that lag the loop estimates the device's gain and sets
  the AC amplitude that closes the gap to the set-point in
  ``settle_time`` (so its speed does not depend on how strongly the device
  responds, and it has no steady error whatever the lag). The DC voltage
  stays fixed and the AC amplitude within ``[0, ac_max]``, ``ac_max`` at
  most the DC voltage (the voltage stays >= 0) and the voltage within the
  limits;
- **mode**: with both membranes driven, the phase between their drives
  selects the mode (a voltage softens its membrane, so it pushes magnet I
  up and magnet II down): 180 deg drives the in-phase mode (both magnets
  move together), 0 deg the anti-phase mode. The sign of the phase target
  follows from the same rule for the magnet measured;
- **the fold**: the frequency never goes past ``f_max`` (a fold, when it is
  known). A primary resonance that bends to higher frequencies ends at a
  fold; past it the response falls to the lower branch. A fall the
  amplitude loop does not explain (the amplitude far below the set-point,
  with the phase well past the resonance, after the set-point was reached)
  is a drop: the tracker takes the frequency of the drop, less
  :attr:`TrackerParams.fold_margin`, as its new ``f_max``, lowers the
  frequency by :attr:`TrackerParams.recovery_step` and climbs back with the
  phase loop. A fold found in a transient can lie below the steady one:
  while the phase loop presses against a found limit with the set-point
  reached, the limit rises at :attr:`TrackerParams.fold_creep`; the
  ``f_max`` given is never passed.

Each update returns a :class:`TrackerState` (time, frequency, phase
error, amplitude, set-point, whether locked and why not) and the commands
to apply from its time on. :func:`run_tracker` runs a tracker against a
:class:`~mcdea_sim.simulator.Simulator` in simulated time (the readings
are the simulated displacement, without the laser model's noise).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from ..keys import driven_sides
from ..params import ConfigError, Params, param
from ..scenes import Scene
from ..signals import Cosine, FixedPower, Signal, Waveform
from ..simulator import Simulator
from ..waveforms import WaveformCommand

TWO_PI = 2.0 * math.pi
SIDES = ("I", "II")
#: the modes a tracker can hold, and the phase between the two drives (rad) that excites each
MODES = {"in_phase": math.pi, "anti_phase": 0.0}
#: largest relative change of the AC amplitude in one update (far from the
#: set-point, and at a start far off resonance, the gain estimate is poor)
MAX_AC_CHANGE = 0.25
#: least AC amplitude the amplitude loop goes down to, as a fraction of ac_max
#: (a zero amplitude has no phase to lock to, and the gain estimate divides by it)
MIN_AC_FRACTION = 1e-3
#: the highest voltage a command may take without an amplifier in the scene, V
#: (the device node's default ``v_max``)
DEFAULT_V_MAX = 5000.0
#: readings this close to a window's edge (s) are on it (StreamTracker)
TIME_TOLERANCE = 1e-9
#: window of the sweep envelope that estimates the reachable amplitude, s
SWEEP_WINDOW = 0.25


@dataclasses.dataclass(frozen=True)
class TrackerParams(Params):
    """What the tracker holds and how (SI units)."""
    section = "controller"
    setpoint: float = param(1.0e-3, "m", "amplitude to hold, half peak-to-peak of the measured "
                            "magnet's displacement", 0.0, 0.05, low_open=True)
    mode: str = param("in_phase", "", "mode tracked: the phase between the two drives (180 deg "
                      "in phase, 0 anti-phase) and the sign of the phase target",
                      choices=tuple(MODES))
    measure: str = param("I", "", "magnet whose displacement is read", choices=SIDES)
    periods: float = param(4.0, "-", "drive periods per update (whole)", 1.0, 1000.0)
    phase_target: float | None = param(None, None, "phase of the response behind the drive at "
                                       "the resonance, rad (default -pi/2 or +pi/2 by mode and "
                                       "magnet)")
    phase_kp: float = param(1.0, "Hz/rad", "proportional gain of the phase loop", 0.0, 100.0)
    phase_ki: float = param(6.0, "Hz/(rad s)", "integral gain of the phase loop", 0.0, 1000.0)
    max_frequency_step: float = param(0.5, "Hz", "largest frequency change in one update",
                                      0.0, 100.0, low_open=True)
    amplitude_gain: float = param(1.0, "-", "fraction of the way to the AC amplitude that "
                                  "gives the set-point taken in one update", 0.0, 1.0,
                                  low_open=True)
    settle_time: float = param(0.1, "s", "time in which the amplitude loop aims to close the "
                               "gap to the set-point", 0.0, 100.0, low_open=True)
    response_time: float = param(0.2, "s", "time constant of the amplitude's answer to the AC "
                                 "amplitude near the resonance (about the phase slope in rad/Hz "
                                 "over 2 pi)", 0.0, 100.0, low_open=True)
    f_min: float = param(1.0, "Hz", "lowest drive frequency", 0.0, 1e5, low_open=True)
    f_max: float = param(1e4, "Hz", "highest drive frequency (a known fold: never passed)",
                         0.0, 1e5, low_open=True)
    ac_limit: float = param(1e6, "V", "largest AC amplitude allowed (also at most the DC "
                            "voltage and within the voltage limits)", 0.0, 1e6)
    v_max: float = param(DEFAULT_V_MAX, "V", "highest voltage of a drive", 0.0, 1e6,
                         low_open=True)
    lock_phase: float = param(math.radians(3.0), "rad", "largest phase error of a locked update",
                              0.0, math.pi, low_open=True)
    lock_amplitude: float = param(0.01, "-", "largest relative amplitude error of a locked "
                                  "update", 0.0, 1.0, low_open=True)
    lock_updates: float = param(5.0, "-", "updates in a row within both tolerances before "
                                "locked (whole)", 1.0, 1e6)
    drop_fraction: float = param(0.6, "-", "a drop: the amplitude below this fraction of the "
                                 "set-point after reaching it, with the phase past the "
                                 "resonance", 0.0, 1.0, low_open=True, high_open=True)
    drop_phase: float = param(math.radians(30.0), "rad", "a drop: the phase this far past the "
                              "target", 0.0, math.pi, low_open=True)
    fold_margin: float = param(0.05, "Hz", "after a drop, f_max is the frequency where the "
                               "fall began less this", 0.0, 100.0)
    fold_creep: float = param(0.25, "Hz/s", "rate at which a frequency limit found at a drop "
                              "rises while the phase loop presses against it", 0.0, 100.0)
    recovery_step: float = param(2.0, "Hz", "after a drop, the frequency goes down by this",
                                 0.0, 100.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("periods", "lock_updates"):
            value = getattr(self, name)
            if value != int(value):
                raise ConfigError(f"{self.section}.{name} = {value!r}: expected a whole number")
        if self.phase_target is not None and not (isinstance(self.phase_target, (int, float))
                                                  and abs(self.phase_target) <= math.pi):
            raise ConfigError(f"{self.section}.phase_target = {self.phase_target!r}: expected a "
                              "number in [-pi, pi] rad or none")
        if self.f_max <= self.f_min:
            raise ConfigError(f"{self.section}.f_max = {self.f_max!r} Hz: must be above f_min = "
                              f"{self.f_min!r} Hz")


@dataclasses.dataclass(frozen=True)
class Drive:
    """The membranes the tracker drives: ``sides`` (0 = I, 1 = II, the
    first is the phase reference), the DC voltage of each (V) and the start
    frequency (Hz) and AC amplitude (V)."""
    sides: tuple[int, ...]
    dc: tuple[float, ...]
    frequency: float
    ac: float

    @staticmethod
    def from_scene(scene: Scene) -> Drive:
        """The scene's driven membranes (those driven at a frequency) with
        their DC voltage; the frequency and AC amplitude of the first."""
        signals = [_as_cosine(s) for s in scene.drive]
        sides = tuple(k for k in driven_sides(scene.drive) if signals[k] is not None)
        if not sides:
            raise ConfigError(f"scene {scene.name}: no membrane is driven by a cosine at a "
                              "frequency (drive.I or drive.II kind cosine, fixed_power or "
                              "waveform with freq > 0): nothing to track")
        first = signals[sides[0]]
        return Drive(sides=sides, dc=tuple(signals[k].dc for k in sides),
                     frequency=first.freq, ac=first.ac)


def _as_cosine(signal: Signal) -> Cosine | None:
    if isinstance(signal, FixedPower):
        return signal.as_cosine()
    if isinstance(signal, Cosine):
        return signal
    if isinstance(signal, Waveform) and signal.sweep_rate == 0:
        return Cosine(dc=signal.dc, ac=signal.amplitude, freq=signal.freq, phase=signal.phase)
    return None


def voltage_limits(scene: Scene) -> tuple[float, float]:
    """``(v_min, v_max)`` of a drive, V: the amplifier's rails when the scene
    has one, else ``0`` to :data:`DEFAULT_V_MAX`; never below 0 (the tracker
    keeps every voltage >= 0)."""
    for effect in scene.effects:
        if effect.name == "amplifier":
            return max(effect.params.v_min, 0.0), effect.params.v_max
    return 0.0, DEFAULT_V_MAX


@dataclasses.dataclass(frozen=True)
class TrackerState:
    """What the tracker found at one update (SI units, phases in rad)."""
    time: float          # s, the end of the update's window
    frequency: float     # Hz, the drive frequency of the window
    phase: float         # rad, phase of the response's first harmonic behind the drive
    phase_error: float   # rad, phase minus target, within +-pi
    amplitude: float     # m, half peak-to-peak of the window's fitted response
    setpoint: float      # m
    ac: float            # V, the AC amplitude of the window
    locked: bool
    why_not: str         # "" when locked
    next_frequency: float = math.nan   # Hz, the frequency from this update on
    next_ac: float = math.nan          # V
    f_max: float = math.nan            # Hz, the highest frequency the tracker goes to now

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["phase_deg"] = math.degrees(self.phase)
        out["phase_error_deg"] = math.degrees(self.phase_error)
        return out


#: drive phases (rad) over one period at which the fitted response's range is taken
FIT_GRID = np.linspace(0.0, TWO_PI, 256, endpoint=False)


def _harmonic_basis(phase: np.ndarray) -> np.ndarray:
    return np.column_stack([np.ones_like(phase), np.cos(phase), np.sin(phase),
                            np.cos(2.0 * phase), np.sin(2.0 * phase)])


def harmonic_fit(phase: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of ``x ~ a0 + a1 cos(phase) + b1 sin(phase)
    + a2 cos(2 phase) + b2 sin(2 phase)`` (``phase``: the drive phase, rad)."""
    coef, *_ = np.linalg.lstsq(_harmonic_basis(phase), x, rcond=None)
    return coef


def demodulate(phase: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """``(amplitude, phase)`` of the first harmonic of ``x`` against the
    drive phase ``phase`` (rad): ``x ~ a0 + A cos(phase + phi) + second
    harmonic`` fitted by least squares; ``phi`` is within +-pi (negative:
    behind the drive)."""
    coef = harmonic_fit(phase, x)
    return math.hypot(coef[1], coef[2]), math.atan2(-coef[2], coef[1])


def fitted_half_range(coef: np.ndarray) -> float:
    """Half the peak-to-peak of the fitted response over a drive period
    (:func:`harmonic_fit`): the amplitude between the samples (at 1 kHz, 16
    samples a period of 62 Hz, the samples' own peak-to-peak misses the
    peaks by up to 2 %)."""
    return 0.5 * float(np.ptp(_harmonic_basis(FIT_GRID) @ coef))


def default_phase_target(mode: str, measure: int, reference: int) -> float:
    """The phase behind the reference drive at a primary resonance of
    ``mode`` read on magnet ``measure`` (0 = I, 1 = II), rad: -pi/2 where the
    reference membrane's voltage pushes the measured magnet the way the
    mode moves it (a voltage on membrane I pushes magnet I up, on membrane
    II magnet II down), +pi/2 where it pushes it the other way."""
    push = 1.0 if reference == 0 else -1.0          # the reference magnet's way
    shape = (1.0, 1.0 if mode == "in_phase" else -1.0)   # the mode's displacement of I and II
    same_way = push * shape[reference] * shape[measure] > 0
    return -0.5 * math.pi if same_way else 0.5 * math.pi


class ResonanceTracker:
    """A phase-locked loop on a resonance with an amplitude loop (see the module docstring).

    Use: :meth:`start` gives the first commands; then after each window
    (until :attr:`next_update`) :meth:`update` with the readings of the
    window gives the state and the commands from then on.
    """

    def __init__(self, params: TrackerParams, drive: Drive,
                 v_limits: tuple[float, float] = (0.0, DEFAULT_V_MAX)) -> None:
        self.params = params
        self.drive = drive
        self.measure = SIDES.index(params.measure)
        self.reference = drive.sides[0]
        self.phase_target = (params.phase_target if params.phase_target is not None
                             else default_phase_target(params.mode, self.measure, self.reference))
        v_min, v_max = v_limits[0], min(v_limits[1], params.v_max)
        for side, dc in zip(drive.sides, drive.dc, strict=True):
            if not v_min <= dc <= v_max:
                raise ConfigError(f"drive.{SIDES[side]}.dc = {dc:g} V: outside the voltage "
                                  f"limits [{v_min:g}, {v_max:g}] V")
        #: the largest AC amplitude: within the limits, the voltage >= v_min
        self.ac_max = min([params.ac_limit] + [min(dc - v_min, v_max - dc) for dc in drive.dc])
        if self.ac_max <= 0:
            raise ConfigError(f"controller.ac_limit: no AC amplitude is possible at DC "
                              f"{', '.join(f'{dc:g}' for dc in drive.dc)} V within "
                              f"[{v_min:g}, {v_max:g}] V")
        if not params.f_min <= drive.frequency <= params.f_max:
            raise ConfigError(f"drive frequency {drive.frequency:g} Hz: outside the tracker's "
                              f"range [{params.f_min:g}, {params.f_max:g}] Hz")
        self.frequency = drive.frequency
        self.integral_frequency = drive.frequency   # the PI law's integral part, Hz
        self.ac = min(max(drive.ac, MIN_AC_FRACTION * self.ac_max), self.ac_max)
        self.lagged_ac = self.ac    # the AC amplitude through the resonance's lag, V
        self.f_max = params.f_max
        self.window_start = math.nan
        self.window_phase = 0.0     # the reference drive's phase at window_start, rad
        self.in_tolerance = 0       # updates in a row within both tolerances
        self.reached = False        # the amplitude reached the set-point once
        self.drops: list[float] = []   # times of drops to the lower branch, s
        self.last_good_frequency = math.nan   # Hz, the last on the upper branch near the target
        self.lock_time: float | None = None       # s, the first update locked
        self.locked_since: float | None = None    # s, the first of the present locked updates

    @property
    def window(self) -> float:
        """Length of the next window, s: whole drive periods."""
        return self.params.periods / self.frequency

    @property
    def next_update(self) -> float:
        """Time of the next update, s."""
        return self.window_start + self.window

    def start(self, t: float, phase: float = 0.0) -> list[tuple[int, WaveformCommand]]:
        """The first commands, from ``t`` (s); ``phase`` (rad) is the phase
        the reference membrane's drive has at ``t`` once they apply (0 where
        it held a voltage, or at time 0 of a scene; else
        :meth:`align` it to the segment the device made)."""
        self.window_start = t
        self.window_phase = phase
        return self.commands(ramp_time=0.0)

    def align(self, phase: float) -> None:
        """The reference drive's phase at the start of the present window is
        ``phase`` (rad): the phase of the segment the device made of the
        first command (it continues what the membrane was doing)."""
        self.window_phase = math.remainder(phase, TWO_PI)

    def commands(self, ramp_time: float) -> list[tuple[int, WaveformCommand]]:
        """The commands of every driven membrane for the present frequency
        and AC amplitude, the amplitude ramped over ``ramp_time`` (s)."""
        offset = MODES[self.params.mode]
        out = []
        for k, (side, dc) in enumerate(zip(self.drive.sides, self.drive.dc, strict=True)):
            out.append((side, WaveformCommand(dc=dc, amplitude=self.ac, frequency=self.frequency,
                                              phase=offset if k else 0.0, ramp_time=ramp_time)))
        return out

    def reference_phase(self, t: np.ndarray) -> np.ndarray:
        """The reference drive's phase at times ``t`` of the present window, rad."""
        return self.window_phase + TWO_PI * self.frequency * (np.asarray(t) - self.window_start)

    def update(self, t: np.ndarray, x: np.ndarray, valid: np.ndarray | None = None,
               apply_at: float | None = None
               ) -> tuple[TrackerState, list[tuple[int, WaveformCommand]]]:
        """The window's readings: times ``t`` (s), displacement ``x`` of the
        measured magnet (m), ``valid`` (default all); the state and the
        commands from :attr:`next_update` on, or from ``apply_at`` (s, later:
        a live loop's commands reach the device after the window ends; the
        drive runs on at the window's frequency until then, and the next
        window starts there)."""
        p = self.params
        end = self.next_update
        apply_at = end if apply_at is None else max(apply_at, end)
        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float)
        good = np.isfinite(x) & (np.ones_like(x, dtype=bool) if valid is None else valid)
        frequency, ac = self.frequency, self.ac
        if good.sum() < 8:
            self.in_tolerance = 0
            self.locked_since = None
            state = self._state(end, math.nan, math.nan, False, "no valid readings in the window")
            self._advance_window(apply_at)
            return state, self.commands(ramp_time=self.window)
        coef = harmonic_fit(self.reference_phase(t[good]), x[good])
        phase = math.atan2(-coef[2], coef[1])
        amplitude = fitted_half_range(coef)
        error = math.remainder(phase - self.phase_target, TWO_PI)
        self._advance_window(apply_at)
        why_not = ""
        if amplitude >= (1.0 - p.lock_amplitude) * p.setpoint:
            self.reached = True
        if (self.reached and abs(error) <= p.drop_phase
                and amplitude >= p.drop_fraction * p.setpoint):
            self.last_good_frequency = frequency
        dropped = (self.reached and amplitude < p.drop_fraction * p.setpoint
                   and error < -p.drop_phase)
        if dropped:
            # the fall began after the last update on the upper branch near the resonance
            # (the frequency of the drop's detection, lower: the phase loop has turned back)
            fold = min(self.last_good_frequency, frequency) if math.isfinite(
                self.last_good_frequency) else frequency
            self.drops.append(end)
            self.f_max = max(min(self.f_max, fold - p.fold_margin), p.f_min)
            self.frequency = max(min(frequency - p.recovery_step, self.f_max), p.f_min)
            self.integral_frequency = self.frequency
            self.reached = False
            self.last_good_frequency = math.nan
            why_not = (f"dropped to the lower branch from {fold:.3f} Hz: now at most "
                       f"{self.f_max:.3f} Hz, climbing back from {self.frequency:.3f} Hz")
        else:
            why_not = self._phase_loop(error)
        why_ac = self._amplitude_loop(amplitude)
        within = abs(error) <= p.lock_phase and abs(amplitude / p.setpoint - 1.0) <= p.lock_amplitude
        self.in_tolerance = self.in_tolerance + 1 if within and not why_not else 0
        if not why_not:
            if abs(error) > p.lock_phase:
                why_not = (f"phase error {math.degrees(error):+.1f} deg (tolerance "
                           f"{math.degrees(p.lock_phase):.1f})")
            elif abs(amplitude / p.setpoint - 1.0) > p.lock_amplitude:
                why_not = why_ac or (f"amplitude {100 * (amplitude / p.setpoint - 1):+.1f} % from "
                                     f"the set-point (tolerance {100 * p.lock_amplitude:.1f} %)")
            elif self.in_tolerance < p.lock_updates:
                why_not = (f"settling: {self.in_tolerance} of {int(p.lock_updates)} updates within "
                           "tolerance")
        locked = not why_not
        if locked and self.lock_time is None:
            self.lock_time = end
        if not locked:
            self.locked_since = None
        elif self.locked_since is None:
            self.locked_since = end
        state = TrackerState(time=end, frequency=frequency, phase=phase, phase_error=error,
                             amplitude=amplitude, setpoint=p.setpoint, ac=ac, locked=locked,
                             why_not=why_not, next_frequency=self.frequency, next_ac=self.ac,
                             f_max=self.f_max)
        return state, self.commands(ramp_time=self.window)

    def _advance_window(self, start: float) -> None:
        """The next window starts at ``start`` (s), the drive's phase carried there."""
        self.window_phase = math.remainder(float(self.reference_phase(start)), TWO_PI)
        self.window_start = start

    def _phase_loop(self, error: float) -> str:
        """Move the frequency by the PI law; why it is not locked when it is held at a limit."""
        p = self.params
        dt = self.window
        self.integral_frequency += p.phase_ki * error * dt
        self.integral_frequency = min(max(self.integral_frequency, p.f_min), self.f_max)
        wanted = self.integral_frequency + p.phase_kp * error
        step = min(max(wanted - self.frequency, -p.max_frequency_step), p.max_frequency_step)
        new = self.frequency + step
        why = ""
        if new >= self.f_max and error > p.lock_phase:
            why = f"held at the highest frequency {self.f_max:.3f} Hz (the fold or f_max)"
            if self.f_max < p.f_max and self.reached:
                # a fold found in a transient may lie below the steady one: creep up to it
                self.f_max = min(self.f_max + p.fold_creep * dt, p.f_max)
        elif new <= p.f_min and error < -p.lock_phase:
            why = f"held at the lowest frequency {p.f_min:.3f} Hz"
        self.frequency = min(max(new, p.f_min), self.f_max)
        return why

    def _amplitude_loop(self, amplitude: float) -> str:
        """Move the AC amplitude towards the one that gives the set-point
        (see :attr:`TrackerParams.response_time`); why the set-point is not
        held when the AC amplitude is at its limit."""
        p = self.params
        # the AC amplitude the window's amplitude answers: the commanded one
        # through the resonance's lag
        lagged = self.lagged_ac
        self.lagged_ac += (self.ac - lagged) * -math.expm1(-self.window / p.response_time)
        low, high = MIN_AC_FRACTION * self.ac_max, self.ac_max
        if amplitude > 0 and lagged > 0:
            # the envelope's model: d amplitude / dt = (gain * lagged ac - amplitude) / response_time;
            # the AC amplitude that closes the gap to the set-point in settle_time
            gain = amplitude / lagged
            aim = amplitude + (p.setpoint - amplitude) * p.response_time / p.settle_time
            wanted = max(aim / gain, low)
            ratio = wanted / self.ac
        else:
            ratio = 1.0 + MAX_AC_CHANGE
        ratio = min(max(ratio, 1.0 / (1.0 + MAX_AC_CHANGE)), 1.0 + MAX_AC_CHANGE)
        self.ac = min(max(self.ac * ratio ** p.amplitude_gain, low), high)
        if self.ac >= self.ac_max * (1 - 1e-12) and amplitude < (1.0 - p.lock_amplitude) * p.setpoint:
            return (f"AC amplitude at its limit {self.ac_max:g} V with the amplitude "
                    f"{100 * (amplitude / p.setpoint - 1):+.1f} % from the set-point "
                    "(out of reach here)")
        return ""

    def _state(self, end: float, phase: float, amplitude: float, locked: bool,
               why_not: str) -> TrackerState:
        return TrackerState(time=end, frequency=self.frequency, phase=phase,
                            phase_error=math.nan, amplitude=amplitude,
                            setpoint=self.params.setpoint, ac=self.ac, locked=locked,
                            why_not=why_not, next_frequency=self.frequency, next_ac=self.ac,
                            f_max=self.f_max)


class StreamTracker:
    """A :class:`ResonanceTracker` fed one reading at a time, as a live loop
    (a ROS node) gets them: the readings of each window are gathered until
    one at or after its end arrives; then the tracker updates and its
    commands are to start ``command_lead`` s after that reading, on the
    ``grid`` (s: the device's sample grid), so that they reach the device
    before it gets there. Readings before the drive's start are not used."""

    def __init__(self, tracker: ResonanceTracker, command_lead: float = 5e-3,
                 grid: float = 1e-3) -> None:
        if not command_lead >= 0 or not grid > 0:
            raise ConfigError(f"command_lead = {command_lead!r} s, grid = {grid!r} s: need "
                              "command_lead >= 0 and grid > 0")
        self.tracker = tracker
        self.command_lead = command_lead
        self.grid = grid
        self.started = False
        self.times: list[float] = []
        self.values: list[float] = []

    def start_time(self, now: float) -> float:
        """The first grid time ``command_lead`` or more after ``now`` (s)."""
        return math.ceil(round((now + self.command_lead) / self.grid, 9)) * self.grid

    def start(self, now: float) -> tuple[float, list[tuple[int, WaveformCommand]]]:
        """The drive's start (s) after the reading at ``now`` and its commands."""
        at = self.start_time(now)
        self.started = True
        return at, self.tracker.start(at)

    def applied(self, start: float, frequency: float, phase: float) -> bool:
        """The device applied the reference membrane's present command from
        ``start`` (s) at ``frequency`` (Hz) with the drive's phase ``phase``
        (rad) there: the segment it made, as its applied state reports it. A
        command that reached the device after its start (late: the device
        starts it at once) began later than the tracker assumed, and the
        drive ran on at the previous frequency until then: the tracker takes
        the phase of the drive from the segment (the window keeps its times,
        so a late command does not slow the loop down; its first readings,
        before the segment, were taken at the previous frequency, a small
        difference near the resonance). Without this, every late command
        would shift the tracker's phase reference by 2 pi (frequency change)
        (delay), and the loop would lock off the resonance. Returns whether
        the phase moved (a segment of an earlier command, or of another
        frequency, is not the present one and is ignored)."""
        tracker = self.tracker
        if (not self.started or frequency != tracker.frequency
                or start < tracker.window_start - TIME_TOLERANCE):
            return False
        if start <= tracker.window_start + TIME_TOLERANCE:
            tracker.align(phase)
            return False
        tracker.align(phase - TWO_PI * frequency * (start - tracker.window_start))
        return True

    def reading(self, t: float, x: float
                ) -> tuple[TrackerState, float, list[tuple[int, WaveformCommand]]] | None:
        """One reading (time s, displacement m; NaN: invalid); at the end of a
        window the state, the start of the commands (s) and the commands."""
        # times from clock stamps and from a sample grid differ in the last bits:
        # a reading within TIME_TOLERANCE of a window's edge is on it
        if not self.started or t <= self.tracker.window_start + TIME_TOLERANCE:
            return None
        if t < self.tracker.next_update - TIME_TOLERANCE:
            self.times.append(t)
            self.values.append(x)
            return None
        if t <= self.tracker.next_update + TIME_TOLERANCE:
            self.times.append(t)
            self.values.append(x)
        at = self.start_time(t)
        state, commands = self.tracker.update(np.array(self.times), np.array(self.values),
                                              apply_at=at)
        self.times, self.values = [], []
        return state, at, commands


def tracker_for_scene(scene: Scene, params: TrackerParams) -> ResonanceTracker:
    """A tracker driving the scene's driven membranes from their DC
    voltage, frequency and AC amplitude, within the scene's voltage limits."""
    return ResonanceTracker(params, Drive.from_scene(scene), voltage_limits(scene))


def run_tracker(sim: Simulator, tracker: ResonanceTracker, duration: float,
                on_update: Callable[[TrackerState], None] | None = None,
                keep_samples: bool = False, keep_states: bool = True
                ) -> tuple[list[TrackerState], list]:
    """Run ``tracker`` against ``sim`` for ``duration`` s of simulated time:
    the simulator steps to the end of each window exactly, the tracker
    reads the window's samples and its commands take effect from there
    (each continuing the running phase). Returns the states of every
    update (without ``keep_states``: only the last; ``on_update`` sees
    each) and, with ``keep_samples``, the samples of every window."""
    end = sim.t + duration
    for side, command in tracker.start(sim.t):
        _, segment = sim.set_waveform(side, command)
        if side == tracker.reference:
            tracker.align(segment.phase)
    column = f"d_{SIDES[tracker.measure]}"
    states: list[TrackerState] = []
    kept = []
    while tracker.next_update <= end + 1e-12:
        samples = sim.advance(tracker.next_update, exact=True)
        if keep_samples:
            kept.append(samples)
        state, commands = tracker.update(samples.t, samples.column(column), samples.valid)
        if keep_states or not states:
            states.append(state)
        else:
            states[-1] = state
        if on_update is not None:
            on_update(state)
        for side, command in commands:
            sim.set_waveform(side, command)
    if sim.t < end:
        rest = sim.advance(end, exact=True)
        if keep_samples:
            kept.append(rest)
    return states, kept


def reachable_amplitude(scene: Scene, tracker: ResonanceTracker, f_from: float, f_to: float,
                        rate: float = 1.0) -> float:
    """The largest amplitude (m) of the measured magnet in a forward sweep
    from ``f_from`` to ``f_to`` (Hz) at ``rate`` (Hz/s) with the tracker's
    drive at its largest AC amplitude: about the most the drive limits can
    reach there (a slow forward sweep rides a peak that bends to higher
    frequencies up to its fold; it lags a steady state by a few per cent)."""
    from ..analysis import sweep_envelope
    from . import experiments

    signals = list(scene.drive)
    for k, (side, dc) in enumerate(zip(tracker.drive.sides, tracker.drive.dc, strict=True)):
        signals[side] = Cosine(dc=dc, ac=tracker.ac_max, freq=f_from,
                               phase=MODES[tracker.params.mode] if k else 0.0)
    swept = experiments.sweep(dataclasses.replace(scene, drive=tuple(signals)), f_from, f_to, rate)
    samples = swept.samples
    _, _, amplitude = sweep_envelope(samples.t, samples.column(f"d_{SIDES[tracker.measure]}"),
                                     swept.drive_hz, SWEEP_WINDOW)
    return float(np.nanmax(amplitude)) if len(amplitude) else 0.0
