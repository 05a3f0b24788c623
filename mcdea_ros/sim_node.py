"""``mcdea_sim_node``: the simulated MCDEA on a ROS 2 network.

Voltage commands in (``membrane_I/voltage``, ``membrane_II/voltage``,
``std_msgs/Float64``, V), laser readings out (``laser_I/range``,
``laser_II/range``, ``sensor_msgs/Range``, one per sample, stamped with the
sample's simulation time), the voltage each membrane holds
(``membrane_I/applied_voltage``, ``membrane_II/applied_voltage``, when it
changes), ``/diagnostics`` at about 1 Hz and, in free-run mode, ``/clock``.
All topic names except ``/diagnostics`` and ``/clock`` are relative, so a
namespace puts several devices side by side. Services ``~/reset``,
``~/pause`` and ``~/step``; the parameters in ``LIVE_PARAMETERS`` change
while it runs (the names and types: :mod:`mcdea_sim.interface`).

The node only wires ROS to the core: the device, the integration, the drive
signals and the sensor model are :mod:`mcdea_sim`. Each tick it works out
the simulation time the clock asks for, advances the
:class:`~mcdea_sim.simulator.Simulator` to it (``exact=False``, so the steps
do not depend on how the run is split into ticks) and publishes the samples
produced. A command is applied at the current simulation time with
``set_command(..., at_time=...)`` (an exact cut), so a command stream at the
same times replays bit-identically.

Clock modes (parameter ``clock_mode``):

``realtime`` (default)
    simulation time locked to the wall clock (monotonic). After a stall the
    node catches up in bounded chunks within a per-tick budget and counts the
    late ticks; if it falls behind by more than ``max_lag`` it skips ahead
    (counted as a slip, reported in the diagnostics) rather than drifting.
``sim_time``
    follows an external ``/clock`` (``use_sim_time`` is set; setting
    ``use_sim_time:=true`` also selects this mode). The simulation starts at
    the first ``/clock`` message.
``free_run``
    own simulated time, as fast as possible (``real_time_factor: 0``) or at
    ``real_time_factor`` times the wall clock; publishes ``/clock``.
    ``use_sim_time:=true`` contradicts it and is refused at start-up.

Stamps are ``origin + t`` where ``t`` is the sample's simulation time and
``origin`` is the ROS time when simulation started (wall clock in realtime,
the first ``/clock`` in sim_time, 0 in free_run); ``/diagnostics`` is stamped
on the same timeline. A pause (``~/pause``, or a managed node made
inactive) stops simulation time; when it goes on, the origin moves by the
time it stood (realtime, sim_time), so the stamps are on the clock again.

The device logic is :class:`DeviceNode`, on a plain node here
(:class:`SimNode`) and on a lifecycle node in :mod:`mcdea_ros.lifecycle_node`.
The module is longer than most (about 1200 lines) because :class:`DeviceNode`
is one device's whole ROS wiring (its parameters and their live changes,
configure in four parts: parameters, commands, clock and sinks; the loop,
services and diagnostics), all sharing one simulator under one lock.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecyclePublisher
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from mcdea_sim import interface, pacing, scenes, waveforms
from mcdea_sim.integrators import METHODS
from mcdea_sim.params import ConfigError
from mcdea_sim.signals import Constant, Waveform
from mcdea_sim.simulator import Samples, Simulator

from . import conversions as conv
from . import diagnostics as diag
from . import ros_interface as ri
from .applied_publisher import AppliedPublisher
from .command_limits import CLAMPED, REJECTED_NONFINITE, CommandLimits
from .node_main import run_node
from .parameters import declare
from .parameters import items as parameter_items

CLOCK_MODES = ("realtime", "sim_time", "free_run")
SIDES = interface.SIDES
#: what rclpy raises when the middleware refuses a write (as rclpy's own modules name it)
RCLError = rclpy_implementation.RCLError

#: in realtime and sim_time an adaptive step is capped at this many publish
#: periods (readings wait for the step that passes them)
MAX_STEP_PERIODS = 0.25
#: GIL switch interval of the node process, s (see DeviceNode._start_loop)
GIL_SWITCH_INTERVAL = 0.0002
#: throttle of repeated warnings, s
WARN_THROTTLE = 2.0
#: the shortest status line period, s (0 turns the line off): a line for a
#: person to read; 1e-6 s gave 870 lines a second
MIN_STATUS_PERIOD = 0.5
#: a slip keeps the diagnostics at WARN for this long (wall s), then the level
#: clears if no other slip came (the counters keep the totals)
SLIP_WARN_HOLD = 2.0
#: a step (``~/step``) advances in chunks of this much simulated time, s
STEP_CHUNK = 0.05
#: the parameters that change while the node runs (checked as at start-up);
#: every other parameter is read-only
LIVE_PARAMETERS = ("set", "noise_std", "resolution", "v_min", "v_max", "reject_margin",
                   "safe_voltage", "command_timeout", "diagnostics_period", "status_period",
                   "max_lag", "catchup_budget", "step_ticks")
#: live parameters that change the scene (rebuilt from the scene file as read at start)
SCENE_PARAMETERS = ("set", "noise_std", "resolution")

SampleSink = Callable[[Samples], None]
CommandSink = Callable[[int, float, float, "float | None", bool], None]
StateSink = Callable[[int, tuple], None]
#: the waveform counters of the diagnostics
WAVEFORM_COUNTS = ("waveforms_received", "waveforms_applied", "waveforms_refreshed",
                   "waveforms_refused", "waveforms_late", "waveforms_superseded")


class DeviceNode:
    """The device (see the module docstring), mixed into a ``Node`` or a
    ``LifecycleNode``. Its life in four steps, which the plain node runs
    as one start-up and the managed node as lifecycle transitions:

    :meth:`declare_device_parameters`
        declare every parameter (with ranges and descriptions), settle
        ``use_sim_time``, install the on-set-parameters callback;
    :meth:`configure_device`
        check the parameters, compile, create the publishers, subscriptions,
        services, timers, recorder, live view and the loop thread (which
        does not advance yet);
    :meth:`activate_device` / :meth:`deactivate_device`
        simulation time runs / stands still (nothing is lost: state, held
        voltages, counters, recording);
    :meth:`release_device`
        stop the loop, close the recording and the live view, destroy what
        configure created.
    """

    #: readings, applied voltages and /clock go through lifecycle publishers
    MANAGED_PUBLISHERS = False

    def _init_device(self) -> None:
        """What release_device closes, set first: a failure (or Ctrl-C)
        anywhere in the start-up closes what was opened so far and nothing else."""
        self._stop = threading.Event()
        self._loop_thread: threading.Thread | None = None
        self.recorder = None
        self.rerun_sink = None
        self.lock = threading.RLock()
        self.configured = False
        self.active = False
        self.paused = False
        self.diag_timer = None
        self.status_timer = None
        self._endpoints: list[tuple[Callable, object]] = []   # (destroy function, entity)
        self._parameter_names: tuple[str, ...] = ()

    # ---- parameters -------------------------------------------------------------
    def declare_device_parameters(self) -> None:
        """Declare the parameters; ``clock_mode:=sim_time`` sets
        ``use_sim_time``, which is read-only from here on (the clock mode is
        chosen at start-up); changes of the live parameters are checked by
        :meth:`_on_set_parameters` from now on."""
        p = self._declare_parameters()
        self._parameter_names = tuple(p)
        if p["clock_mode"] == "sim_time" and not self.get_parameter("use_sim_time").value:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        # rclpy's time source switches the node's clock inside its own
        # on-set callback, before ours could refuse: read-only it is refused first
        self.set_descriptor("use_sim_time", ParameterDescriptor(
            type=Parameter.Type.BOOL.value,
            description="the node's ROS time follows /clock; true selects clock_mode sim_time, "
                        "contradicts free_run (set at start-up)", read_only=True))
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def current_parameters(self) -> dict:
        """The device parameters' values now."""
        return {name: self.get_parameter(name).value for name in self._parameter_names}

    def _declare_parameters(self) -> dict:
        d = functools.partial(declare, self)
        live = functools.partial(declare, self, live=True)
        methods = ("",) + tuple(METHODS)
        return {
            "scene": d("scene", "paper_case_a", "shipped scene name or path to a scene YAML file"),
            "set": live("set", [""], "scene fields to override, one KEY=VALUE an item (as "
                        "mcdea-sim --set; e.g. [device.gap=1.3e-3, effects.viscosity.eta=400]; "
                        "alias: one string joined by ';'); a new value costs no compile; live: "
                        "values of the same effects and integrator"),
            "use_scene_drive": d("use_scene_drive", False,
                              "keep the scene's drive signals until the first command on a membrane "
                              "(default: both membranes held at 0 V until commanded)"),
            "sensor_rate": d("sensor_rate", 1000.0, "rate of the published laser readings, Hz",
                          1.0, 100000.0),
            "internal_rate": d("internal_rate", 0.0,
                            "internal sample rate seen by sample sinks (recording), Hz; a whole "
                            "multiple of sensor_rate; 0: sensor_rate", 0.0, 1.0e6),
            "integrator": d("integrator", "", "integration method (empty: the scene's)", choices=methods),
            "step": d("step", 0.0, "fixed integration step, s (0: the scene's)", 0.0, 0.01),
            "max_step": d("max_step", 0.0,
                          "largest adaptive step, s (0: the scene's, capped at a quarter of the "
                          "sensor period in realtime and sim_time so readings are not delayed)",
                          0.0, 1.0),
            "clock_mode": d("clock_mode", "realtime", "realtime | sim_time | free_run",
                         choices=CLOCK_MODES),
            "real_time_factor": d("real_time_factor", 0.0,
                               "free_run only: simulated seconds per wall second (0: as fast as "
                               "possible)", 0.0, 10000.0),
            "command_timeout": live("command_timeout", 1.0,
                                    "no command on a membrane for this long (s of simulation "
                                    "time): its voltage goes to safe_voltage, warned once, "
                                    "counted; 0: never", 0.0, 3600.0),
            "command_reliability": d("command_reliability", "reliable",
                                     "QoS reliability of the command subscriptions: reliable (a "
                                     "lost sample is repaired, after a flood as late as the "
                                     "publisher's next heartbeat) or best_effort (never waits, "
                                     "a lost sample stays lost)",
                                     choices=interface.COMMAND_RELIABILITIES),
            "command_depth": d("command_depth", 10,
                               "QoS keep-last depth of the command subscriptions", 1, 10000),
            "reading_reliability": d("reading_reliability", "reliable",
                                     "QoS reliability of the laser readings: reliable (REP 2003: "
                                     "reliable and best-effort subscribers both match) or "
                                     "best_effort (only best-effort subscribers match)",
                                     choices=interface.READING_RELIABILITIES),
            "reading_depth": d("reading_depth", 0,
                               "QoS keep-last depth of the laser readings; 0: the middleware's "
                               "system default (REP 2003)", 0, 10000),
            "safe_voltage": live("safe_voltage", 0.0, "voltage applied on a command timeout, V",
                                 -10000.0, 10000.0),
            "v_min": live("v_min", 0.0, "lowest accepted command, V (lower ones are clamped)",
                          -10000.0, 10000.0),
            "v_max": live("v_max", 5000.0, "highest accepted command, V (higher ones are clamped)",
                          -10000.0, 10000.0),
            "reject_margin": live("reject_margin", 1000.0,
                                  "commands further than this outside [v_min, v_max] are refused, V",
                                  0.0, 1.0e6),
            "noise_std": live("noise_std", -1.0,
                              "laser noise standard deviation, m (negative: the scene's sensor value)",
                              -1.0, 1.0),
            "resolution": live("resolution", -1.0,
                               "laser resolution, m (negative: the scene's sensor value)", -1.0, 1.0),
            "seed": d("seed", 0, "seed of the sensor noise", 0, 2**31 - 1),
            "frame_prefix": d("frame_prefix", "", "prefix of the frame ids laser_I and laser_II"),
            "diagnostics_period": live("diagnostics_period", 1.0,
                                       "period of /diagnostics, s (wall)", 0.05, 60.0),
            "status_period": live("status_period", 0.0,
                                  "log a status line this often, s (wall): simulation time, "
                                  f"real-time factor, readings, commands, displacements; 0: off, "
                                  f"else at least {MIN_STATUS_PERIOD:g}", 0.0, 3600.0),
            "catchup_budget": live("catchup_budget", 0.02,
                                   "wall time one tick may spend catching up after a stall, s",
                                   0.0001, 1.0),
            "max_lag": live("max_lag", 0.5,
                            "behind the clock by more than this (s), the node skips ahead (a slip, "
                            "counted) instead of drifting", 0.01, 60.0),
            "free_run_chunk": d("free_run_chunk", 0.05,
                             "free_run as fast as possible: simulated time per advance call, s",
                             0.0001, 1.0),
            "realtime_priority": d("realtime_priority", 0,
                                   "run the simulation loop under SCHED_FIFO at this priority "
                                   "(1-99) with the memory locked, as ros2_control's "
                                   "thread_priority; 0: off. Without the right: one warning, "
                                   "and the loop goes on unprivileged", 0, 99),
            "step_ticks": live("step_ticks", 1,
                               "publish periods one ~/step call advances while paused", 1, 100000),
            "record_path": d("record_path", "",
                             "record every internal sample and command to a ROS 2 bag (NAME.mcap, "
                             "or a new bag directory NAME); empty: no recording"),
            "record_overwrite": d("record_overwrite", False,
                                  "replace an existing recording at record_path (NAME.mcap, or a "
                                  "bag directory holding only a bag); false: refuse it"),
            "rerun_path": d("rerun_path", "", "live Rerun view saved to this .rrd file; empty: off"),
            "rerun_url": d("rerun_url", "",
                           "live Rerun view streamed to a viewer: rerun+http://HOST:PORT/proxy, or "
                           "serve / serve:PORT to host one on 127.0.0.1; empty: off"),
        }

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """A change of live parameters, checked as at start-up: all applied or
        none, refused with the reason (rclpy itself refuses a read-only one
        and a value outside its range, naming it)."""
        changed = {prm.name: prm.value for prm in params if prm.name in self._parameter_names}
        if not changed:
            return SetParametersResult(successful=True)
        staged = {**self.current_parameters(), **changed}
        try:
            check_parameters(staged)
            if not self.configured:   # a managed node before configure: it reads them then
                return SetParametersResult(successful=True)
            scene, model = self._scene_change(staged, changed)
        except ConfigError as exc:
            reason = " ".join(str(exc).split())
            self.get_logger().warning(f"parameter change refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        with self.lock:
            self._apply_live(staged, changed, scene, model)
        self.get_logger().info("parameters changed: " + ", ".join(
            f"{k} = {v!r}" for k, v in changed.items()))
        return SetParametersResult(successful=True)

    def _scene_change(self, staged: dict, changed: dict):
        """``(scene, model)`` a change of ``set``, ``noise_std`` or
        ``resolution`` asks for (``(None, None)``: the scene stays; model
        None: only the sensor changes), checked as at start-up and against
        what the running device can take: the same effects and integrator
        (another compiles kernels), no latched fault, no recording (a
        recording holds the scene it started with)."""
        if not any(name in changed for name in SCENE_PARAMETERS):
            return None, None
        scene = load_scene({**staged, "clock_mode": self.clock_mode}, base=self._file_scene)
        old = self.scene
        if scene.effect_names() != old.effect_names():
            raise ConfigError(
                f"set = {staged['set']!r}: the effects would be {', '.join(scene.effect_names())} "
                f"instead of {', '.join(old.effect_names())}; other effects compile other "
                "kernels: restart the node to change them")
        if scene.integrator != old.integrator:
            raise ConfigError(f"set = {staged['set']!r}: the integrator would be "
                              f"{scene.integrator.label()} instead of {old.integrator.label()}; "
                              "restart the node to change it")
        physics = physics_key(scene) != physics_key(old)
        sensor_recorded = dataclasses.replace(scene.sensor, noise_std=old.sensor.noise_std)
        if self.recorder is not None and (physics or sensor_recorded != old.sensor):
            raise ConfigError(f"{', '.join(changed)}: not while recording (the recording holds "
                              "the scene and sensor it started with; only noise_std changes)")
        if not physics:
            return scene, None
        if any(self.sim.faults()):
            raise ConfigError(f"{', '.join(changed)}: a breakdown fault is latched; call ~/reset "
                              "first")
        model = scene.model()   # the same effects: the compiled code is shared
        scene.equilibrium((0.0, 0.0), model)   # as at start-up: a device with no rest is refused
        return scene, model

    def _apply_live(self, staged: dict, changed: dict, scene, model) -> None:
        """Apply checked live values (under the lock)."""
        if scene is not None:
            self._switch_scene(scene, model)
        self.limits = CommandLimits(staged["v_min"], staged["v_max"], staged["reject_margin"])
        self.safe_voltage = min(max(staged["safe_voltage"], self.limits.v_min), self.limits.v_max)
        self.command_timeout = staged["command_timeout"]
        self.pacer.max_lag = staged["max_lag"]
        self.pacer.catchup_budget = staged["catchup_budget"]
        self.step_ticks = staged["step_ticks"]
        if "diagnostics_period" in changed:
            self._start_diagnostics_timer(staged["diagnostics_period"])
        if "status_period" in changed:
            self._start_status_timer(staged["status_period"])
        # a waveform that leaves the new limits gives way to the safe voltage
        for side, command in enumerate(self.sim.waveform_commands):
            if self.segments[side] is not None and command is not None and (
                    command.dc - command.amplitude < self.limits.v_min
                    or command.dc + command.amplitude > self.limits.v_max):
                self.get_logger().warning(
                    f"membrane_{SIDES[side]}: its waveform leaves the new limits "
                    f"[{self.limits.v_min:g}, {self.limits.v_max:g}] V; now {self.safe_voltage:g} V")
                self._apply(side, self.safe_voltage, self.safe_voltage, self._command_time())
        # a voltage held outside new limits goes to the nearest one now
        for side, held in enumerate(self.held):
            if held is not None:
                applied = min(max(held, self.limits.v_min), self.limits.v_max)
                if applied != held:
                    self.get_logger().warning(
                        f"membrane_{SIDES[side]}: held {held:g} V is outside the new limits "
                        f"[{self.limits.v_min:g}, {self.limits.v_max:g}] V; now {applied:g} V")
                    self._apply(side, held, applied, self._command_time())

    def _switch_scene(self, scene: scenes.Scene, model) -> None:
        """The running device takes ``scene``'s values: a new simulator of
        the same effects from the current time and state (``model`` None:
        only the sensor changes). Counters and events go on."""
        old = self.sim
        if model is not None:
            signals = [segment if segment is not None else scene.drive[k] if held is None
                       else Constant(value=float(held))
                       for k, (held, segment) in enumerate(zip(self.held, self.segments, strict=True))]
            sim = Simulator(model, scene.integrator, signals, sample_period=old.sample_period,
                            y0=old.y, t0=old.t)
            sim.waveform_commands = list(old.waveform_commands)
            sim.integrator.continue_samples(old.integrator)
            sim.events, sim.event_counts = old.events, old.event_counts
            sim.failed_steps, sim.resets = old.failed_steps, old.resets
            self._steps_before += old.integrator.steps
            self.sim = sim
        self.scene = scene
        if scene.sensor != self.sensor:
            self._set_sensor(scene.sensor)

    def _set_sensor(self, sensor) -> None:
        self.sensor = sensor
        self.range_serializers = [conv.RangeSerializer(sensor, f) for f in self.frame_ids]
        self.serialized = all(rs.self_check() for rs in self.range_serializers)
        if not self.serialized:
            self.get_logger().warning("sensor_msgs/Range layout differs from the CDR packer: "
                                      "publishing Python messages (slower)")

    # ---- configure / activate / deactivate / release ------------------------------
    def configure_device(self) -> None:
        """Check, compile and create everything (see the class docstring);
        raises ConfigError (one line) for a parameter or scene refused."""
        p = self.current_parameters()
        self._configure_parameters(p)
        self._configure_commands(p)
        self._configure_clock(p)
        self._configure_sinks(p)
        self._configure_diagnostics(p)
        self._start_loop()
        self.configured = True

    def _configure_parameters(self, p: dict) -> None:
        """The parameters checked and read into the core: clock mode, rates,
        the scene, the compiled simulator (before any ROS endpoint)."""
        check_parameters(p)
        use_sim_time = self.get_parameter("use_sim_time").value
        self.clock_mode = resolve_clock_mode(p["clock_mode"], use_sim_time)
        self.real_time_factor = p["real_time_factor"] if self.clock_mode == "free_run" else 1.0
        self.publish_rate = p["sensor_rate"]
        internal = p["internal_rate"] or self.publish_rate
        decimation = internal / self.publish_rate
        if internal < self.publish_rate or abs(decimation - round(decimation)) > 1e-9:
            raise ConfigError(f"internal_rate = {internal!r}: must be a whole multiple of "
                              f"sensor_rate = {self.publish_rate!r} Hz (or 0: the sensor rate)")
        self.internal_rate = float(internal)
        self.decimation = round(decimation)
        #: the scene file as read at start: live changes of ``set`` apply to it
        self._file_scene = scenes.load(p["scene"])
        self.scene = load_scene({**p, "clock_mode": self.clock_mode}, base=self._file_scene)
        if p["record_path"]:   # before the compile, not after it
            check_record_path(p["record_path"], p["record_overwrite"])
        spec = self.scene.integrator
        self.step_bound = spec.max_step if spec.is_adaptive else spec.step   # s
        self.sensor = self.scene.sensor
        self.rng = np.random.default_rng(p["seed"])
        self.get_logger().info(
            f"scene {self.scene.name!r} ({', '.join(self.scene.effect_names())}), "
            f"{self.scene.integrator.label()}, clock {self.clock_mode}, readings at "
            f"{self.publish_rate:g} Hz, internal samples at {self.internal_rate:g} Hz; compiling...")
        model = self.scene.model()
        warm = self.scene.simulator(sample_period=1.0 / self.internal_rate, model=model)
        warm.advance(0.002)   # compiles the kernels now, not on the first tick
        self.sim: Simulator = self.scene.simulator(sample_period=1.0 / self.internal_rate, model=model)
        #: integrator steps of simulators a live scene change replaced
        self._steps_before = 0

    def _configure_commands(self, p: dict) -> None:
        """The commands' limits, timeout and held voltages, the counters, the
        command subscriptions and the services."""
        self.limits = CommandLimits(p["v_min"], p["v_max"], p["reject_margin"])
        self.command_timeout = p["command_timeout"]
        self.safe_voltage = min(max(p["safe_voltage"], self.limits.v_min), self.limits.v_max)
        self.step_ticks = p["step_ticks"]
        self.last_command_time = [0.0, 0.0]
        self.held: list[float | None] = [None, None]   # None: the scene's drive or a waveform
        if not p["use_scene_drive"]:
            self.held = [0.0, 0.0]
        #: the waveform segment each membrane runs (None: a held voltage or the scene's drive)
        self.segments: list[Waveform | None] = [None, None]
        #: waveform commands that name a future start
        self.pending = waveforms.Pending()
        #: the highest frequency a waveform may have, Hz (half the internal rate)
        self.max_frequency = 0.5 * self.internal_rate
        self.counts = {"commands_received": 0, "commands_accepted": 0, "commands_clamped": 0,
                       "commands_rejected": 0, "command_timeouts": 0, "samples_published": 0,
                       "loop_errors": 0, "readings_dropped_I": 0,
                       "readings_dropped_II": 0, "reset_requests": 0, "step_requests": 0,
                       **dict.fromkeys(WAVEFORM_COUNTS, 0),
                       **{f"waveforms_refused_{kind}": 0 for kind in waveforms.REFUSALS}}
        #: the kinds of refused waveform already logged (each is logged once)
        self._refusals_logged: set[str] = set()
        self._waiting_for_clock = False
        #: other publishers on our laser topics (another device in this namespace)
        self.other_publishers: dict[str, list[str]] = {}
        #: publishers of another message type on the topics we subscribe
        self.wrong_type_publishers: dict[str, list[str]] = {}
        self._events_seen = 0
        #: simulated time skipped by pauses (realtime, sim_time: a gap in the stamps), s
        self.paused_time = 0.0
        #: the simulation time the last tick (or step) asked for, s
        self._asked = self.sim.t
        # recent slips (see diagnostics): the count seen, when it last grew, the calm count
        self._slips_seen, self._slips_calm, self._last_slip_wall = 0, 0, -math.inf
        self.command_qos = dataclasses.replace(interface.COMMAND_QOS,
                                               reliability=p["command_reliability"],
                                               depth=p["command_depth"])
        self.command_subs = [
            self._keep(ri.subscription(self, topic, lambda msg, side=k: self._on_command(side, msg),
                                       self.command_qos))
            for k, topic in enumerate(interface.COMMANDS)]
        self.waveform_subs = [
            self._keep(ri.subscription(self, topic, lambda msg, side=k: self._on_waveform(side, msg),
                                       self.command_qos))
            for k, topic in enumerate(interface.WAVEFORMS)]
        for svc, callback in ((interface.RESET, self._on_reset), (interface.PAUSE, self._on_pause),
                              (interface.STEP, self._on_step)):
            self._keep(ri.service(self, svc, callback))

    def _configure_clock(self, p: dict) -> None:
        """The lock of simulation time to the clock (:class:`mcdea_sim.pacing.Pacer`)
        and, in free run, the /clock publisher."""
        self.clock_pub = None
        if self.clock_mode == "free_run":
            self.clock_pub = self._keep(ri.publisher(self, interface.CLOCK,
                                                     lifecycle=self.MANAGED_PUBLISHERS))
            self.clock_msg = ClockMsg()
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.free_run_chunk = p["free_run_chunk"]
        self.publish_period = 1.0 / self.publish_rate
        #: the lock of simulation time to the clock: ticks, late ticks, slips,
        #: the stamp origin (ROS time of simulation time 0)
        self.pacer = pacing.Pacer(publish_period=self.publish_period,
                                  sample_rate=self.internal_rate, step_bound=self.step_bound,
                                  max_lag=p["max_lag"], catchup_budget=p["catchup_budget"])
        # free run: /clock starts at 0, so a recording is logged from the wall-clock date
        self.start_date_ns = time.time_ns()

    def _configure_sinks(self, p: dict) -> None:
        """Where the samples and the commands go: the laser readings and
        applied voltages on their topics, the recording, the live view."""
        # Recording and live views attach here. Every sample the simulator
        # produces at the internal rate (before decimation to the publish rate)
        # is passed to each sink as a mcdea_sim.simulator.Samples chunk, in time
        # order: sink(samples) -> None. Called on the executor thread; keep it fast.
        self.sample_sinks: list[SampleSink] = []
        # Every command that arrives, applied or not, and every command-timeout
        # fallback (reported as volts_received = volts_applied = safe_voltage):
        # sink(side, sim_time, volts_received, volts_applied | None, accepted) -> None,
        # side 0 = I, 1 = II, sim_time in s of simulation time (where the
        # command took effect, or would have).
        self.command_sinks: list[CommandSink] = []
        managed = self.MANAGED_PUBLISHERS
        prefix = p["frame_prefix"]
        self.reading_qos = reading_qos(p["reading_reliability"], p["reading_depth"])
        self.range_pubs = [self._keep(ri.publisher(self, topic, self.reading_qos, lifecycle=managed))
                           for topic in interface.READINGS]
        self.frame_ids = [prefix + frame for frame in interface.FRAME_IDS]
        self._set_sensor(self.sensor)
        self.applied_pubs = [self._keep(ri.publisher(self, topic, lifecycle=managed))
                             for topic in interface.APPLIED_VOLTAGES]
        self.applied_msgs = [Float64(), Float64()]
        # each command as applied, with its time, while someone (a twin) listens
        self.command_sinks.append(AppliedPublisher(self, self._keep(ri.publisher(
            self, interface.DEVICE_APPLIED, lifecycle=managed))))
        # Every change a membrane makes (a sample held, a waveform segment, a
        # timeout's safe voltage): sink(side, values) -> None, values of
        # mcdea_sim.waveforms.APPLIED_STATE_FIELDS (values[1]: the sim time
        # it took effect).
        self.state_pubs = [self._keep(ri.publisher(self, topic, lifecycle=managed))
                           for topic in interface.APPLIED_STATES]
        self.state_msgs = [JointState(name=list(waveforms.APPLIED_STATE_FIELDS)) for _ in SIDES]
        for side, msg in enumerate(self.state_msgs):
            msg.header.frame_id = f"membrane_{SIDES[side]}"
        self.state_sinks: list[StateSink] = [self._publish_state]
        # Every waveform command that arrives, refused ones too:
        # sink(side, sim_time, labels, values) -> None (labels as sent).
        self.waveform_sinks: list[Callable] = []
        if p["record_path"]:   # written by a background thread of mcdea_sim.recording, not via DDS
            from mcdea_sim.recording import Recorder
            if p["record_overwrite"]:
                remove_recording(p["record_path"])
            self.recorder = Recorder(
                p["record_path"], self.scene, self.sim, self.sensor, namespace=self.get_namespace(),
                frame_ids=self.frame_ids,
                reading_qos=self.reading_qos, command_qos=self.command_qos,
                source="node", stamp_origin=lambda: self.pacer.origin_ns,
                log_time_origin=self._log_time_origin, on_error=self.get_logger().error,
                # free run owes nothing to the wall clock: wait for the writer, lose nothing
                wait_when_behind=self.clock_mode == "free_run")
            self.sample_sinks.append(self.recorder.on_samples)
            self.command_sinks.append(self.recorder.on_command)
            self.state_sinks.append(self.recorder.on_applied_state)
            self.waveform_sinks.append(self.recorder.on_waveform)
        if p["rerun_path"] or p["rerun_url"]:   # logged by a background thread of mcdea_sim.viz
            from mcdea_sim.viz.live import RerunLiveSink
            self.rerun_sink = RerunLiveSink(p["rerun_path"] or None, url=p["rerun_url"] or None)
            self.sample_sinks.append(self.rerun_sink)
            self.get_logger().info(f"Rerun live view: {p['rerun_path'] or ''} "
                                   f"{self.rerun_sink.viewer_uri or p['rerun_url']}")

    def _configure_diagnostics(self, p: dict) -> None:
        """/diagnostics and the status line, each on its timer."""
        self.diag_pub = self._keep(ri.publisher(self, interface.DIAGNOSTICS))
        self._diag_rate = pacing.RateMeter(self.sim.t)
        self._status_rate = pacing.RateMeter(self.sim.t)
        #: smallest and largest d_I, d_II since the last status line, m
        self._status_span: list[float] | None = None
        self._start_diagnostics_timer(p["diagnostics_period"])
        self._start_status_timer(p["status_period"])

    def _start_loop(self) -> None:
        """The loop thread (it advances only while active)."""
        # The loop runs on its own thread, paced by time.sleep: an rclpy timer
        # at 1 kHz costs several times more CPU in the executor, and its
        # jitter shows as late ticks. Commands (executor thread) and the loop
        # share the simulator under this lock. It advances only while active.
        self.tick_period = pacing.tick_period(self.publish_rate)
        self.realtime_priority = self.get_parameter("realtime_priority").value
        #: the loop's scheduling: SCHED_FIFO N, or off (not asked, or refused)
        self.realtime_status = "off"
        if self.clock_mode == "free_run" and self.real_time_factor == 0:
            self.tick_period = 0.0
        # A thread waiting for the GIL gets it only when the holder's switch
        # interval (default 5 ms) ends: with the executor busy on 1 kHz commands
        # that alone makes ticks late. Shorter intervals bound that wait.
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL))
        self._stop.clear()
        self._scheduled = threading.Event()
        self._loop_thread = threading.Thread(target=self._loop, name="mcdea_sim_loop", daemon=True)
        self._loop_thread.start()
        self._scheduled.wait(5.0)   # the diagnostics say the loop's scheduling from the start

    def activate_device(self) -> None:
        """Simulation time runs (again): the first time from the clock's now,
        after a pause re-locked to it; the applied voltages are published."""
        with self.lock:
            self.active = True
            if not self.paused:
                self._resume()
            for side in (0, 1):
                self._publish_applied(side)

    def deactivate_device(self) -> None:
        """Simulation time stands still; nothing is lost."""
        with self.lock:
            self.active = False

    def release_device(self) -> None:
        """Stop the loop, close the recording and the live view, destroy the
        endpoints and timers configure made (idempotent)."""
        self.stop_loop()
        self.active = self.configured = False
        recorder, self.recorder = self.recorder, None
        if recorder is not None:
            try:
                recorder.close()   # summary, metadata.yaml
                self.get_logger().info(f"recording closed: {recorder.stats()}")
            except ConfigError as exc:   # a write error, already logged at ERROR when it happened
                self.get_logger().warning(f"recording closed after a write error: {exc}")
        sink, self.rerun_sink = self.rerun_sink, None
        if sink is not None:
            sink.close()
            self.get_logger().info(f"Rerun live view closed: {sink.stats()}"
                                   + ("" if sink.worker_lifted else " (its worker could not be lifted "
                                      "out of SCHED_IDLE for the flush: no CAP_SYS_NICE)"))
        for timer in (self.diag_timer, self.status_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self.diag_timer = self.status_timer = None
        endpoints, self._endpoints = self._endpoints, []
        for destroy, entity in reversed(endpoints):
            destroy(entity)

    def _keep(self, entity):
        """An endpoint release_device destroys."""
        if isinstance(entity, LifecyclePublisher):
            destroy = self.destroy_lifecycle_publisher
        elif isinstance(entity, Publisher):
            destroy = self.destroy_publisher
        elif isinstance(entity, Subscription):
            destroy = self.destroy_subscription
        else:
            destroy = self.destroy_service
        self._endpoints.append((destroy, entity))
        return entity

    def _start_diagnostics_timer(self, period: float) -> None:
        if self.diag_timer is not None:
            self.destroy_timer(self.diag_timer)
        self.diag_timer = self.create_timer(period, self._publish_diagnostics, clock=self.steady)

    def _start_status_timer(self, period: float) -> None:
        if self.status_timer is not None:
            self.destroy_timer(self.status_timer)
            self.status_timer = None
        self._status_span = None
        if period > 0:
            self._status_span = [np.inf, -np.inf, np.inf, -np.inf]
            self.status_timer = self.create_timer(period, self._log_status, clock=self.steady)

    # ---- time -------------------------------------------------------------------
    def _start(self, origin_ns: int) -> None:
        """Simulation time 0 is ROS time ``origin_ns``; in realtime the origin
        is moved up to the next whole sample period so stamps fall on the
        grid of ROS time."""
        self.pacer.start(origin_ns, align=self.clock_mode == "realtime")
        self._diag_rate.restart(self.pacer.wall0, self.sim.t)
        # what each membrane holds at the start, on the topic (not a change: not recorded)
        for side, held in enumerate(self.held):
            if held is not None:
                self._publish_state(side, waveforms.applied_state(Constant(value=float(held)),
                                                                  self.sim.t))

    def _log_time_origin(self) -> int | None:
        """Log time of simulation time 0 in a recording: the ROS time of sim
        time 0 (as stamped), in free run the wall-clock date of the start."""
        return self.start_date_ns if self.clock_mode == "free_run" else self.pacer.origin_ns

    def clock_target(self) -> float | None:
        """The simulation time the clock asks for now, s (None before the first /clock)."""
        if self.clock_mode == "sim_time":
            now = self.get_clock().now().nanoseconds
            if self.pacer.origin_ns is None:
                if now <= 0:
                    return None
                self._start(now)
            return (now - self.pacer.origin_ns) * 1e-9
        if self.clock_mode == "free_run" and self.real_time_factor == 0:
            return self.sim.t
        # realtime and free run at a factor: the wall clock less what slips skipped
        return self.pacer.wall_target(self.real_time_factor)

    def halted(self) -> str | None:
        """Why simulation time stands still (``inactive``, ``paused``), or None."""
        if not self.active:
            return "inactive"
        return "paused" if self.paused else None

    def _resume(self) -> None:
        """Simulation time runs again (under the lock): started at the
        clock's now the first time (sim_time: at the first /clock), else
        re-locked, the time it stood skipped (not a slip)."""
        if self.pacer.origin_ns is None:
            if self.clock_mode != "sim_time":
                self._start(0 if self.clock_mode == "free_run" else self.get_clock().now().nanoseconds)
            return
        target = self.clock_target()
        if target is not None:
            factor = {"realtime": 1.0, "free_run": self.real_time_factor}.get(self.clock_mode, 0.0)
            self.paused_time += self.pacer.resume(self.sim.t, target, factor,
                                                  relock=self.clock_mode != "free_run")
        self._asked = self.sim.t
        self._diag_rate.restart(time.monotonic(), self.sim.t)

    def timeline_ns(self) -> int:
        """Now on the node's timeline, ns: ROS time (realtime, sim_time); in
        free run the simulation time on /clock (which starts at 0)."""
        if self.clock_mode == "free_run":
            return (self.pacer.origin_ns or 0) + conv.seconds_to_ns(self.sim.t)
        return self.get_clock().now().nanoseconds

    # ---- the loop ---------------------------------------------------------------
    def _set_scheduling(self) -> None:
        """On the loop thread, first: SCHED_FIFO at ``realtime_priority`` (0:
        nothing), or one warning why not; then :attr:`_scheduled` is set."""
        try:
            if self.realtime_priority:
                why_not = pacing.use_realtime_scheduling(self.realtime_priority)
                # what the system says now (the policy may have taken and the memory lock not)
                fifo = os.sched_getscheduler(0) == os.SCHED_FIFO
                self.realtime_status = (f"SCHED_FIFO {self.realtime_priority}"
                                        + (" (memory not locked)" if why_not else "")
                                        if fifo else "off")
                if why_not:
                    self.get_logger().warning(f"realtime_priority: {why_not}; the loop goes on "
                                              "unprivileged")
                else:
                    self.get_logger().info(f"simulation loop under SCHED_FIFO priority "
                                           f"{self.realtime_priority}, memory locked")
        finally:
            self._scheduled.set()

    def _loop(self) -> None:
        self._set_scheduling()
        period = self.tick_period
        schedule = pacing.TickSchedule(period)
        while not self._stop.is_set():
            schedule.wait()
            idle = False
            with self.lock:
                if self._stop.is_set():
                    break
                if self.halted():
                    idle = True
                else:
                    try:
                        self._tick()
                    except Exception as exc:  # noqa: BLE001 - keep the device alive, report it
                        if not self.context.ok():
                            break   # shutting down (Ctrl-C): the publishers are gone, not an error
                        self.counts["loop_errors"] += 1
                        self.get_logger().error(f"simulation loop: {type(exc).__name__}: {exc}",
                                                throttle_duration_sec=WARN_THROTTLE)
            if idle or (period > 0 and self._waiting_for_clock):
                # paused, inactive or no /clock yet: nothing to do at the tick rate
                time.sleep(pacing.CLOCK_WAIT_POLL)
                schedule.restart()
            elif period == 0:
                time.sleep(pacing.FREE_RUN_YIELD)   # lets commands in between bursts

    def stop_loop(self) -> None:
        """Stop the simulation thread (idempotent)."""
        self._stop.set()
        if (self._loop_thread is not None and self._loop_thread.is_alive()
                and threading.current_thread() is not self._loop_thread):
            self._loop_thread.join(timeout=5.0)

    def _tick(self) -> None:
        if self.clock_mode == "free_run" and self.real_time_factor == 0:
            self._free_run_tick()
            return
        target = self.clock_target()
        if target is None:
            self._waiting_for_clock = True
            return
        self._waiting_for_clock = False
        self._check_timeouts(target)
        # behind by more than max_lag: skip a whole number of internal sample
        # periods and re-lock the stamps (not in free run: /clock is ours);
        # the skipped span is a gap in the stamps, also in a recording's
        tick = self.pacer.tick(self.sim.t, target, relock=self.clock_mode != "free_run")
        if tick.skipped:
            self.get_logger().warning(
                f"{tick.backlog * 1e3:.0f} ms behind the clock: skipping {tick.skipped * 1e3:.0f} ms "
                f"(slip {self.pacer.slips})", throttle_duration_sec=WARN_THROTTLE)
        self._asked = tick.target
        self._apply_pending(tick.target)
        self.pacer.catch_up(self.sim, tick.target, self._emit)
        if self.clock_pub is not None:
            self._publish_clock()

    def _free_run_tick(self) -> None:
        deadline = time.monotonic() + pacing.FREE_RUN_BUDGET
        self.pacer.ticks += 1
        while time.monotonic() < deadline:
            target = self.sim.t + self.free_run_chunk
            self._check_timeouts(target)
            self._apply_pending(target)
            samples = self.sim.advance(target)
            self._asked = target
            # /clock first: a reading is never stamped ahead of the clock published
            self._publish_clock()
            self._emit(samples)

    def _check_timeouts(self, now: float) -> None:
        if self.command_timeout <= 0:
            return
        for side in (0, 1):
            held = self.held[side]
            if (held is None and self.segments[side] is None) or held == self.safe_voltage:
                continue   # the scene's drive, or already safe
            due = self.last_command_time[side] + self.command_timeout
            if now >= due:
                self.counts["command_timeouts"] += 1
                self.get_logger().warning(
                    f"membrane_{SIDES[side]}: no command for {self.command_timeout:g} s; "
                    f"voltage set to {self.safe_voltage:g} V (timeout {self.counts['command_timeouts']})")
                self._apply(side, self.safe_voltage, self.safe_voltage, max(due, self.sim.t))

    # ---- services ---------------------------------------------------------------
    def _on_reset(self, request, response):
        """``~/reset`` (std_srvs/Trigger): back to rest at the current time."""
        with self.lock:
            if self.recorder is not None:
                response.success = False
                response.message = ("refused while recording: a recording cannot hold a reset "
                                    "(its replay would differ); restart the node to start over")
                return response
            sim = self.sim
            sim.clear_faults()
            sim.integrator.restart(sim.t, sim.rest_state())
            for side in (0, 1):
                self._apply(side, 0.0, 0.0, sim.t)
            self.counts["reset_requests"] += 1
            response.success = True
            response.message = (f"at rest at t = {sim.t:.6f} s: d_I = {sim.y[0] * 1e3:+.4f} mm, "
                                f"d_II = {sim.y[1] * 1e3:+.4f} mm, 0 V on both membranes")
        self.get_logger().info(f"~/reset: {response.message}")
        return response

    def _on_pause(self, request, response):
        """``~/pause`` (std_srvs/SetBool): true stops simulation time, false
        lets it go on (re-locked to the clock)."""
        with self.lock:
            if bool(request.data) == self.paused:
                response.success = True
                response.message = f"already {'paused' if self.paused else 'running'} " \
                                   f"at t = {self.sim.t:.6f} s"
                return response
            self.paused = bool(request.data)
            if not self.paused and self.active:
                self._resume()
            response.success = True
            response.message = f"{'paused' if self.paused else 'running'} at t = {self.sim.t:.6f} s"
        self.get_logger().info(f"~/pause: {response.message}")
        return response

    def _on_step(self, request, response):
        """``~/step`` (std_srvs/Trigger): while paused, advance ``step_ticks``
        publish periods and publish their readings; the answer says where the
        simulation ended (``t``, at or just before the target) and the target
        (``asked t``)."""
        with self.lock:
            why = self.halted()
            if why != "paused":
                response.success = False
                response.message = ("the node is inactive: activate it, then pause it"
                                    if why == "inactive" else
                                    "not paused: call ~/pause with data: true first")
                return response
            n = self.step_ticks
            target = max(self._asked, self.sim.t) + n * self.publish_period
            published = self.counts["samples_published"]
            self._check_timeouts(target)
            self._apply_pending(target)
            while self.sim.t < target:
                before = self.sim.t
                self._emit(self.sim.advance(min(target, before + STEP_CHUNK)))
                if self.sim.t <= before:
                    break
            self._asked = target
            if self.clock_pub is not None:
                self._publish_clock()
            self.counts["step_requests"] += 1
            response.success = True
            # where the simulation ended (the last whole integrator step before
            # the target); the next step goes on from the target asked
            response.message = (f"stepped {n} ticks to t = {self.sim.t:.6f} s (asked t = "
                                f"{target:.6f} s): {self.counts['samples_published'] - published} "
                                "readings per laser")
        return response

    # ---- commands ---------------------------------------------------------------
    def _command_time(self) -> float:
        if self.halted():
            return self.sim.t   # time stands still: the command holds from now on
        target = self.clock_target()
        return self.pacer.command_time(self.sim.t, None if self.clock_mode == "free_run" else target)

    def _on_command(self, side: int, msg: Float64) -> None:
        with self.lock:
            self._command(side, msg)

    def _command(self, side: int, msg: Float64) -> None:
        volts = conv.volts_from_command(msg)
        self.counts["commands_received"] += 1
        applied, outcome = self.limits.check(volts)
        at = self._command_time()
        if applied is None:
            self.counts["commands_rejected"] += 1
            why = "not a finite number" if outcome == REJECTED_NONFINITE else (
                f"more than {self.limits.reject_margin:g} V outside "
                f"[{self.limits.v_min:g}, {self.limits.v_max:g}] V")
            self.get_logger().warning(
                f"membrane_{SIDES[side]}/voltage = {volts!r} refused ({why}); keeping "
                f"{self.held[side]} V ({self.counts['commands_rejected']} refused so far)",
                throttle_duration_sec=WARN_THROTTLE)
            for sink in self.command_sinks:
                sink(side, at, volts, None, False)
            return
        if outcome == CLAMPED:
            self.counts["commands_clamped"] += 1
            self.get_logger().warning(
                f"membrane_{SIDES[side]}/voltage = {volts!r} clamped to {applied:g} V "
                f"({self.counts['commands_clamped']} clamped so far)",
                throttle_duration_sec=WARN_THROTTLE)
        self.counts["commands_accepted"] += 1
        self._apply(side, volts, applied, at)

    def _apply(self, side: int, received: float, applied: float, at: float) -> None:
        """Hold ``applied`` V on membrane ``side`` from ``at``: the last
        command wins, so a pending waveform on it is dropped."""
        self._emit(self.sim.set_command(side, applied, at_time=at))
        changed = self.held[side] != applied or self.segments[side] is not None
        self.held[side] = applied
        self.segments[side] = None
        self.counts["waveforms_superseded"] += self.pending.clear(side)
        self.last_command_time[side] = at
        for sink in self.command_sinks:
            sink(side, at, received, applied, True)
        if changed:
            self._publish_applied(side)
        # every applied command, changed or not: each is a cut a replay must make too
        self._report_state(side, Constant(value=float(applied)))

    # ---- waveform commands ------------------------------------------------------
    def _on_waveform(self, side: int, msg) -> None:
        with self.lock:
            self._waveform(side, msg)

    def _waveform(self, side: int, msg) -> None:
        """A waveform command: refused (counted by kind, logged once per
        kind), a refresh of the running or a pending setting (the timeout
        starts again, nothing else changes), or a new setting: from the next
        internal sample time (no ``start``), or from its ``start`` (a past
        one at once, counted as late)."""
        self.counts["waveforms_received"] += 1
        text = msg.layout.dim[0].label if msg.layout.dim else ""
        for sink in self.waveform_sinks:
            sink(side, self._command_time(), text, msg.data)
        try:
            labels = text.split(",") if text else []
            command = waveforms.from_fields(labels, list(msg.data))
            command.check(self.limits.v_min, self.limits.v_max, self.max_frequency)
        except waveforms.CommandRefused as exc:
            self._refuse_waveform(side, exc)
            return
        now = self._command_time()
        self.last_command_time[side] = max(self.last_command_time[side], now)
        if command.same_setting(self.sim.waveform_commands[side]) or any(
                command.same_setting(other) for other in self.pending.commands(side)):
            self.counts["waveforms_refreshed"] += 1
            return
        period = self.sim.sample_period
        # at once: from the next internal sample time (the tick where it arrived)
        at_once = math.ceil(now / period - 1e-9) * period if period > 0 else now
        if command.start is None:
            self.counts["waveforms_superseded"] += self.pending.clear(side)
            start = at_once
        elif command.start < self.sim.t:
            self.counts["waveforms_late"] += 1
            self.get_logger().warning(
                f"membrane_{SIDES[side]}/waveform: start {command.start:.6f} s is past (now "
                f"{self.sim.t:.6f} s); started at once ({self.counts['waveforms_late']} late so far)",
                throttle_duration_sec=WARN_THROTTLE)
            start = at_once
        else:
            start = command.start
        if start <= self.sim.t:
            self._start_waveform(side, command, self.sim.t)
        else:
            self.pending.add(side, start, command)

    def _refuse_waveform(self, side: int, exc: waveforms.CommandRefused) -> None:
        self.counts["waveforms_refused"] += 1
        self.counts[f"waveforms_refused_{exc.kind}"] += 1
        if exc.kind not in self._refusals_logged:
            self._refusals_logged.add(exc.kind)
            self.get_logger().warning(
                f"membrane_{SIDES[side]}/{exc}; refused, the membrane keeps its command (further "
                f"refusals of this kind are counted in the diagnostics: "
                f"waveforms_refused_{exc.kind})")

    def _apply_pending(self, until: float) -> None:
        """Start every pending waveform whose start is at or before ``until``."""
        while (due := self.pending.pop_due(until)) is not None:
            start, side, command = due
            self._start_waveform(side, command, max(start, self.sim.t))

    def _start_waveform(self, side: int, command: waveforms.WaveformCommand, at: float) -> None:
        samples, segment = self.sim.set_waveform(side, command, at_time=at,
                                                 max_frequency=self.max_frequency)
        self._emit(samples)
        self.held[side] = None
        self.segments[side] = segment
        self.last_command_time[side] = max(self.last_command_time[side], self.sim.t)
        self.counts["waveforms_applied"] += 1
        self._report_state(side, segment)

    def _report_state(self, side: int, signal) -> None:
        """Membrane ``side`` took ``signal`` now: to every state sink."""
        values = waveforms.applied_state(signal, self.sim.t)
        for sink in self.state_sinks:
            sink(side, values)

    def _publish_state(self, side: int, values: tuple) -> None:
        """An applied state on ``membrane_*/applied_state``, stamped when it took effect."""
        origin = self.pacer.origin_ns
        if origin is None:
            return
        msg = self.state_msgs[side]
        conv.set_stamp(msg.header.stamp, origin + conv.seconds_to_ns(values[1]))
        msg.position = [float(v) for v in values]
        self.state_pubs[side].publish(msg)

    def _publish_applied(self, side: int) -> None:
        """The voltage membrane ``side`` holds (nothing while the scene's drive runs)."""
        if self.held[side] is not None:
            msg = self.applied_msgs[side]
            msg.data = float(self.held[side])
            self.applied_pubs[side].publish(msg)

    # ---- output -----------------------------------------------------------------
    def _emit(self, samples: Samples) -> None:
        if len(samples) == 0:
            return
        span = self._status_span
        if span is not None and samples.valid.any():
            d = samples.data[samples.valid, 1:3]
            span[0], span[1] = min(span[0], d[:, 0].min()), max(span[1], d[:, 0].max())
            span[2], span[3] = min(span[2], d[:, 1].min()), max(span[3], d[:, 1].max())
        for sink in self.sample_sinks:
            sink(samples)
        if self.decimation > 1:
            k = np.rint(samples.t * self.internal_rate).astype(np.int64)
            keep = (k % self.decimation) == 0
            samples = Samples(samples.data[keep], samples.valid[keep])
            if len(samples) == 0:
                return
        readings = conv.sample_readings(samples, self.sensor, self.rng)
        stamps = self.pacer.origin_ns + np.rint(samples.t * 1e9).astype(np.int64)
        n = len(samples)
        if self.serialized:
            packed = [rs.pack(stamps, r) for rs, r in zip(self.range_serializers, readings, strict=True)]
            size = [rs.size for rs in self.range_serializers]
            # Publisher.handle.publish_raw is what Publisher.publish(bytes) calls,
            # without its per-message type checks and handle locking
            raw = (self.range_pubs[0].handle, self.range_pubs[1].handle)
            with raw[0], raw[1]:
                for row in range(n):
                    for side in (0, 1):
                        try:
                            raw[side].publish_raw(packed[side][row * size[side]:(row + 1) * size[side]])
                        except RCLError:
                            self._dropped(side)
        else:
            for row in range(n):
                stamp = int(stamps[row])
                for side in (0, 1):
                    msg = conv.fill_range(self.range_serializers[side].message, readings[side][row], stamp)
                    try:
                        self.range_pubs[side].publish(msg)
                    except RCLError:
                        self._dropped(side)
        self.counts["samples_published"] += n

    def _dropped(self, side: int) -> None:
        """A reading the middleware refused to write: lost, counted, said. A
        reliable subscriber that does not take its readings fills the
        writer's history, and a write then fails once it has waited its
        blocking time; the simulation goes on."""
        key = f"readings_dropped_{SIDES[side]}"
        self.counts[key] += 1
        self.get_logger().warning(
            f"laser_{SIDES[side]}/range: the middleware refused a reading (a reliable subscriber "
            f"that does not take its readings?); {self.counts[key]} dropped so far",
            throttle_duration_sec=WARN_THROTTLE)

    def _publish_clock(self) -> None:
        conv.set_stamp(self.clock_msg.clock, self.pacer.origin_ns + conv.seconds_to_ns(self.sim.t))
        self.clock_pub.publish(self.clock_msg)

    def _new_events(self) -> None:
        events = self.sim.events
        for event in events[self._events_seen:]:
            self.get_logger().warning(
                f"guard event at t={event.time:.6f} s: {event.kind}"
                f"{'' if event.side is None else ' on membrane ' + event.side}"
                f"{': ' + event.detail if event.detail else ''}", throttle_duration_sec=WARN_THROTTLE)
        self._events_seen = len(events)

    def all_counts(self) -> dict[str, int]:
        """The node's counters and the pacer's, in the diagnostics' order."""
        c = self.counts
        return {**{k: c[k] for k in ("commands_received", "commands_accepted", "commands_clamped",
                                     "commands_rejected", "command_timeouts")},
                **self.pacer.counts(),
                "samples_published": c["samples_published"],
                "readings_dropped_I": c["readings_dropped_I"],
                "readings_dropped_II": c["readings_dropped_II"], "loop_errors": c["loop_errors"],
                "reset_requests": c["reset_requests"], "step_requests": c["step_requests"],
                **{k: c[k] for k in WAVEFORM_COUNTS}, "waveforms_pending": len(self.pending),
                **{f"waveforms_refused_{kind}": c[f"waveforms_refused_{kind}"]
                   for kind in waveforms.REFUSALS}}

    def recent_slips(self, now: float) -> int:
        """Slips of the last :data:`SLIP_WARN_HOLD` s of wall time (``now``,
        monotonic s), as the diagnostics see them come."""
        slips = self.pacer.slips
        if slips != self._slips_seen:
            self._slips_seen, self._last_slip_wall = slips, now
        if now - self._last_slip_wall >= SLIP_WARN_HOLD:
            self._slips_calm = slips
        return slips - self._slips_calm

    def diagnostics(self) -> DiagnosticStatus:
        """The node's status: counters, real-time factor, guard events, faults."""
        self._new_events()
        rtf = self._diag_rate.rate(self.sim.t)
        faults = self.sim.faults()
        pacer = self.pacer
        halted = self.halted()
        level, message = diag.health(slips=pacer.slips, slipped_time=pacer.slipped_time,
                                     recent_slips=self.recent_slips(time.monotonic()),
                                     other_publishers=self.other_publishers, faults=faults,
                                     started=pacer.origin_ns is not None, recorder=self.recorder,
                                     halted=halted, wrong_types=self.wrong_type_publishers)
        values = dict(
            clock_mode=self.clock_mode, state=halted or "running", sim_time=f"{self.sim.t:.6f}",
            scheduling=self.realtime_status,
            real_time_factor=f"{rtf:.4g}", steps=self._steps_before + self.sim.integrator.steps,
            max_backlog_ms=f"{pacer.max_backlog * 1e3:.3f}",
            slipped_time=f"{pacer.slipped_time:.6f}", paused_time=f"{self.paused_time:.6f}",
            stamp_lag_ms=f"{self._stamp_lag() * 1e3:.3f}",
            fault_I=faults[0], fault_II=faults[1],
            failed_steps=self.sim.failed_steps, resets=self.sim.resets,
            voltage_I=self.held[0], voltage_II=self.held[1],
            drive_I=self._drive_text(0), drive_II=self._drive_text(1),
            other_publishers=max((len(v) - 1 for v in self.other_publishers.values()), default=0),
            wrong_type_publishers=sum(len(v) for v in self.wrong_type_publishers.values()),
            # the publishers each command subscription has matched (a command
            # sent before its publisher matched is lost: volatile)
            command_publishers_I=self._matched(self.command_subs[0]),
            command_publishers_II=self._matched(self.command_subs[1]),
            **self.all_counts(),
            **{f"event_{k}": v for k, v in sorted(self.sim.event_counts.items())},
            **({f"record_{k}": v for k, v in self.recorder.stats().items()} if self.recorder else {}),
            **({f"rerun_{k}": v for k, v in self.rerun_sink.stats().items()} if self.rerun_sink else {}))
        return diag.device_status(f"{self.get_fully_qualified_name()}: simulator",
                                  f"mcdea_sim:{self.scene.name}", level, message, values)

    @staticmethod
    def _matched(subscription) -> int:
        """Publishers ``subscription`` has matched (0 once it is destroyed)."""
        try:
            return subscription.get_publisher_count()
        except Exception:  # noqa: BLE001 - a destroyed handle at shutdown
            return 0

    def status_line(self) -> str:
        """One line for a person watching: simulation time, real-time factor
        since the last line, readings published, commands, displacements."""
        rtf = self._status_rate.rate(self.sim.t)
        c = self.all_counts()
        held = ", ".join(self._drive_text(side) for side in (0, 1))
        halted = self.halted()
        return (f"t = {self.sim.t:.3f} s, {rtf:.2f}x real time{f' ({halted})' if halted else ''}, "
                f"{c['samples_published']} readings "
                f"per laser, commands {c['commands_received']} received / {c['commands_accepted']} "
                f"accepted, {c['waveforms_applied']} waveforms applied (holding {held}), d_I = {self.sim.y[0] * 1e3:+.3f} mm"
                f"{self._span_text(0)}, d_II = {self.sim.y[1] * 1e3:+.3f} mm{self._span_text(2)}"
                + (f", {c['slips']} slips" if c["slips"] else ""))

    def _drive_text(self, side: int) -> str:
        """What membrane ``side`` is driven with, for people: ``1740 V``, a
        waveform's dc, amplitude and frequency, or ``scene drive``."""
        segment, held = self.segments[side], self.held[side]
        if segment is not None and (segment.amplitude > 0 or segment.sweep_rate != 0):
            f = float(segment.frequency(self.sim.t))
            return f"waveform {segment.dc:.0f} V + {segment.amplitude:.0f} V at {f:.4g} Hz"
        if segment is not None:
            return f"waveform {segment.dc:.0f} V"
        return "scene drive" if held is None else f"{held:.0f} V"

    def _span_text(self, k: int) -> str:
        """`` (a .. b since the last line)`` in mm, then start a new span."""
        span = self._status_span
        if span is None or not np.isfinite(span[k]):
            return ""
        text = f" ({span[k] * 1e3:+.3f} .. {span[k + 1] * 1e3:+.3f})"
        span[k], span[k + 1] = np.inf, -np.inf
        return text

    def _log_status(self) -> None:
        with self.lock:
            line = self.status_line()
        self.get_logger().info(line)

    def _check_other_devices(self) -> None:
        """Another publisher on our laser topics is another device (or a
        replay) in this namespace: its readings would interleave with ours.
        Warned when the set changes; shown in the diagnostics while it lasts."""
        found = {}
        for pub in self.range_pubs:
            infos = self.get_publishers_info_by_topic(pub.topic_name)
            if len(infos) > 1:   # ours and others (which may carry our node name)
                found[pub.topic_name] = sorted(
                    f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
        if found != self.other_publishers:
            for topic, names in found.items():
                self.get_logger().warning(
                    f"{len(names)} publishers on {topic} (nodes {', '.join(names)}): another device "
                    "on the same topics? Their readings interleave; give each device its own "
                    "namespace (-r __ns:=/left)")
            if self.other_publishers and not found:
                self.get_logger().info("no other publisher on the laser topics any more")
            self.other_publishers = found

    def _check_wrong_types(self) -> None:
        """A publisher of another message type on a topic we subscribe
        (``std_msgs/String`` on ``membrane_I/voltage``): its messages never
        arrive, so its commands are lost without a word. Warned when the set
        changes; shown in the diagnostics while it lasts."""
        found = {}
        topics = (*interface.COMMANDS, *interface.WAVEFORMS)
        for topic, sub in zip(topics, (*self.command_subs, *self.waveform_subs), strict=True):
            wrong = sorted(f"{_node_of(i)} ({i.topic_type})"
                           for i in self.get_publishers_info_by_topic(sub.topic_name)
                           if i.topic_type != topic.msgtype)
            if wrong:
                found[sub.topic_name] = wrong
        if found != self.wrong_type_publishers:
            for name, wrong in found.items():
                if self.wrong_type_publishers.get(name) == wrong:
                    continue   # said already
                msgtype = next(t.msgtype for t in topics if name.endswith("/" + t.name))
                self.get_logger().warning(
                    f"{len(wrong)} publishers of the wrong type on {name} ({', '.join(wrong)}): "
                    f"this device takes {msgtype} there; their messages never arrive")
            if self.wrong_type_publishers and not found:
                self.get_logger().info("no publisher of the wrong type on our topics any more")
            self.wrong_type_publishers = found

    def _stamp_lag(self) -> float:
        """How far the newest sample's stamp is behind ROS time now, s (about a
        tick in realtime and sim_time; 0 in free run, paused and before the start)."""
        if self.clock_mode == "free_run" or self.halted():
            return 0.0
        return self.pacer.stamp_lag(self.get_clock().now().nanoseconds, self.sim.t)

    def _publish_diagnostics(self) -> None:
        self._check_other_devices()
        self._check_wrong_types()
        msg = DiagnosticArray()
        with self.lock:
            conv.set_stamp(msg.header.stamp, self.timeline_ns())
            msg.status = [self.diagnostics()]
        self.diag_pub.publish(msg)


class SimNode(DeviceNode, Node):
    """The device node: configured and active from the start."""

    def __init__(self, **kwargs) -> None:
        Node.__init__(self, "mcdea_sim_node", **kwargs)
        self._init_device()
        try:
            self.declare_device_parameters()
            self.configure_device()
            self.activate_device()
        except BaseException:
            self.destroy_node()
            raise
        self.get_logger().info("ready")

    def destroy_node(self) -> None:
        """Stop the loop, close the recording and the live view (idempotent)."""
        self.release_device()
        super().destroy_node()


def _node_of(info) -> str:
    """The node of an endpoint, as people read it (discovery may name the
    endpoint before its node: it is named at a later check)."""
    if info.node_name == "_NODE_NAME_UNKNOWN_":
        return "a node not known yet"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def physics_key(scene: scenes.Scene) -> tuple:
    """What a scene simulates, apart from the sensor and the integrator."""
    return (scene.device, tuple((e.name, e.params) for e in scene.effects), scene.drive)


def reading_qos(reliability: str, depth: int) -> interface.Qos:
    """The readings' QoS for the node's ``reading_reliability`` and
    ``reading_depth`` (0: the system default depth)."""
    if depth == 0:
        return dataclasses.replace(interface.READING_QOS, reliability=reliability)
    return dataclasses.replace(interface.READING_QOS, reliability=reliability,
                               history="keep_last", depth=depth)


def check_parameters(p: dict) -> None:
    """The checks of parameter values beyond their declared ranges, at
    start-up and for a live change: ConfigError naming the parameter."""
    try:
        CommandLimits(p["v_min"], p["v_max"], p["reject_margin"])
    except ValueError as exc:
        raise ConfigError(f"parameter {exc}") from None
    if 0 < p["status_period"] < MIN_STATUS_PERIOD:
        raise ConfigError(f"parameter status_period = {p['status_period']!r}: 0 (off) or at least "
                          f"{MIN_STATUS_PERIOD:g} s")


def resolve_clock_mode(clock_mode: str, use_sim_time: bool) -> str:
    """The clock mode of ``clock_mode`` and ``use_sim_time``: use_sim_time
    makes the default realtime sim_time; with free_run (the device is the
    clock) it is refused."""
    if use_sim_time and clock_mode == "free_run":
        raise ConfigError("parameters use_sim_time = true and clock_mode = free_run contradict: a "
                          "free-running device publishes /clock itself; set use_sim_time:=false "
                          "on this node, or clock_mode:=sim_time to follow another clock")
    return "sim_time" if use_sim_time else clock_mode


def check_record_path(path: str, overwrite: bool = False) -> None:
    """Refuse a ``record_path`` the recorder could not create, before the
    node compiles and starts: NAME.mcap needs an existing writable
    directory and, unless ``overwrite``, no file of that name; a bag
    directory must be new or empty, or (with ``overwrite``) hold only a bag."""
    from mcdea_sim.outputs import check_output_path
    target = Path(path)
    if target.suffix == ".mcap":
        check_output_path("parameter record_path =", target)
        if target.exists() and not overwrite:
            raise ConfigError(f"parameter record_path = {path}: exists; set record_overwrite:=true "
                              "to replace it, or choose a new name")
    elif target.exists() and (not target.is_dir() or any(target.iterdir())):
        bag = is_bag_directory(target)
        if overwrite and bag:
            return
        what = (" (a bag: set record_overwrite:=true to replace it)" if bag
                else " (not only a bag: never replaced)" if overwrite else "")
        raise ConfigError(f"parameter record_path = {path}: exists and is not an empty directory"
                          f"{what}; choose a new bag name (or NAME.mcap for one file)")


def is_bag_directory(path: Path) -> bool:
    """A directory holding only what a recording writes (metadata.yaml, MCAP files)."""
    entries = list(path.iterdir()) if path.is_dir() else []
    return bool(entries) and all(e.is_file() and (e.name == "metadata.yaml" or e.suffix == ".mcap")
                                 for e in entries)


def remove_recording(path: str) -> None:
    """The recording at ``path`` (checked by :func:`check_record_path` with
    overwrite) removed, so the recorder makes it anew."""
    target = Path(path)
    if target.suffix == ".mcap":
        target.unlink(missing_ok=True)
    elif is_bag_directory(target):
        for entry in target.iterdir():
            entry.unlink()


def load_scene(p: dict, base: scenes.Scene | None = None) -> scenes.Scene:
    """The scene with the node's overrides: held 0 V commands instead of the
    scene's drive (unless ``use_scene_drive``), integrator, sensor noise;
    applied to ``base`` (the scene file as read) or read from ``p["scene"]``."""
    overrides = dict(scenes.parse_override(item) for item in parameter_items(p["set"]))
    if not p["use_scene_drive"]:
        overrides["drive.I"] = {"kind": "constant", "value": 0.0}
        overrides["drive.II"] = {"kind": "constant", "value": 0.0}
    if p["integrator"]:
        overrides["integrator.method"] = p["integrator"]
    if p["step"] > 0:
        overrides["integrator.step"] = p["step"]
    if p["noise_std"] >= 0:
        overrides["sensor.noise_std"] = p["noise_std"]
    if p["resolution"] >= 0:
        overrides["sensor.resolution"] = p["resolution"]
    if p["max_step"] > 0:
        overrides["integrator.max_step"] = p["max_step"]
    scene = (scenes.with_overrides(base, overrides) if base is not None
             else scenes.load(p["scene"], overrides=overrides))
    if p["max_step"] == 0 and p["clock_mode"] != "free_run" and scene.integrator.is_adaptive:
        # non-exact advance stops at the last whole step before the clock, so
        # an adaptive step of up to max_step delays readings by as much
        bound = MAX_STEP_PERIODS / p["sensor_rate"]
        if scene.integrator.max_step > bound:
            # in the scene's source too, which a recording carries for replay
            data = copy.deepcopy(scene.source)
            scenes.apply_override(data, "integrator.max_step", bound)
            scene = scenes.from_mapping(data)
    return scene


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(SimNode, args))


if __name__ == "__main__":
    main()
