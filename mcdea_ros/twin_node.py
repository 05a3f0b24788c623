"""``mcdea_twin_node``: the digital twin of a running device.

Subscribes to a device's topics under ``device_namespace`` (a real device,
``mcdea_sim_node`` or a replayed bag: ``laser_I/range``, ``laser_II/range``
and ``membrane_I/voltage``, ``membrane_II/voltage``, the interface table of
:mod:`mcdea_sim.interface`) and follows it with
:class:`mcdea_sim.studies.twin.Twin`, an ensemble Kalman filter over the lanes of
one ensemble. Publishes under its own namespace:

``estimates`` (``std_msgs/Float64MultiArray``)
    one message per update; ``layout.dim[0].label`` names the fields
    (``stamp_s,innovation_ratio,level,<key>,<key>_std,...``, see
    :func:`mcdea_sim.interface.twin_estimate_fields`), ``data`` holds them.
``predicted/laser_I/range``, ``predicted/laser_II/range`` (``sensor_msgs/Range``)
    the prediction of each laser's last reading of every update, stamped
    as that reading; ``variance`` is the ensemble's variance of it.
``/diagnostics``
    OK while the device matches its twin, WARN when the innovations exceed
    their chi-square bound for longer than ``warn_after`` (the message says
    which estimate moved: "effects.viscosity.eta moved from 550 Pa s to
    470 Pa s in 1.2 s") or no usable readings come, ERROR on a fault most
    members share (breakdown) or a lost device; estimates, innovation
    statistics, counters (late, missing, out-of-order, NaN readings), lag,
    update time and CPU.

Time: the twin's time is the readings' stamps (ROS time of the device) from
the first reading on. Commands: when the device publishes what it applied
(``applied_command``, as ``mcdea_sim_node`` does for a subscriber: the ROS
time of each change and the clamped volts; ``membrane_*/applied_state``:
every waveform segment and held voltage, stamped when it took effect,
latched), the members get exactly that input: held voltages from their
effect times, waveform segments as the device runs them
(:meth:`mcdea_sim.studies.twin.Twin.add_command` with ``exact``); otherwise
the command topics, each command (a ``std_msgs/Float64`` carries no stamp)
placed at its publisher's send time, the DDS source timestamp (at the ROS
time it arrives when the node runs on ``use_sim_time``): then the device's
own delay in applying it, and its jitter, are model error
(``model_error_std``). The filter runs on its own thread:
the update of a window waits ``latency`` for its readings, then runs with
what has come; a reading that comes later is counted as late. When the
twin falls behind, its windows grow, up to :data:`CATCHUP_S` (one compiled
call and one analysis each: it catches up; counted in ``catchups``); more than ``max_lag``
behind, it skips ahead (the readings in between dropped, counted in
``readings_skipped`` and ``skips``).

The node only wires ROS to the core: the filter is :mod:`mcdea_sim.studies.twin`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import struct
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mcdea_sim import interface, scenes, waveforms
from mcdea_sim.changes import check_key
from mcdea_sim.recording import cdr
from mcdea_sim.signals import Waveform
from mcdea_sim.studies.twin import (
    LEVEL_NAMES,
    Twin,
    TwinSettings,
    describe_value,
    parse_keys,
    parse_per_key,
)

from . import conversions as conv
from . import diagnostics as diag
from . import ros_interface as ri
from .node_main import run_node
from .parameters import declare
from .parameters import items as parameter_items

#: the filter thread looks for due updates this often, s
POLL = 0.002
#: before its first update the twin waits for the device's applied state in
#: force (latched, but delivered when the subscription has matched, which
#: may be after the readings'): beside a device already running a waveform,
#: the first updates without it drove the estimates to their bounds. It
#: waits this long (s, wall) after the first reading while no publisher of
#: applied states has matched (a device that publishes none costs this once),
#: and INPUT_WAIT_MATCHED once one has (its latched state is on its way: on a
#: loaded machine that took more than a second)
INPUT_WAIT = 1.0
INPUT_WAIT_MATCHED = 5.0
#: keep-last depth of the laser subscriptions (2 s at 1 kHz)
READING_DEPTH = 2000
#: GIL switch interval of the node process, s
GIL_SWITCH_INTERVAL = 0.0005
#: behind, an update takes up to this long a window of readings, s (one
#: compiled call and one analysis: it catches up; much longer windows are
#: far from linear for the filter)
CATCHUP_S = 0.1
#: diagnostics: lag and update times over the last this many updates
STATS_WINDOW = 200
#: filter settings whose node default differs from the core's: commands from
#: the command topics are timed by their send time, not by when the device
#: applied them, so the device's delay and its jitter (milliseconds on a
#: loaded machine) are model error of micrometres and more (dropped when
#: the device publishes applied_command); a device is usually
#: moving when the twin starts (join: the state from the first readings)
NODE_DEFAULTS = {"model_error_std": 1e-5, "join": True}
#: DiagnosticStatus levels by twin level
LEVELS = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR}


def _device_topic(namespace: str, name: str) -> str:
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


class TwinNode(Node):
    """The twin node (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mcdea_twin_node", **kwargs)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.tap: Node | None = None
        try:
            self._setup()
        except BaseException:
            self.destroy_node()
            raise

    # ---- set-up -----------------------------------------------------------------
    def _declare_parameters(self) -> dict:
        d = functools.partial(declare, self)
        p = {
            "device_namespace": d("device_namespace", "/", "namespace of the device's topics "
                                  "(laser_I/range, membrane_I/voltage, ...)"),
            "scene": d("scene", "paper_case_a", "the device's scene: shipped name or YAML path"),
            "set": d("set", [""], "scene fields to change, one KEY=VALUE an item (also the start "
                                  "value of an estimated parameter; alias: one string joined by "
                                  "';')"),
            "params": d("params", "device.gap,effects.viscosity.eta",
                        "parameters to estimate, comma-separated (device.FIELD, "
                        "effects.EFFECT.FIELD)"),
            "param_walk": d("param_walk", "", "random walk per parameter, 'key=value;...' "
                                              "(relative std per sqrt(s); default: walk)"),
            "use_scene_drive": d("use_scene_drive", False, "the scene's drive until the first "
                                 "command (default: 0 V, as the device node)"),
            "sensor_rate": d("sensor_rate", 1000.0, "expected readings per laser, Hz (members "
                                                    "sample at this rate)", 1.0, 100000.0),
            "latency": d("latency", 0.02, "an update waits this long for its readings, s",
                         0.0, 10.0),
            "max_lag": d("max_lag", 5.0, "behind the newest reading by more than this, skip "
                                         "ahead to it (readings in between skipped, counted), s",
                         0.01, 1000.0),
            "diagnostics_period": d("diagnostics_period", 1.0, "s", 0.01, 3600.0),
            "status_period": d("status_period", 0.0, "log a status line this often, s (0: off)",
                               0.0, 3600.0),
            "frame_prefix": d("frame_prefix", "", "prefix of the predicted readings' frame ids"),
            "niceness": d("niceness", 0, "raise the process's niceness by this (a twin beside "
                                         "the device on one machine gives way to it)", 0, 19),
        }
        for f in dataclasses.fields(TwinSettings):   # every filter setting, as in docs/twin.md
            meta = f.metadata
            low = meta.get("low") if meta.get("low") is not None else -1e300
            high = meta.get("high") if meta.get("high") is not None else 1e300
            default = NODE_DEFAULTS.get(f.name, f.default)
            p[f.name] = d(f.name, default, f"{meta['doc']} ({meta['unit']})", low, high,
                          choices=meta.get("choices"))
        return p

    def _setup(self) -> None:
        p = self._declare_parameters()
        if p["niceness"]:
            os.nice(p["niceness"])
        self.device_namespace = p["device_namespace"]
        overrides = dict(scenes.parse_override(item) for item in parameter_items(p["set"]))
        if not p["use_scene_drive"]:
            overrides["drive.I"] = {"kind": "constant", "value": 0.0}
            overrides["drive.II"] = {"kind": "constant", "value": 0.0}
        scene = scenes.load(p["scene"], overrides)
        keys = parse_keys(p["params"])
        settings = TwinSettings.from_mapping({f.name: p[f.name] for f in dataclasses.fields(TwinSettings)},
                                             "parameter")
        # bounded as the walk setting, one line naming the key
        walk = parse_per_key([i for i in p["param_walk"].split(";") if i.strip()], keys,
                             "parameter param_walk", setting="walk")
        for key in keys:   # one line before anything is built
            check_key(key, scene.device, scene.effects, "parameter params:")
        self.keys = keys
        self.settings = settings
        self.update_ns = round(settings.update_period * 1e9)
        self.latency = p["latency"]
        self.max_lag = p["max_lag"]
        self.get_logger().info(
            f"twin of {self.device_namespace} (scene {scene.name!r}): {', '.join(keys)}, "
            f"{settings.members} members, updates every {settings.update_period:g} s; compiling...")
        period = 1.0 / p["sensor_rate"]
        warm = Twin(scene, keys, settings, walk=walk, sample_period=period)
        warm_up(warm, period)   # compiles and imports now, not at the first updates
        self.twin = Twin(scene, keys, settings, walk=walk, sample_period=period)
        self.fields = interface.twin_estimate_fields(keys)
        self.lock = threading.Lock()
        self.pending_readings: list[list[tuple[int, float]]] = [[], []]
        #: (ROS ns, side, volts or waveform segment, exact)
        self.pending_commands: list[tuple[int, int, object, bool]] = []
        self.origin_ns: int | None = None
        self.first_reading_wall = math.inf   # monotonic s of the first reading
        self.received = [0, 0]
        self.last_arrival = -math.inf   # monotonic s of the last reading received
        self.counts = {"updates_published": 0, "catchups": 0, "skips": 0, "clock_updates": 0,
                       "commands_received": 0, "applied_received": 0, "states_received": 0,
                       "waveforms_received": 0, "undecodable_messages": 0}
        self.lags: list[float] = []
        self.update_times: list[float] = []
        self.reading_topics = [_device_topic(self.device_namespace, t.name) for t in interface.READINGS]
        self.command_topics = [_device_topic(self.device_namespace, t.name) for t in interface.COMMANDS]
        # The readings and the device's applied commands are taken only by the
        # filter thread, in bulk, from subscriptions of a second node that no
        # executor spins (the tap): an executor that also took them delivered
        # some after the filter had drained newer ones and updated past them
        # (at a 1 kHz command stream: 266 of 35 150 applied commands late, 99
        # readings out of order). Serialized messages, decoded here: a
        # fraction of what rclpy's deserialisation costs per message, at 4000
        # messages per second; a deep queue: while the filter thread holds the
        # interpreter the readings wait in DDS instead of being dropped.
        self.tap = Node(f"{self.get_name()}_tap", namespace=self.get_namespace(),
                        context=self.context, use_global_arguments=False,
                        start_parameter_services=False, enable_rosout=False)
        reading_qos = dataclasses.replace(interface.READING_SUBSCRIPTION_QOS, depth=READING_DEPTH)
        self.reading_subs = [
            self.tap.create_subscription(Range, self.reading_topics[side], _taken_by_the_filter,
                                         ri.qos_profile(reading_qos), raw=True)
            for side in range(2)]
        self.command_subs = [
            self.create_subscription(ri.message_class(topic.msgtype), self.command_topics[side],
                                     lambda data, info, side=side: self._on_command(side, data, info),
                                     ri.qos_profile(topic.qos), raw=True)
            for side, topic in enumerate(interface.COMMANDS)]
        # the device's own record of what it applied and when (our device node
        # publishes it to a subscriber): exact times and clamped values; when
        # it comes, the command topics are only counted. Taken by the filter
        # thread from the tap, as the readings.
        applied_qos = dataclasses.replace(interface.DEVICE_APPLIED.qos, depth=READING_DEPTH)
        self.applied_sub = self.tap.create_subscription(
            Float64MultiArray, _device_topic(self.device_namespace, interface.DEVICE_APPLIED.name),
            _taken_by_the_filter, ri.qos_profile(applied_qos), raw=True)
        self.applied_mode = False
        #: per membrane, whether applied_command rows came: from then on they
        #: are its held voltages (applied_state's copies are not used, so
        #: each change has one time, whichever topic comes first)
        self.rows_seen = [False, False]
        # the device's applied states (waveform segments, held voltages), on
        # the tap as well: through the executor they came after readings the
        # filter had drained (in real time the twin then ran the waveform's
        # start late and lost the device)
        self.state_subs = [
            self.tap.create_subscription(JointState, _device_topic(self.device_namespace, topic.name),
                                         _taken_by_the_filter, ri.qos_profile(topic.qos), raw=True)
            for topic in interface.APPLIED_STATES]
        #: commands are timed by their publisher's send time (the DDS source
        #: timestamp, system clock), not by when this node's executor got to
        #: them: that waits for the filter thread, by milliseconds. On a
        #: simulated clock (use_sim_time) the send time is on another clock:
        #: then by the ROS time of arrival.
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.estimates_pub = ri.publisher(self, interface.TWIN_ESTIMATES)
        self.predicted_pubs = [ri.publisher(self, t) for t in interface.TWIN_PREDICTED]
        self.predicted_msgs = [conv.range_template(scene.sensor, p["frame_prefix"] + f)
                               for f in interface.FRAME_IDS]
        self.diag_pub = ri.publisher(self, interface.DIAGNOSTICS)
        self.estimates_msg = Float64MultiArray()
        self.estimates_msg.layout.dim = [MultiArrayDimension(
            label=",".join(self.fields), size=len(self.fields), stride=len(self.fields))]
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.started_wall = time.monotonic()
        self._cpu_mark = (time.monotonic(), time.process_time())
        self.cpu_fraction = 0.0
        self.diag_timer = self.create_timer(p["diagnostics_period"], self._publish_diagnostics,
                                            clock=self.steady)
        if p["status_period"] > 0:
            self.status_timer = self.create_timer(p["status_period"], self._log_status,
                                                  clock=self.steady)
        # the executor thread (readings, commands) gets the interpreter back
        # within this, not the default 5 ms, from the filter thread
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL))
        self._thread = threading.Thread(target=self._loop, name="mcdea_twin_loop", daemon=True)
        self._thread.start()
        self.get_logger().info(f"ready: listening on {', '.join(self.reading_topics)}")

    # ---- what comes in (the applied commands from the filter thread, the ----------
    # ---- command topics' callbacks from the executor) ---------------------------------
    def _take_applied(self, messages: list[bytes]) -> None:
        rows = []
        for data in messages:
            try:
                _, values = cdr.unpack_labelled(data)
            except (struct.error, ValueError, UnicodeDecodeError):
                self.counts["undecodable_messages"] += 1
                continue
            fields = dict(zip(interface.DEVICE_APPLIED_FIELDS, values))
            if len(fields) == len(interface.DEVICE_APPLIED_FIELDS) and fields["accepted"]:
                rows.append((round(fields["stamp_s"] * 1e9), int(fields["side"]),
                             float(fields["volts_applied"]), True))
        if rows:
            for row in rows:
                self.rows_seen[row[1]] = True
            self._take_exact(rows, "applied_received")

    def _take_exact(self, rows: list, counter: str) -> None:
        """The device's own record of what it applied: from now on the only
        commands the members get."""
        with self.lock:
            if not self.applied_mode:
                self.applied_mode = True
                self.pending_commands.clear()   # from now on the device's record
            self.pending_commands.extend(rows)
            self.counts[counter] += len(rows)

    def _take_state(self, side: int, data: bytes) -> None:
        """A waveform segment or held voltage the device applied on membrane
        ``side``, stamped when it took effect (latched: a twin that starts
        beside a running device gets the one in force)."""
        try:
            stamp, _, position = cdr.unpack_joint_state(data)
            segment = waveforms.segment_from_state(position)
        except (struct.error, TypeError, ValueError, UnicodeDecodeError):
            self.counts["undecodable_messages"] += 1
            return
        if position[0] == 0.0:   # a held voltage: the one in force when the twin starts
            if self.rows_seen[side]:
                self.counts["states_received"] += 1
                return
            value = segment.value
        else:
            value = segment
            self.counts["waveforms_received"] += 1
        self._take_exact([(stamp, side, value, True)], "states_received")

    def _on_command(self, side: int, data: bytes, info) -> None:
        sent = info.get("source_timestamp") if not self.sim_time else None
        now = int(sent) if sent else self.get_clock().now().nanoseconds
        try:
            volts = cdr.unpack_float64(data)
        except struct.error:
            self.counts["undecodable_messages"] += 1
            return
        with self.lock:
            self.counts["commands_received"] += 1
            if not self.applied_mode:
                self.pending_commands.append((now, side, volts, False))

    # ---- the filter (its own thread) ----------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                if not self._step():
                    time.sleep(POLL)
            except Exception as exc:  # noqa: BLE001 - logged, counted; the twin goes on
                self.get_logger().error(f"twin update failed: {type(exc).__name__}: {exc}",
                                        throttle_duration_sec=2.0)
                time.sleep(0.1)

    def _t(self, ns: int) -> float:
        return (ns - self.origin_ns) * 1e-9

    def _drain_readings(self) -> None:
        """Take every reading waiting in the laser subscriptions at once (an
        executor takes one message per wake-up, with a coroutine each: at
        2000 readings a second that alone fell seconds behind on a shared
        core); nothing else takes them (the tap is not spun)."""
        for side, sub in enumerate(self.reading_subs):
            rows = ri.take_all(sub, Range)
            if rows:
                decoded = []
                for data in rows:
                    try:
                        stamp, _, value = cdr.unpack_range(data)
                    except (struct.error, ValueError, UnicodeDecodeError):
                        self.counts["undecodable_messages"] += 1
                        continue
                    decoded.append((stamp, value))
                with self.lock:
                    self.pending_readings[side].extend(decoded)
                    self.received[side] += len(decoded)
                    self.last_arrival = time.monotonic()

    def _drain_applied(self) -> None:
        """Take every applied_command and applied state waiting at once (see
        _drain_readings)."""
        messages = ri.take_all(self.applied_sub, Float64MultiArray)
        if messages:
            self._take_applied(messages)
        for side, sub in enumerate(self.state_subs):
            for data in ri.take_all(sub, JointState):
                self._take_state(side, data)

    def _feed(self) -> None:
        """Give the twin what came since the last call (the device's applied
        commands and states first: a reading in hand then finds the changes
        published before it, as a rule, in hand too)."""
        self._drain_applied()
        self._drain_readings()
        with self.lock:
            readings, self.pending_readings = self.pending_readings, [[], []]
            commands, self.pending_commands = self.pending_commands, []
        if self.origin_ns is None:
            firsts = [r[0][0] for r in readings if r]
            if not firsts:
                with self.lock:   # the commands wait for the time base
                    self.pending_commands[:0] = commands
                return
            # the twin's time 0 is one update period before the first reading
            self.origin_ns = min(firsts) - self.update_ns
            self.first_reading_wall = time.monotonic()
        for side, rows in enumerate(readings):
            if rows:
                stamps = np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows))
                values = np.fromiter((r[1] for r in rows), dtype=np.float64, count=len(rows))
                self.twin.add_readings((stamps - self.origin_ns) * 1e-9, side, values)
        if self.applied_mode and self.command_subs:
            # the device's exact input: the laser noise alone, and what was
            # learnt from the roughly timed commands before held less sure;
            # the command topics are no longer needed
            self.twin.set_model_error(0.0, respread=self.twin.counts["commands"] > 0)
            self.command_subs = []   # their callbacks now only count
            self.get_logger().info("the device publishes what it applied: the members get its "
                                   "exact input")
        for ns, side, value, exact in commands:
            t = self._t(ns)
            if exact and self.twin.counts["updates"] == 0:
                t = max(t, self.twin.t)   # in force when the twin starts: not late
            if isinstance(value, Waveform):   # its start on the twin's time base
                value = dataclasses.replace(value, start=self._t(ns))
            self.twin.add_command(t, side, value, exact=exact)

    def _waiting_for_input(self) -> bool:
        """Whether the first update still waits for the device's applied state
        in force (see :data:`INPUT_WAIT`)."""
        waited = time.monotonic() - self.first_reading_wall
        try:
            matched = any(sub.get_publisher_count() > 0 for sub in self.state_subs)
        except Exception:  # noqa: BLE001 - a destroyed handle at shutdown
            matched = False
        return waited < (INPUT_WAIT_MATCHED if matched else INPUT_WAIT)

    def _step(self) -> bool:
        """Feed what came and run the next update if it is due; whether one ran.

        An update is due when a reading past its end plus ``latency`` came
        (the device's own clock), or, when no reading has come for
        ``silence_after``, when the ROS clock is past it (the twin goes on
        predicting and says the readings stopped). Behind by more than ``max_lag``, the update
        takes everything up to the newest reading in one window."""
        self._feed()
        if self.origin_ns is None:
            return False
        twin = self.twin
        if twin.counts["updates"] == 0 and not self.counts["states_received"] \
                and self._waiting_for_input():
            return False
        period = self.settings.update_period
        t_next = twin.t + period
        newest = twin.newest_reading
        if newest >= t_next + self.latency:
            behind = newest - self.latency - t_next
            if behind > self.max_lag:   # far behind: skip to the newest readings
                t_next = newest - self.latency - max(CATCHUP_S, period)
                twin.drop_readings(t_next)
                self.counts["skips"] += 1
            if behind > period:   # behind: longer windows until it has caught up
                t_next = min(newest - self.latency, twin.t + max(CATCHUP_S, period))
                self.counts["catchups"] += 1
        else:
            # no reading past the window: wait, unless none has come for
            # silence_after (the device stopped): then the ROS clock moves it
            now = self._t(self.get_clock().now().nanoseconds)
            silent = time.monotonic() - self.last_arrival
            if silent < self.settings.silence_after or now < t_next + self.latency:
                return False
            self.counts["clock_updates"] += 1
        began = time.perf_counter()
        update = twin.update(t_next)
        self.update_times.append(time.perf_counter() - began)
        self._publish(update)
        self.lags.append(self._t(self.get_clock().now().nanoseconds) - update.t)
        del self.lags[:-STATS_WINDOW], self.update_times[:-STATS_WINDOW]
        return True

    def _publish(self, update) -> None:
        stamp_s = (self.origin_ns + round(update.t * 1e9)) * 1e-9
        values = [stamp_s, update.window_ratio, float(update.level)]
        for m, s in zip(update.mean, update.std):
            values += [float(m), float(s)]
        self.estimates_msg.data = values
        self.estimates_pub.publish(self.estimates_msg)
        for side in (0, 1):
            predicted = update.predicted[side]
            if predicted is None:
                continue
            t, mean, std = predicted
            msg = conv.fill_range(self.predicted_msgs[side], mean,
                                  self.origin_ns + round(t * 1e9))
            msg.variance = float(std * std)
            self.predicted_pubs[side].publish(msg)
        self.counts["updates_published"] += 1

    # ---- diagnostics ---------------------------------------------------------------
    def diagnostics(self) -> DiagnosticStatus:
        twin = self.twin
        now = time.monotonic()
        wall, cpu = now - self._cpu_mark[0], time.process_time() - self._cpu_mark[1]
        if wall > 0.2:
            self.cpu_fraction = cpu / wall
            self._cpu_mark = (now, time.process_time())
        last = twin.last
        if self.origin_ns is None:
            waited = now - self.started_wall
            level = DiagnosticStatus.WARN if waited > self.settings.silence_after else DiagnosticStatus.OK
            message = (f"waiting for readings on {', '.join(self.reading_topics)} (none in "
                       f"{waited:.1f} s; device_namespace = {self.device_namespace})")
        elif last is None:
            level, message = DiagnosticStatus.OK, "starting"
        else:
            level, message = LEVELS[last.level], last.message
        values = {"device_namespace": self.device_namespace, "members": self.settings.members,
                  "update_period": self.settings.update_period,
                  "command_times": "exact: what the device applied, when" if self.applied_mode
                  else "send times of the command topics"}
        if last is not None:
            values |= {"twin_time": f"{last.t:.6f}", "health": LEVEL_NAMES[last.level],
                       "innovation_ratio": f"{last.window_ratio:.4g}", "nis": f"{last.nis:.4g}",
                       "nis_dof": last.dof, "nis_bound": f"{last.bound:.4g}",
                       "rms_innovation_um": f"{last.rms_innovation * 1e6:.3f}"}
            for key, m, s in zip(self.keys, last.mean, last.std):
                values[key] = f"{m:.8g}"
                values[f"{key}_std"] = f"{s:.3g}"
        lags = sorted(self.lags)
        times = sorted(self.update_times)
        values |= {"lag_ms": f"{lags[len(lags) // 2] * 1e3:.2f}" if lags else "",
                   "max_lag_ms": f"{lags[-1] * 1e3:.2f}" if lags else "",
                   "update_ms": f"{times[len(times) // 2] * 1e3:.2f}" if times else "",
                   "cpu": f"{self.cpu_fraction:.3f}",
                   "readings_received_I": self.received[0], "readings_received_II": self.received[1],
                   **self.counts, **dict(twin.counts),
                   **{f"member_event_{k}": v for k, v in sorted(twin.event_counts.items())}}
        return diag.device_status(f"{self.get_fully_qualified_name()}: twin",
                                  f"mcdea_twin:{self.device_namespace}", level, message, values)

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostics()]
        self.diag_pub.publish(msg)

    def status_line(self) -> str:
        last = self.twin.last
        if last is None:
            return f"waiting for readings on {', '.join(self.reading_topics)}"
        estimates = ", ".join(f"{k} = {describe_value(k, m)} +- {describe_value(k, s)}"
                              for k, m, s in zip(self.keys, last.mean, last.std))
        lag = sorted(self.lags)[len(self.lags) // 2] * 1e3 if self.lags else math.nan
        return (f"t = {last.t:.3f} s, {LEVEL_NAMES[last.level]}: {estimates}; innovations "
                f"{last.window_ratio:.2f} of their bound; lag {lag:.1f} ms, CPU "
                f"{self.cpu_fraction:.2f}")

    def _log_status(self) -> None:
        self.get_logger().info(self.status_line())

    def destroy_node(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self.tap is not None:
            self.tap.destroy_node()
        super().destroy_node()


def _taken_by_the_filter(data) -> None:
    """The tap's subscriptions' callback, never called: no executor spins the
    tap; the filter thread takes their messages (rclpy needs a callback)."""


def warm_up(twin: Twin, period: float) -> None:
    """Two updates of a throwaway twin on readings of the device at rest
    with a command step: the compiled calls, the command tables and the
    filter's imports are ready before the first reading."""
    t = np.arange(1, round(0.05 / period) + 1) * period
    for side in (0, 1):
        rest = twin.sensor.standoff + (1 - 2 * side) * -float(twin.states[side].mean())
        twin.add_readings(t, side, np.full(len(t), rest))
    twin.add_command(0.01, 0, 100.0)
    twin.update(0.02)
    twin.update(0.05)


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run_node(TwinNode, args))


if __name__ == "__main__":
    main()
