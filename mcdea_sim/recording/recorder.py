"""The recorder: a sink for every simulator sample and every voltage command.

What a recording holds: the channels of :data:`mcdea_sim.interface.CHANNELS`
(ROS 2 MCAP; topic names relative to the node's namespace, default ``/``),
written in that order; log time = sim time + ``log_time_offset_ns`` (0
offline; a node's: the ROS time of sim time 0, see ``log_time_origin``) of
the receipt (commands), the sample (readings) or the change (applied).

The voltage topics hold the commands as received, the laser topics a
reading for *every* sample at the simulator's sample rate (the node's
internal rate, not its publish rate), computed by
:func:`mcdea_sim.sensor.displacement_to_range` without noise. Each
``/mcdea/applied_command`` message is ``[side, sim_time_s, volts_received,
volts_applied, accepted]`` (side 0 = I, 1 = II; accepted 1/0) with the
float64 sim time at which the simulator changed the voltage: a time in
integer ns is not exact enough to re-drive the integrator bit for bit.
When the scene schedules parameter changes (:mod:`mcdea_sim.changes`), each
change the simulator applies is a ``/mcdea/parameter_change`` message
(``layout.dim[0].label`` the key, ``data = [sim_time_s, value]``), written
between the readings before and after it; replay re-applies them from the
recorded scene.
A Metadata record ``mcdea_sim`` holds the resolved scene YAML, the
integrator, the sensor, the sample period and the initial state, so
:mod:`mcdea_sim.recording.replay` can re-simulate.

Threading: the sinks only copy the sample columns and put them on a queue;
a background thread converts, packs and writes, closing a chunk at least
every ``flush_interval`` seconds of wall time, so a crash loses at most
about that much. The stepping loop never waits on the disk. If the writer
falls more than ``max_backlog`` samples behind, new samples are dropped and
counted (:attr:`Recorder.dropped_samples`), never blocking the caller
(unless ``wait_when_behind``: an offline run). A write error (disk full)
stops the recording, never the caller; :meth:`Recorder.close` then cuts
the file back to its last complete chunk and finishes it there.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from ..interface import APPLIED_FIELDS, CHANNELS, FRAME_IDS, SCHEMA_ENCODING, Qos
from ..sensor import LaserParams, displacement_to_range
from ..waveforms import APPLIED_STATE_FIELDS
from . import bag, cdr
from .bag import RecordingError
from .mcap_writer import McapWriter

METADATA_NAME = "mcdea_sim"
FORMAT = "mcdea_sim.recording/1"

#: wall-clock seconds between chunk writes (the most a crash can lose, plus the queue)
FLUSH_INTERVAL = 0.5
#: samples the writer may fall behind before new ones are dropped (10 s at 40 kHz)
MAX_BACKLOG = 400_000
#: samples packed in one batch at most (bounds the writer's working memory)
BATCH_SAMPLES = 50_000
#: the writer thread looks at its queue this often, s
POLL_INTERVAL = 0.02
#: a caller waiting for the writer (wait_when_behind) looks again this often, s
WAIT_STEP = 0.002

_STOP = object()
DEFAULT_QOS = Qos()   # reliable, volatile, keep_last 10
_APPLIED = cdr.MultiArrayPacker(",".join(APPLIED_FIELDS), len(APPLIED_FIELDS))
#: the fields of an ``/mcdea/applied_state`` message: the side, then the applied state's
STATE_FIELDS = ("side", *APPLIED_STATE_FIELDS)
_STATE = cdr.MultiArrayPacker(",".join(STATE_FIELDS), len(STATE_FIELDS))


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.strerror} ({type(exc).__name__} {exc.errno})"
    return f"{type(exc).__name__}: {exc}"


def applied_packer() -> cdr.MultiArrayPacker:
    """Packer of ``/mcdea/applied_command`` messages."""
    return _APPLIED


def state_packer() -> cdr.MultiArrayPacker:
    """Packer of ``/mcdea/applied_state`` messages."""
    return _STATE


def _floats(values) -> str:
    return yaml.safe_dump([float(v) for v in values], default_flow_style=True).strip()


def _params_yaml(params) -> str:
    data = {k: v for k, v in dataclasses.asdict(params).items() if v is not None}
    return yaml.safe_dump(data, sort_keys=False)


class Recorder:
    """Record a simulator's samples and commands to a ROS 2 MCAP bag.

    Parameters
    ----------
    path:
        ``NAME.mcap`` (bare MCAP file) or a bag directory to create
        (``NAME/NAME_0.mcap`` and ``metadata.yaml``); see :mod:`.bag`.
    scene:
        The scene being simulated (its resolved YAML is embedded).
    sim:
        The simulator, before its first step: sample period, integrator,
        initial state and time are taken from it.
    sensor:
        Laser model of the readings (default: ``scene.sensor``).
    namespace:
        Prefix of the topic names (the node's namespace), e.g. ``/mcdea``.
    frame_ids:
        Header frame ids of laser I and II.
    reading_qos, command_qos:
        Offered QoS stored per channel (what ``ros2 bag play`` publishes with).
    compression:
        Chunk compression: ``zstd`` (default), ``lz4`` or ``none``.
    flush_interval:
        Wall seconds between chunk writes at most, s.
    fsync:
        Also ``fsync`` after each chunk (survives power loss, not only a crash).
    background:
        Write from a background thread (default); ``False`` writes inline.
    source:
        Free text stored in the metadata (``offline`` or ``node``).
    stamp_origin:
        ``None`` (header stamp = sample sim time) or a callable returning
        the ROS time (int ns) of sim time 0, as the node stamps its readings
        (``origin + t``).
    log_time_origin:
        ``None`` (log time = sim time, offline) or a callable returning the
        ROS time (int ns) to log sim time 0 at, or ``None`` while it is not
        known yet (a node waiting for ``/clock``): its first value is the
        recording's ``log_time_offset_ns``, every log time is that plus the
        sim time (so ``ros2 bag info`` shows the real date), and the
        ``mcdea_sim`` metadata record is written then.
    wait_when_behind:
        When the writer is ``max_backlog`` samples behind, wait for it
        instead of dropping samples (an offline run: nothing is lost; a
        real-time caller must not wait).
    on_error:
        Called once, from the writer thread, with a one-line message when
        writing fails (disk full): the recording stops, the caller goes on.
    """

    def __init__(self, path: str | Path, scene, sim, sensor: LaserParams | None = None, *,
                 namespace: str = "", frame_ids: Sequence[str] = FRAME_IDS,
                 reading_qos: Qos = DEFAULT_QOS, command_qos: Qos = DEFAULT_QOS,
                 compression: str = "zstd", flush_interval: float = FLUSH_INTERVAL,
                 fsync: bool = False, background: bool = True, max_backlog: int = MAX_BACKLOG,
                 source: str = "offline", stamp_origin=None, log_time_origin=None,
                 on_error=None, wait_when_behind: bool = False) -> None:
        self.mcap_path, self.bag_dir = bag.layout(path)
        if self.bag_dir is not None:
            if self.bag_dir.exists() and (not self.bag_dir.is_dir() or any(self.bag_dir.iterdir())):
                raise RecordingError(f"record path {self.bag_dir}: exists and is not an empty "
                                     "directory; choose a new bag name (or NAME.mcap for one file)")
            self.bag_dir.mkdir(parents=True, exist_ok=True)
        if not (flush_interval > 0):
            raise RecordingError(f"flush_interval = {flush_interval!r}: must be positive (s)")
        try:
            self._file = open(self.mcap_path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"record path {self.mcap_path}: cannot create: {exc}") from exc
        self.sensor = sensor if sensor is not None else scene.sensor
        self.flush_interval = float(flush_interval)
        self.fsync = fsync
        self.max_backlog = int(max_backlog)
        self.wait_when_behind = bool(wait_when_behind)
        self.stamp_origin = stamp_origin
        prefix = "/" + namespace.strip("/") if namespace.strip("/") else ""
        # the offered QoS of each role's channels: the applied changes go with the commands
        qos_of = {"reading": reading_qos, "command": command_qos, "applied": command_qos,
                  "change": command_qos, "state": command_qos, "waveform": command_qos}
        #: the simulator whose parameter changes are recorded (None: it schedules none)
        self._sim = sim if getattr(sim, "schedule", None) else None
        self._changes_submitted = 0
        self._change_packers: dict[str, cdr.MultiArrayPacker] = {}
        self.changes_written = 0
        self._writer = McapWriter(self._file, profile="ros2", library="mcdea_sim recorder",
                                  compression=compression)
        w = self._writer
        schemas = {t: w.add_schema(t, SCHEMA_ENCODING, cdr.DEFINITIONS[t].encode())
                   for t in dict.fromkeys(c.schema for c in CHANNELS)}
        self._topic_list: list[tuple[str, str, Qos, int]] = []
        #: channel ids by role, per side (the applied role has one channel)
        self._channel_ids: dict[str, list[int]] = {}
        for c in CHANNELS:   # in the table's order: the channel ids follow it
            if c.role == "change" and self._sim is None:
                continue
            qos = qos_of[c.role]
            cid = w.add_channel(prefix + c.topic, c.encoding, schemas[c.schema],
                                {"offered_qos_profiles": qos.yaml_text(),
                                 "topic_type_hash": cdr.TYPE_HASHES[c.schema]})
            self._topic_list.append((prefix + c.topic, c.schema, qos, cid))
            self._channel_ids.setdefault(c.role, []).append(cid)
        self._cmd_ch = self._channel_ids["command"]
        self._read_ch = self._channel_ids["reading"]
        (self._applied_ch,) = self._channel_ids["applied"]
        self._change_ch = self._channel_ids.get("change", [None])[0]
        (self._state_ch,) = self._channel_ids["state"]
        self._waveform_ch = self._channel_ids["waveform"]
        #: packers of waveform commands by their labels (a command names the fields it sets)
        self._waveform_packers: dict[str, cdr.MultiArrayPacker] = {}
        self._templates = [cdr.range_template(fid, self.sensor.field_of_view,
                                              self.sensor.min_range, self.sensor.max_range)
                           for fid in frame_ids]
        self.info = {
            "format": FORMAT,
            "source": source,
            "scene_name": scene.name,
            "scene_yaml": yaml.safe_dump(dict(scene.source), sort_keys=False),
            "integrator_yaml": _params_yaml(sim.spec),
            "integrator": sim.spec.label(),
            "sensor_yaml": _params_yaml(self.sensor),
            "sample_period_s": repr(float(sim.sample_period)),
            "internal_rate_hz": repr(1.0 / sim.sample_period) if sim.sample_period > 0 else "0",
            "initial_time_s": repr(float(sim.t)),
            "initial_state": _floats(sim.y),
            "frame_ids": ",".join(frame_ids),
            "readings": "noise-free, every sample (sensor.noise_std is not applied)",
            "applied_command_fields": ",".join(APPLIED_FIELDS),
            "applied_state_fields": ",".join(STATE_FIELDS),
        }
        self._log_origin = log_time_origin
        self.on_error = on_error
        self.log_offset: int | None = None
        if log_time_origin is None:
            self._start_log(0)
        self._file.flush()
        self.samples_written = 0
        self.commands_written = 0
        self.states_written = 0
        # dropped samples, counted by the thread that drops them (each counter
        # has one writer: ``+=`` from two threads can lose an update)
        self._dropped_by_caller = 0   # backlog full or recording stopped (caller thread)
        self._dropped_by_writer = 0   # queued when the writing failed (writer thread)
        self.dropped_commands = 0
        self.chunks_written = 0
        self.max_backlog_seen = 0
        self.error: BaseException | None = None
        self.error_reported = False   # for the owner: log the error once
        self._put = 0          # samples queued (caller thread only)
        self._done = 0         # samples taken off the queue (writer thread only)
        self._closed = False
        self._last_flush = time.monotonic()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = threading.Event()    # set by close(): no more waiting
        self._thread = None
        if background:
            self._thread = threading.Thread(target=self._run, name="mcdea-recorder", daemon=True)
            self._thread.start()

    # ---- sinks (called from the stepping loop) --------------------------------
    def on_samples(self, samples) -> None:
        """Sample sink: record readings of every row of ``samples`` (and the
        parameter changes the simulator applied among them, in time order)."""
        data, valid = samples.data, np.asarray(samples.valid, dtype=bool)
        start = 0
        if self._sim is not None and len(data):
            times = data[:, 0]
            pending = self._sim.parameter_changes
            while (self._changes_submitted < len(pending)
                   and pending[self._changes_submitted].time <= times[-1]):
                change = pending[self._changes_submitted]
                cut = int(np.searchsorted(times, change.time, side="right"))
                self._on_batches(data[start:cut], valid[start:cut])
                self._submit_change(change)
                start = max(start, cut)
        self._on_batches(data[start:], valid[start:])

    def _on_batches(self, data: np.ndarray, valid: np.ndarray) -> None:
        for lo in range(0, len(data), BATCH_SAMPLES):   # bounds the writer's working memory
            self._on_rows(data[lo:lo + BATCH_SAMPLES], valid[lo:lo + BATCH_SAMPLES])

    def _submit_change(self, change) -> None:
        self._changes_submitted += 1
        if not self._closed:
            self._submit(("p", float(change.time), change.key, float(change.value)))

    def _on_rows(self, data: np.ndarray, valid: np.ndarray) -> None:
        n = len(data)
        if n == 0 or self._closed:
            return
        while (self.wait_when_behind and self.error is None and self._thread is not None
               and self._thread.is_alive() and self._put - self._done + n > self.max_backlog):
            time.sleep(WAIT_STEP)
        if self.error is not None or self._put - self._done + n > self.max_backlog:
            self._dropped_by_caller += n
            return
        origin = 0 if self.stamp_origin is None else int(self.stamp_origin() or 0)
        item = ("s", data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy(), valid.copy(), origin)
        self._put += n
        self.max_backlog_seen = max(self.max_backlog_seen, self._put - self._done)
        self._submit(item)

    def on_command(self, side: int, sim_time: float, volts_received: float,
                   volts_applied: float | None, accepted: bool) -> None:
        """Command sink: a voltage command for membrane ``side`` received at
        ``sim_time`` (s); ``volts_applied`` is what the simulator holds from
        ``sim_time`` on (after clamping) when ``accepted`` (``None``/NaN when
        refused)."""
        if self._closed:
            return
        applied = math.nan if volts_applied is None else float(volts_applied)
        self._submit(("c", int(side), float(sim_time), float(volts_received), applied,
                      bool(accepted)))

    def on_applied_state(self, side: int, values) -> None:
        """Applied-state sink: membrane ``side`` took the change ``values``
        (:data:`mcdea_sim.waveforms.APPLIED_STATE_FIELDS`) at ``values[1]`` s."""
        if self._closed:
            return
        self._submit(("a", int(side), tuple(float(v) for v in values)))

    def on_waveform(self, side: int, sim_time: float, labels: str, values) -> None:
        """Waveform-command sink: a command for membrane ``side`` received at
        ``sim_time`` (s), as sent (``labels`` the message's
        ``layout.dim[0].label``), refused ones too."""
        if self._closed:
            return
        self._submit(("w", int(side), float(sim_time), str(labels), tuple(float(v) for v in values)))

    def _submit(self, item) -> None:
        if self._thread is None:
            try:
                self._resolve_log_offset(final=True)
                self._handle([item])
                self._maybe_flush()
            except OSError as exc:
                self._failed(exc)
        else:
            self._queue.put(item)

    # ---- writer side ----------------------------------------------------------
    def _start_log(self, offset: int) -> None:
        """Fix the log-time offset and write the ``mcdea_sim`` metadata record."""
        self.log_offset = int(offset)
        self.info["log_time_offset_ns"] = str(self.log_offset)
        self.info["log_time"] = ("sim time" if self._log_origin is None else
                                 "sim time + log_time_offset_ns (ROS time of sim time 0)")
        self.info[bag.CRC_KEY] = bag.metadata_crc(self.info)
        self._writer.add_metadata(METADATA_NAME, self.info)

    def _resolve_log_offset(self, final: bool) -> bool:
        """Whether the log-time offset is known (``final``: use 0 if it never was)."""
        if self.log_offset is None:
            origin = self._log_origin()
            if origin is None and not final:
                return False
            self._start_log(0 if origin is None else origin)
        return True

    def _run(self) -> None:
        # Poll rather than block on every item: one wake-up per POLL_INTERVAL
        # instead of one per tick keeps the GIL hand-overs (and the cost to
        # the stepping loop) small.
        while True:
            if self.log_offset is None and self.error is None:
                try:
                    if not self._resolve_log_offset(final=self._closed):
                        self._wake.wait(POLL_INTERVAL)
                        continue
                except BaseException as exc:  # noqa: BLE001 - a write error, kept for close()
                    self._failed(exc)
            items, count, stop = [], 0, False
            while count < BATCH_SAMPLES:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is _STOP:
                    stop = True
                    break
                items.append(item)
                if item[0] == "s":
                    count += len(item[1])
            try:
                if items:
                    self._handle(items)
                self._maybe_flush()
            except BaseException as exc:  # noqa: BLE001 - kept for close(); the sim goes on
                self._failed(exc)
                for item in items:
                    if item[0] == "s":
                        self._dropped_by_writer += len(item[1])
                        self._done += len(item[1])
            if stop:
                return
            if count < BATCH_SAMPLES:
                self._wake.wait(POLL_INTERVAL)

    def _failed(self, exc: BaseException) -> None:
        """The first write error: recording stops (the caller goes on)."""
        if self.error is None:
            self.error = exc
            if self.on_error is not None:
                self.on_error(f"recording {self.mcap_path}: writing failed ({_describe(exc)}); "
                              "recording stopped, samples from now on are dropped and counted")

    def _handle(self, items) -> None:
        batch = [it for it in items if it[0] == "s"]
        for it in items:
            if it[0] == "c":
                if self.error is None:
                    self._write_command(*it[1:])
                else:
                    self.dropped_commands += 1
            elif it[0] == "p" and self.error is None:
                self._write_change(*it[1:])
            elif it[0] == "a" and self.error is None:
                self._write_state(*it[1:])
            elif it[0] == "w" and self.error is None:
                self._write_waveform(*it[1:])
        if batch:
            t = np.concatenate([b[1] for b in batch])
            d = (np.concatenate([b[2] for b in batch]), np.concatenate([b[3] for b in batch]))
            valid = np.concatenate([b[4] for b in batch])
            origins = np.concatenate([np.full(len(b[1]), b[5], dtype=np.int64) for b in batch])
            if self.error is None:
                self._write_samples(t, d, valid, origins)
            else:
                self._dropped_by_writer += len(t)
            self._done += len(t)

    def _write_samples(self, t: np.ndarray, d, valid: np.ndarray, origins: np.ndarray) -> None:
        ns = cdr.seconds_to_ns(t)
        payloads = [cdr.range_payloads(self._templates[side], ns + origins,
                                       displacement_to_range(d[side], side, self.sensor, valid))
                    for side in (0, 1)]
        self._writer.add_interleaved(self._read_ch, ns + self.log_offset, payloads)
        self.samples_written += len(t)

    def _write_command(self, side: int, sim_time: float, received: float, applied: float,
                       accepted: bool) -> None:
        if side not in (0, 1):
            return
        ns = (cdr.seconds_to_ns(sim_time) if math.isfinite(sim_time) else 0) + self.log_offset
        self._writer.add_message(self._cmd_ch[side], ns, cdr.pack_float64(received))
        self._writer.add_message(self._applied_ch, ns, _APPLIED.pack(
            (side, sim_time, received, applied, 1.0 if accepted else 0.0)))
        self.commands_written += 1

    def _write_state(self, side: int, values: tuple) -> None:
        sim_time = values[1]
        ns = (cdr.seconds_to_ns(sim_time) if math.isfinite(sim_time) else 0) + self.log_offset
        self._writer.add_message(self._state_ch, ns, _STATE.pack((float(side), *values)))
        self.states_written += 1

    def _write_waveform(self, side: int, sim_time: float, labels: str, values: tuple) -> None:
        if side not in (0, 1):
            return
        key = f"{labels}/{len(values)}"
        packer = self._waveform_packers.get(key)
        if packer is None:
            packer = self._waveform_packers[key] = cdr.MultiArrayPacker(labels, len(values))
        ns = (cdr.seconds_to_ns(sim_time) if math.isfinite(sim_time) else 0) + self.log_offset
        self._writer.add_message(self._waveform_ch[side], ns, packer.pack(values))
        self.commands_written += 1

    def _write_change(self, sim_time: float, key: str, value: float) -> None:
        packer = self._change_packers.get(key)
        if packer is None:
            packer = self._change_packers[key] = cdr.MultiArrayPacker(key, 2)
        ns = cdr.seconds_to_ns(sim_time) + self.log_offset
        self._writer.add_message(self._change_ch, ns, packer.pack((sim_time, value)))
        self.changes_written += 1

    def _maybe_flush(self, force: bool = False) -> None:
        if self.error is not None:   # nothing more is written after a write error
            return
        now = time.monotonic()
        if force or now - self._last_flush >= self.flush_interval:
            if self._writer.pending_bytes:
                self._writer.flush_chunk()
                if self.fsync:
                    import os
                    os.fsync(self._file.fileno())
            self.chunks_written = self._writer.chunk_count
            self._last_flush = now

    @property
    def dropped_samples(self) -> int:
        """Samples not recorded: the writer was ``max_backlog`` behind, or writing failed."""
        return self._dropped_by_caller + self._dropped_by_writer

    @property
    def backlog(self) -> int:
        """Samples queued but not yet written."""
        return self._put - self._done

    # ---- end ------------------------------------------------------------------
    def close(self) -> None:
        """Write everything queued, the summary and (for a bag directory)
        ``metadata.yaml``. After a write error (disk full), the file is cut
        back to its last complete chunk and closed properly if there is room
        for the summary, else left for ``mcdea-sim recover``; either way a
        :class:`RecordingError` says which."""
        if self._closed:
            return
        if self._sim is not None:   # changes after the last sample written
            for change in self._sim.parameter_changes[self._changes_submitted:]:
                self._submit_change(change)
        self._closed = True
        if self._thread is not None:
            self._queue.put(_STOP)
            self._wake.set()
            self._thread.join()
        try:
            if self.error is None:
                self._finish(self._writer)
        except OSError as exc:
            self._failed(exc)
        finally:
            try:
                self._file.close()
            except OSError as exc:   # buffered bytes that no longer fit
                self._failed(exc)
        if self.error is None:
            return
        closed = self._salvage()
        kept = self._writer.channel_counts.get(self._read_ch[0], 0)
        state = ("closed with what was written" if closed else
                 "left truncated; recover the readable part with: mcdea-sim recover "
                 f"{self.bag_dir or self.mcap_path} RECOVERED.mcap")
        raise RecordingError(f"recording {self.mcap_path}: writing failed ({_describe(self.error)}); "
                             f"{kept} samples kept, {self.dropped_samples} dropped; the file is "
                             + state)

    def _finish(self, w: McapWriter) -> None:
        w.flush_chunk()
        meta = self.bag_metadata()
        w.add_metadata("rosbag2", {"serialized_metadata": bag.dump_metadata(meta)})
        w.finish()
        if self.bag_dir is not None:
            (self.bag_dir / "metadata.yaml").write_text(bag.dump_metadata(meta))

    def _salvage(self) -> bool:
        """Cut the file back to its last complete record and finish it there;
        whether that worked."""
        try:
            with open(self.mcap_path, "r+b") as f:
                f.truncate(self._writer.good_end)
                f.seek(self._writer.good_end)
                self._writer.rollback(f)
                if self.log_offset is None:
                    self._start_log(0)
                self._finish(self._writer)
            return True
        except OSError:
            try:   # leave the complete records only, for recover
                with open(self.mcap_path, "r+b") as f:
                    f.truncate(self._writer.good_end)
            except OSError:
                pass
            return False

    def bag_metadata(self) -> dict:
        w = self._writer
        topics = [{"name": name, "type": msgtype, "qos": qos, "type_hash": cdr.TYPE_HASHES[msgtype],
                   "count": w.channel_counts[cid]} for name, msgtype, qos, cid in self._topic_list]
        return bag.bag_metadata(self.mcap_path.name, topics, w.message_start or 0,
                                w.message_end or 0, w.message_count,
                                {"generator": "mcdea_sim", "scene": self.info["scene_name"]})

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def stats(self) -> dict:
        return {"samples_written": self.samples_written, "commands_written": self.commands_written,
                "states_written": self.states_written,
                **({"changes_written": self.changes_written} if self._sim is not None else {}),
                "dropped_samples": self.dropped_samples, "dropped_commands": self.dropped_commands,
                "write_error": "" if self.error is None else _describe(self.error), "chunks": self._writer.chunk_count,
                "max_backlog_samples": self.max_backlog_seen}
