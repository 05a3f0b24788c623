"""Live Rerun logging of a running simulator, off the stepping thread and
out of its process.

:class:`RerunLiveSink` is a sample sink (``sink(samples)``, as the device
node's ``sample_sinks`` call it with every sample at the internal rate).
The call only appends the block to a bounded queue and returns. A small
sender thread wakes every :data:`POLL_S` seconds, joins the queued blocks
and writes their bytes to a worker process (``python -m
mcdea_sim.viz.live``), which logs them in columns with
:class:`~mcdea_sim.viz.rerun_log.RunLogger` (time series thinned to
``display_rate``, spectra, phase portrait, Poincare points) to a ``.rrd``
file and/or a viewer. The logging work (numpy, Rerun) thus never holds the
stepping process's GIL: a thread doing it would delay the stepping thread
by up to the interpreter's switch interval (5 ms) at a time. If the worker
cannot keep up, the pipe fills, the queue grows to ``max_queue_blocks`` and
then the oldest blocks are dropped and counted (:attr:`dropped_rows`); the
caller never waits.
"""

from __future__ import annotations

import atexit
import collections
import json
import os
import select
import struct
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path

import numpy as np

from ..model import SAMPLE_COLUMNS
from ..params import ConfigError
from .viewer import viewer_uri

#: queued blocks beyond this are dropped, oldest first (about 4 s of 1 kHz ticks)
MAX_QUEUE_BLOCKS = 4096
#: the sender thread wakes this often, s (fewer, larger blocks cost less per sample)
POLL_S = 0.1
#: time series shown in a live viewer: the last this many seconds
LIVE_WINDOW_S = 10.0
#: scheduling niceness added to the worker process (lower priority than the device)
WORKER_NICE = 19
#: frame header on the pipe: payload length in bytes (0: end of stream)
_HEADER = struct.Struct("<Q")
#: the worker logs the frames waiting in the pipe together, up to this many rows: one
#: Rerun chunk per series for all of them (a chunk costs about a millisecond whatever
#: its size), so a worker that fell behind catches up instead of falling further behind
COALESCE_ROWS = 20_000
#: frames further apart than this many sample periods are logged apart (a gap: dropped blocks)
GAP_PERIODS = 1.5
_END = object()
_WIDTH = len(SAMPLE_COLUMNS)


