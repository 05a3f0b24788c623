"""Live Rerun logging of a running simulator, off the stepping thread.

:class:`RerunLiveSink` is a sample sink (``sink(samples)``, as the device
node's ``sample_sinks`` call it with every sample at the internal rate).
The call only appends the block to a bounded queue and returns; a
background thread takes the queued blocks, logs them in columns with
:class:`~mcdea_sim.viz.rerun_log.RunLogger` (time series thinned to
``display_rate``, spectra, phase portrait, Poincare points) and Rerun's own
batcher sends them to a ``.rrd`` file and/or a viewer. If the thread cannot
keep up, the oldest queued blocks are dropped and counted
(:attr:`RerunLiveSink.dropped_rows`); the caller never waits.
"""

from __future__ import annotations

import atexit
import collections
import threading
import time
import weakref
from pathlib import Path

import numpy as np

from ..params import ConfigError
from . import rerun_log

#: queued blocks beyond this are dropped, oldest first (about 4 s of 1 kHz ticks)
MAX_QUEUE_BLOCKS = 4096
#: the logging thread wakes this often, s (fewer, larger blocks cost less per sample)
POLL_S = 0.1
#: time series shown in a live viewer: the last this many seconds
LIVE_WINDOW_S = 10.0


class RerunLiveSink:
    """Sample sink that logs to Rerun from its own thread.

    Parameters
    ----------
    path:
        ``.rrd`` file to write (None: none).
    url:
        Viewer to stream to: ``rerun+http://HOST:PORT/proxy`` (a running
        viewer), ``serve`` or ``serve:PORT`` (host a gRPC server on
        127.0.0.1 for viewers to connect to); None: none.
    display_rate:
        Largest rate of the logged time series, Hz (spectra use every sample).
    max_queue_blocks:
        Queue bound in blocks (sink calls).
    start:
        Start the logging thread now (False: call :meth:`start`).
    """

    def __init__(self, path: str | Path | None = None, url: str | None = None,
                 display_rate: float = 1000.0, max_queue_blocks: int = MAX_QUEUE_BLOCKS,
                 start: bool = True, time_window_s: float | None = LIVE_WINDOW_S,
                 recording_id: str | None = None, **logger_options) -> None:
        if max_queue_blocks < 1:
            raise ConfigError(f"max_queue_blocks = {max_queue_blocks!r}: must be at least 1")
        sinks: list = []
        self.rec = rerun_log.open_recording(path, url, time_window_s=time_window_s,
                                            recording_id=recording_id, sinks_out=sinks)
        #: address a viewer connects to when serving (``rerun URL``), else None
        self.viewer_uri = next((s.uri for s in sinks if hasattr(s, "uri")), None)
        self.logger = rerun_log.RunLogger(self.rec, display_rate=display_rate, **logger_options)
        self.max_queue_blocks = int(max_queue_blocks)
        self._queue: collections.deque[np.ndarray] = collections.deque()
        self.dropped_rows = 0
        self.dropped_blocks = 0
        self.errors = 0
        self.last_error: str | None = None
        self.busy_s = 0.0            # wall time the thread spent logging
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rerun-live-sink", daemon=True)
        self._closed = False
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

    # ---- the logging thread -----------------------------------------------------
    def start(self) -> None:
        if not self._thread.is_alive():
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

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            blocks = self._drain()
            if blocks:
                began = time.perf_counter()
                try:
                    self.logger.feed(np.concatenate(blocks))
                except Exception as exc:  # noqa: BLE001 -- a logging failure must not stop the device
                    self.errors += 1
                    self.last_error = f"{type(exc).__name__}: {exc}"
                self.busy_s += time.perf_counter() - began
            elif stopping:
                return
            else:
                self._stop.wait(POLL_S)

    def stats(self) -> dict:
        """Counters: rows queued, logged and dropped, errors, busy time."""
        return {"queued_blocks": len(self._queue), "rows_seen": self.logger.rows_seen,
                "rows_logged": self.logger.rows_logged, "dropped_rows": self.dropped_rows,
                "dropped_blocks": self.dropped_blocks, "errors": self.errors,
                "last_error": self.last_error, "busy_s": self.busy_s}

    def close(self, timeout_s: float = 30.0) -> None:
        """Log what is queued, stop the thread, flush and close the sinks."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        else:
            blocks = self._drain()     # never started: log the queue here
            if blocks:
                self.logger.feed(np.concatenate(blocks))
        try:
            rerun_log.close_recording(self.rec, timeout_s)
        except RuntimeError as exc:    # e.g. a viewer that never connected
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"


def _close_at_exit(ref: weakref.ref) -> None:
    sink = ref()
    if sink is not None:
        sink.close(timeout_s=5.0)
