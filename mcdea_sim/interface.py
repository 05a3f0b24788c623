"""The device's interface in one table: every ROS topic and every recorded channel.

Topics (:data:`TOPICS`): name (relative unless it starts with ``/`` or
``~``, so a namespace puts several devices side by side), message type
(``package/msg/Type``), QoS (:class:`Qos`: reliability, durability, history,
depth) and side (``I``, ``II`` or ``None``). The nodes of :mod:`mcdea_ros`
create their publishers and subscriptions from these entries
(``mcdea_ros.ros_interface`` turns them into rclpy QoS profiles and message
classes); no ROS import here.

Recorded channels (:data:`CHANNELS`): topic (relative to the recording
node's namespace), schema name, message encoding, role (``command``,
``reading``, ``applied``, ``change``, ``state``, ``waveform``) and side. The recorder writes them in this order
(which is the order of the channel ids), the reader and the Rerun converter
find them by these names.

Services (:data:`SERVICES`): name and type of each service of the device
node.

To add a topic: an entry here (and in :data:`TOPICS`), then the node that
publishes or subscribes it. To add a recorded channel: an entry in
:data:`CHANNELS`, then the recorder code that packs its messages and the
reader code that decodes them.
"""

from __future__ import annotations

import dataclasses
import enum

import yaml

#: the two membranes (and lasers); index 0 is I, 1 is II
SIDES = ("I", "II")


@dataclasses.dataclass(frozen=True)
class Qos:
    """A topic's QoS (also the offered QoS stored with a recorded channel)."""
    reliability: str = "reliable"     # reliable | best_effort
    durability: str = "volatile"      # volatile | transient_local
    history: str = "keep_last"        # keep_last | keep_all | system_default
    depth: int = 10                   # keep_last depth (0 with system_default)

    def as_profile(self) -> dict:
        """The rosbag2 ``offered_qos_profiles`` entry (infinite deadlines, as rosbag2 writes them)."""
        infinite = {"sec": 9223372036, "nsec": 854775807}
        return {"history": self.history, "depth": int(self.depth),
                "reliability": self.reliability, "durability": self.durability,
                "deadline": dict(infinite), "lifespan": dict(infinite),
                "liveliness": "automatic", "liveliness_lease_duration": dict(infinite),
                "avoid_ros_namespace_conventions": False}

    def yaml_text(self) -> str:
        """The channel metadata value ``offered_qos_profiles`` (a YAML list)."""
        return yaml.safe_dump([self.as_profile()], sort_keys=False)


@dataclasses.dataclass(frozen=True)
class Topic:
    """One ROS topic of the device or of a node beside it."""
    name: str
    msgtype: str            # e.g. std_msgs/msg/Float64
    qos: Qos
    side: str | None = None  # I, II, or None (not per membrane)

    @property
    def side_index(self) -> int | None:
        return None if self.side is None else SIDES.index(self.side)


FLOAT64 = "std_msgs/msg/Float64"
RANGE = "sensor_msgs/msg/Range"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"

#: the readings as a sensor driver offers them (REP 2003): the system default
#: profile, reliable and volatile with the middleware's default depth, so a
#: reliable subscriber (rclpy's ``create_subscription(Range, topic, cb, 10)``)
#: and a best-effort one (sensor data QoS) both match. The node's
#: ``reading_reliability`` / ``reading_depth`` parameters change it.
READING_QOS = Qos(reliability="reliable", history="system_default", depth=0)
#: the reliabilities the node's ``reading_reliability`` parameter offers
READING_RELIABILITIES = ("reliable", "best_effort")
#: how the package's own consumers of readings subscribe (REP 2003: sensor
#: data QoS, best effort; the depth holds a catch-up burst after a stall)
READING_SUBSCRIPTION_QOS = Qos(reliability="best_effort", depth=100)
#: commands must not get lost: reliable (the default of the node's
#: ``command_reliability`` / ``command_depth`` parameters, and what the
#: package's publishers use; a best-effort subscription matches them too)
COMMAND_QOS = Qos(reliability="reliable", depth=10)
#: the reliabilities the node's ``command_reliability`` parameter offers
COMMAND_RELIABILITIES = ("reliable", "best_effort")
#: /clock, /diagnostics and the controller's outputs: rclpy's default profile
DEFAULT_QOS = Qos()
#: the voltage each membrane holds, published when it changes: a late
#: subscriber gets the current value at once (transient local, depth 1;
#: a volatile subscriber matches too)
APPLIED_QOS = Qos(reliability="reliable", durability="transient_local", depth=1)