class RerunLiveSink:
    """Sample sink that logs to Rerun from a worker process.

    Parameters
    ----------
    path:
        ``.rrd`` file to write (None: none).
    url:
        Viewer to stream to: ``rerun+http://HOST:PORT/proxy`` (a running
        viewer), ``serve`` or ``serve:PORT`` (host a gRPC server on
        127.0.0.1 for viewers to connect to); None: none.
    display_rate:
        Largest rate of the logged time series, Hz (spectra use every
        sample); None logs every sample.
    max_queue_blocks:
        Queue bound in blocks (sink calls).
    start:
        Start the sender thread now (False: call :meth:`start`; until then
        blocks only queue up).
    time_window_s:
        The viewer's time series show this many seconds behind the cursor.
    """

    def __init__(self, path: str | Path | None = None, url: str | None = None,
                 display_rate: float | None = 1000.0, max_queue_blocks: int = MAX_QUEUE_BLOCKS,
                 start: bool = True, time_window_s: float | None = LIVE_WINDOW_S,
                 recording_id: str | None = None, **logger_options) -> None:
        if max_queue_blocks < 1:
            raise ConfigError(f"max_queue_blocks = {max_queue_blocks!r}: must be at least 1")
        if path is None and not url:
            raise ConfigError("rerun live view: give rerun_path (a .rrd file) or rerun_url")
        if path is not None and Path(path).suffix != ".rrd":
            raise ConfigError(f"rerun_path = {str(path)!r}: the file must end in .rrd")
        if display_rate is not None and not display_rate > 0:
            raise ConfigError(f"display_rate = {display_rate!r}: must be positive (Hz) or None")
        #: address a viewer opens (``rerun URI``), None without url
        self.viewer_uri = viewer_uri(url) if url else None
        self._config = {"path": None if path is None else str(path), "url": url or None,
                        "display_rate": display_rate, "time_window_s": time_window_s,
                        "recording_id": recording_id, "logger_options": logger_options}
        self.max_queue_blocks = int(max_queue_blocks)
        self._queue: collections.deque[np.ndarray] = collections.deque()
        self.dropped_rows = 0
        self.dropped_blocks = 0
        self.rows_sent = 0
        self.errors = 0
        self.last_error: str | None = None
        self._worker_stats: dict = {}
        self._ready = threading.Event()
        self._proc: subprocess.Popen | None = None
        self._stats_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rerun-live-sender", daemon=True)
        self._closed = False
        #: whether close() could lift the worker out of SCHED_IDLE for its flush
        self.worker_lifted = False
        atexit.register(_close_at_exit, weakref.ref(self))
        if start:
            self.start()

    # ---- the stepping thread's side: O(1), never blocks -------------------------
    def __call__(self, samples) -> None:
        """Queue a block of samples (:class:`~mcdea_sim.simulator.Samples` or
        rows [n, 7]); drops the oldest queued block when full."""
        data = samples.data if hasattr(samples, "data") else samples
        if len(data) == 0 or self._closed:
            return
        queue = self._queue
        if len(queue) >= self.max_queue_blocks:
            try:
                old = queue.popleft()
            except IndexError:
                pass
            else:
                self.dropped_rows += len(old)
                self.dropped_blocks += 1
        queue.append(data)

    # ---- sender thread and worker process ---------------------------------------
    def start(self) -> None:
        """Start the worker process and the sender thread."""
        if self._proc is None:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "mcdea_sim.viz.live", json.dumps(self._config)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
            self._stats_thread = threading.Thread(target=self._read_stats, name="rerun-live-stats",
                                                  daemon=True)
            self._stats_thread.start()
        if not self._thread.is_alive() and not self._stop.is_set():
            self._thread.start()

    def _drain(self) -> list[np.ndarray]:
        blocks = []
        queue = self._queue
        while queue:
            try:
                blocks.append(queue.popleft())
            except IndexError:
                break
        return blocks

    def _send(self, blocks: list[np.ndarray]) -> bool:
        data = np.ascontiguousarray(np.concatenate(blocks), dtype="<f8")
        try:
            self._proc.stdin.write(_HEADER.pack(data.nbytes))
            self._proc.stdin.write(memoryview(data).cast("B"))
        except (BrokenPipeError, OSError, ValueError) as exc:
            self.errors += 1
            self.last_error = f"worker process gone: {type(exc).__name__}: {exc}"
            return False
        self.rows_sent += len(data)
        return True

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            blocks = self._drain()
            if blocks:
                if not self._send(blocks):
                    return
            elif stopping:
                return
            else:
                self._stop.wait(POLL_S)

    def _read_stats(self) -> None:
        for line in self._proc.stdout:
            try:
                self._worker_stats = json.loads(line)
            except ValueError:
                continue
            self._ready.set()

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """Wait until the worker process has opened the recording (its start-up,
        importing Rerun, takes a second or two of CPU)."""
        return self._ready.wait(timeout_s)

    def stats(self) -> dict:
        """Counters: rows queued, sent, logged (by the worker) and dropped,
        errors, CPU time of the worker's logging."""
        worker = self._worker_stats
        return {"queued_blocks": len(self._queue), "rows_sent": self.rows_sent,
                "rows_seen": worker.get("rows_seen", 0), "rows_logged": worker.get("rows_logged", 0),
                "dropped_rows": self.dropped_rows, "dropped_blocks": self.dropped_blocks,
                "errors": self.errors + worker.get("errors", 0),
                "last_error": worker.get("last_error") or self.last_error,
                "busy_s": worker.get("busy_s", 0.0)}

    def close(self, timeout_s: float = 60.0) -> None:
        """Send what is queued, end the stream, wait for the worker to flush
        and close the recording."""
        if self._closed:
            return
        self._closed = True
        if self._proc is None:
            self.start()
        # the device no longer runs: the worker may have a core now. Under
        # SCHED_IDLE on a machine with no idle core it would never get one (nor
        # read the pipe the sender thread is writing into); leaving SCHED_IDLE
        # needs CAP_SYS_NICE (or an RLIMIT_NICE that allows it), so where that
        # is refused the worker stays as it was
        self.worker_lifted = _lift(self._proc.pid)
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        blocks = self._drain()          # queued while the thread was not running
        if blocks:
            self._send(blocks)
        try:
            self._proc.stdin.write(_HEADER.pack(0))
            self._proc.stdin.close()
        except (BrokenPipeError, OSError, ValueError):
            pass
        try:
            code = self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            code = self._proc.wait()
        self._stats_thread.join(1.0)    # it ends at the worker's last line (end of its stdout)
        if code != 0:
            self.errors += 1
            self.last_error = f"worker process exited with code {code}"


def _lift(pid: int) -> bool:
    """Every thread of process ``pid`` back to the normal policy at nice 0;
    False where the system refuses (no privilege) or the process is gone."""
    try:
        threads = [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return False
    for tid in threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            os.setpriority(os.PRIO_PROCESS, tid, 0)
        except ProcessLookupError:
            continue    # a thread that ended meanwhile
        except (AttributeError, OSError):
            return False
    return bool(threads)


def _close_at_exit(ref: weakref.ref) -> None:
    sink = ref()
    if sink is not None:
        sink.close(timeout_s=10.0)


class _Frames:
    """Frames from the sender on a pipe: :meth:`next` returns a payload,
    ``_END`` at the end of the stream (or when the parent is gone), or None
    when ``block`` is false and no whole frame is waiting."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.buffer = bytearray()
        self.eof = False

    def _whole(self) -> bytes | object | None:
        if len(self.buffer) < _HEADER.size:
            return _END if self.eof else None
        (size,) = _HEADER.unpack_from(self.buffer)
        if size == 0:
            return _END
        if len(self.buffer) < _HEADER.size + size:
            return _END if self.eof else None
        payload = bytes(self.buffer[_HEADER.size:_HEADER.size + size])
        del self.buffer[:_HEADER.size + size]
        return payload

    def next(self, block: bool = True):
        while True:
            frame = self._whole()
            if frame is not None:
                return frame
            if not block and not select.select([self.fd], [], [], 0)[0]:
                return None
            chunk = os.read(self.fd, 1 << 20)
            if not chunk:
                self.eof = True
            self.buffer += chunk


def _rows(payload: bytes) -> np.ndarray:
    return np.frombuffer(payload, dtype="<f8").reshape(-1, _WIDTH)


def _follows(previous: np.ndarray, rows: np.ndarray) -> bool:
    """Whether ``rows`` continue ``previous`` without a gap."""
    if len(previous) < 2 or not len(rows):
        return False
    period = float(previous[-1, 0] - previous[-2, 0])
    return 0 < rows[0, 0] - previous[-1, 0] <= GAP_PERIODS * period


def _worker_main(config_json: str) -> int:
    """The worker process: frames of sample rows on stdin, stats lines on stdout."""
    from . import rerun_log
    config = json.loads(config_json)
    # the device loop comes first when the CPU is short: SCHED_IDLE (run only
    # on a core nobody else wants; lowering a policy needs no privilege), and
    # the lowest niceness where that is not available
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.nice(WORKER_NICE)
    except OSError:
        pass
    # no chunk manifest at the end of the file: the sink would hold one entry per chunk
    # for as long as the node runs (memory growing with the length of the run)
    rec = rerun_log.open_recording(config["path"], config["url"], time_window_s=config["time_window_s"],
                                   recording_id=config["recording_id"], write_footer=False)
    logger = rerun_log.RunLogger(rec, display_rate=config["display_rate"], **config["logger_options"])
    rerun_log.log_notes(rec, f"# Live view\n\nSamples as the simulator makes them, time series thinned to "
                             f"{config['display_rate']} Hz, the last {config['time_window_s']} s shown.\n\n"
                             f"Units: displacement mm, voltage kV, velocity m/s, frequency Hz, time s.\n")
    frames = _Frames(sys.stdin.fileno())
    stats = {"rows_seen": 0, "rows_logged": 0, "errors": 0, "last_error": None, "busy_s": 0.0}
    print(json.dumps(stats), flush=True)     # ready
    last_report = time.monotonic()
    waiting = None
    while True:
        frame = waiting if waiting is not None else frames.next()
        waiting = None
        if frame is _END:
            break                        # the end, or the parent died: keep what was logged
        blocks = [_rows(frame)]
        count = len(blocks[0])
        while count < COALESCE_ROWS:     # what else is waiting, if it follows on
            more = frames.next(block=False)
            if more is None:
                break
            if more is _END or not _follows(blocks[-1], _rows(more)):
                waiting = more
                break
            blocks.append(_rows(more))
            count += len(blocks[-1])
        began = time.process_time()      # CPU of the worker, Rerun's own threads included
        try:
            logger.feed(np.concatenate(blocks) if len(blocks) > 1 else blocks[0])
        except Exception as exc:  # noqa: BLE001 -- one bad block must not end the live view
            stats["errors"] += 1
            stats["last_error"] = f"{type(exc).__name__}: {exc}"
        stats["busy_s"] += time.process_time() - began
        stats.update(rows_seen=logger.rows_seen, rows_logged=logger.rows_logged)
        now = time.monotonic()
        if now - last_report > 0.2:
            print(json.dumps(stats), flush=True)
            last_report = now
    rerun_log.close_recording(rec)
    print(json.dumps(stats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_worker_main(sys.argv[1]))