#: voltage commands in, V (the device node subscribes; drive, controller and replay publish)
COMMANDS = tuple(Topic(f"membrane_{s}/voltage", FLOAT64, COMMAND_QOS, s) for s in SIDES)
#: waveform commands in, as a function generator is set: one Float64MultiArray
#: per setting, ``layout.dim[0].label`` naming its fields, comma-separated
#: (:data:`mcdea_sim.waveforms.FIELDS`: dc, amplitude, frequency, phase,
#: sweep_rate, sweep_to, ramp_time, start; SI units)
WAVEFORMS = tuple(Topic(f"membrane_{s}/waveform", FLOAT64_MULTI_ARRAY, COMMAND_QOS, s)
                  for s in SIDES)
JOINT_STATE = "sensor_msgs/msg/JointState"
#: what each membrane applies and from when: every change (a sample, a
#: waveform segment, a timeout's safe voltage), reliable and transient local
#: so a late subscriber gets the last ones
APPLIED_STATE_QOS = Qos(reliability="reliable", durability="transient_local", depth=10)
#: one JointState per change: ``header.stamp`` the time it took effect on the
#: readings' time base, ``header.frame_id`` the membrane (``membrane_I``),
#: ``name`` the fields of :data:`mcdea_sim.waveforms.APPLIED_STATE_FIELDS`
#: and ``position`` their values (``time`` in s of simulation time, float64:
#: exact)
APPLIED_STATES = tuple(Topic(f"membrane_{s}/applied_state", JOINT_STATE, APPLIED_STATE_QOS, s)
                       for s in SIDES)
#: laser readings out, one per sample (the device node publishes; the controller subscribes)
READINGS = tuple(Topic(f"laser_{s}/range", RANGE, READING_QOS, s) for s in SIDES)
#: the voltage each membrane holds after limits and command timeouts, V
#: (the device node publishes it when it changes)
APPLIED_VOLTAGES = tuple(Topic(f"membrane_{s}/applied_voltage", FLOAT64, APPLIED_QOS, s)
                         for s in SIDES)
#: the device node's status, about 1 Hz
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DEFAULT_QOS)
#: simulation time (device node in free run, replay node with publish_clock)
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", DEFAULT_QOS)
#: the amplitude controller's estimate of the oscillation amplitude, m
CONTROLLER_AMPLITUDE = Topic("~/amplitude", FLOAT64, DEFAULT_QOS)
#: the amplitude controller's AC amplitude command, V
CONTROLLER_AC = Topic("~/ac", FLOAT64, DEFAULT_QOS)
#: the resonance tracker's state after each update (``mcdea_resonance_node``):
#: one Float64MultiArray, one dimension labelled with its fields
#: (:data:`RESONANCE_STATE_FIELDS`: time s of simulation time, frequency Hz,
#: phase error rad, amplitude m, set-point m, AC amplitude V, locked 1 or 0)
RESONANCE_STATE = Topic("~/state", FLOAT64_MULTI_ARRAY, DEFAULT_QOS)
RESONANCE_STATE_FIELDS = ("time", "frequency", "phase_error", "amplitude", "setpoint", "ac",
                          "locked")

#: the twin node's estimates (relative: under the twin's namespace): one
#: Float64MultiArray per update, one dimension labelled with its fields
#: (:data:`twin_estimate_fields`)
TWIN_ESTIMATES = Topic("estimates", FLOAT64_MULTI_ARRAY, DEFAULT_QOS)
#: the twin's prediction of each laser's last reading of every update
#: (``range`` the mean prediction, ``variance`` the ensemble's variance of it)
TWIN_PREDICTED = tuple(Topic(f"predicted/laser_{s}/range", RANGE, READING_QOS, s) for s in SIDES)

#: the device node's applied commands (published while someone subscribes:
#: a twin), one Float64MultiArray per command taken, fields
#: :data:`DEVICE_APPLIED_FIELDS`; ``stamp_s`` is the ROS time at which the
#: voltage changed, on the readings' time base
DEVICE_APPLIED = Topic("applied_command", FLOAT64_MULTI_ARRAY, COMMAND_QOS)
DEVICE_APPLIED_FIELDS = ("side", "stamp_s", "volts_received", "volts_applied", "accepted")

TOPICS = (*COMMANDS, *WAVEFORMS, *APPLIED_STATES, *READINGS, *APPLIED_VOLTAGES, DIAGNOSTICS, CLOCK, CONTROLLER_AMPLITUDE,
          CONTROLLER_AC, RESONANCE_STATE, TWIN_ESTIMATES, *TWIN_PREDICTED, DEVICE_APPLIED)


def twin_estimate_fields(keys) -> tuple[str, ...]:
    """The fields of a twin estimates message: the update's time (stamp, s
    of ROS time), the innovations over the health window divided by their
    chi-square bound, the health level (0 OK, 1 WARN, 2 ERROR), then each
    estimated parameter's mean and standard deviation (SI)."""
    fields = ["stamp_s", "innovation_ratio", "level"]
    for key in keys:
        fields += [key, f"{key}_std"]
    return tuple(fields)

#: header frame ids of laser I and II (the node prefixes them with ``frame_prefix``)
FRAME_IDS = tuple(f"laser_{s}" for s in SIDES)
#: the device's own frame, the root of its URDF (``urdf/mcdea.urdf``): the
#: lasers' frames are fixed in it (see :mod:`mcdea_sim.sensor`)
DEVICE_FRAME = "mcdea"


@dataclasses.dataclass(frozen=True)
class Service:
    """One ROS service of the device node (name relative to the node: ``~/``)."""
    name: str
    srvtype: str            # e.g. std_srvs/srv/Trigger
    what: str


#: the device node's services
RESET = Service("~/reset", "std_srvs/srv/Trigger",
                "back to rest: both magnets at the no-voltage equilibrium, both membranes at 0 V, "
                "faults cleared; time and counters go on")
PAUSE = Service("~/pause", "std_srvs/srv/SetBool",
                "true: simulation time stops (no readings); false: it goes on, re-locked to the clock")
STEP = Service("~/step", "std_srvs/srv/Trigger",
               "while paused: advance step_ticks publish periods and publish their readings")
SERVICES = (RESET, PAUSE, STEP)


class AppliedField(enum.IntEnum):
    """Columns of an ``/mcdea/applied_command`` message (and of ``Recording.applied``)."""
    SIDE = 0              # 0 = I, 1 = II
    SIM_TIME_S = 1        # float64 sim time of the change, s
    VOLTS_RECEIVED = 2    # V
    VOLTS_APPLIED = 3     # V after clamping; NaN when refused
    ACCEPTED = 4          # 1.0 / 0.0


APPLIED_FIELDS = tuple(field.name.lower() for field in AppliedField)


@dataclasses.dataclass(frozen=True)
class Channel:
    """One channel of a recording."""
    topic: str                 # relative to the recording node's namespace, leading /
    schema: str                # schema name (ros2msg definition of this type)
    role: str                  # command | reading | applied | change | state | waveform
    side: int | None = None    # 0 = I, 1 = II
    encoding: str = "cdr"      # message encoding

    @property
    def suffix(self) -> str:
        """The topic without its leading ``/`` (matched at the end of a namespaced name)."""
        return self.topic.lstrip("/")


#: every channel the recorder writes, in channel-id order: the commands as
#: received, the readings of every sample, the applied voltage changes, and
#: (only when the scene schedules changes) the parameter changes: one
#: message per change, ``layout.dim[0].label`` the key (``device.gap``),
#: ``data = [sim_time_s, value]`` (float64 sim time, SI value), logged at
#: the time of the change; and every change each membrane applied
#: (``/mcdea/applied_state``: ``[side, *APPLIED_STATE_FIELDS]``, the
#: applied-state topics' values with the side first), which a replay
#: re-applies; the waveform commands as received (labels as sent), logged at
#: the time of receipt, which ``mcdea_replay_node`` publishes again
CHANNELS = (
    *(Channel("/" + t.name, t.msgtype, "command", t.side_index) for t in COMMANDS),
    *(Channel("/" + t.name, t.msgtype, "reading", t.side_index) for t in READINGS),
    Channel("/mcdea/applied_command", FLOAT64_MULTI_ARRAY, "applied"),
    Channel("/mcdea/parameter_change", FLOAT64_MULTI_ARRAY, "change"),
    Channel("/mcdea/applied_state", FLOAT64_MULTI_ARRAY, "state"),
    *(Channel("/" + t.name, t.msgtype, "waveform", t.side_index) for t in WAVEFORMS),
)
#: schema encoding of every channel
SCHEMA_ENCODING = "ros2msg"


def channels(role: str) -> tuple[Channel, ...]:
    """The channels of one role, by side."""
    return tuple(c for c in CHANNELS if c.role == role)


def channel_of(topic: str, schema: str) -> Channel | None:
    """The table's channel a recorded ``topic`` (any namespace) of type
    ``schema`` is, or None."""
    for c in CHANNELS:
        if (topic == c.topic or topic.endswith(c.topic)) and schema == c.schema:
            return c
    return None


READING_TOPICS = tuple(c.topic for c in channels("reading"))
COMMAND_TOPICS = tuple(c.topic for c in channels("command"))
APPLIED_TOPIC = channels("applied")[0].topic
PARAMETER_CHANGE_TOPIC = channels("change")[0].topic
APPLIED_STATE_TOPIC = channels("state")[0].topic
#: the fields of a parameter change message's data
PARAMETER_CHANGE_FIELDS = ("sim_time_s", "value")
