"""Running a campaign: a block of grid points as ensemble calls
(:func:`compute_block`), the blocks in this process or on Dask (a
LocalCluster or an existing scheduler), each finished block written to the
store as it comes back (:func:`run`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ... import analysis, scenes
from ...params import ConfigError
from .. import experiments
from .spec import (
    Campaign,
    SteadyOptions,
    SweepOptions,
    experiment_options,
    extra_sizes,
    result_variables,
)
from .store import Store, check_output, create_store

#: seconds to wait for a scheduler to answer, and for its first worker
CONNECT_TIMEOUT_S = 5.0
WORKER_WAIT_S = 30.0
#: times the client resubmits a block that Dask gave up on (KilledWorker:
#: its workers died ``distributed.scheduler.allowed-failures`` times)
RESUBMITS = 3
#: smallest oscillation analysed, m peak to peak (below: rounding noise of a
#: steady state, no frequency, harmonic or period is given)
MOTION_FLOOR_M = 1e-12


def _steady_point(samples, sim, scene, options: SteadyOptions, out: dict, j: int) -> None:
    keep = samples.t > options.settle
    data = samples.data[keep]
    t, d = data[:, 0], data[:, 1:3]
    v = data[:, 3:5]
    freqs = [s.ac_frequency() for s in scene.drive]
    point_hz = next((f for f in freqs if f is not None), math.nan)
    out["drive_hz"][j] = point_hz
    finite = bool(np.isfinite(samples.data).all() and samples.valid.all() and np.isfinite(sim.y).all())
    out["finite"][j] = finite
    for m in range(2):
        x, other = d[:, m], d[:, 1 - m]
        out["amplitude"][j, m] = 0.5 * (np.max(x) - np.min(x)) if len(x) else math.nan
        drive_hz = freqs[m] if freqs[m] is not None else point_hz
        if not finite or len(t) < 8 or not np.ptp(x) > MOTION_FLOOR_M:
            continue
        if math.isnan(drive_hz):
            out["response_hz"][j, m] = analysis.dominant_frequency(t, x)[0]
            continue
        f_resp, harmonic, mode = analysis.classify(t, x, other, drive_hz)
        clusters = analysis.period_multiple(t, x, v[:, m], drive_hz, rel_tol=options.rel_tol,
                                            limit=int(options.max_period))
        out["response_hz"][j, m] = f_resp
        out["harmonic"][j, m] = harmonic
        out["mode"][j, m] = mode
        out["period"][j, m] = clusters if clusters <= options.max_period else 0


def _sweep_point(samples, sim, chirp, options: SweepOptions, out: dict, j: int) -> None:
    peaks = experiments.sweep_peaks(samples, chirp, options.rate)
    out["n_peaks"][j] = len(peaks)
    out["finite"][j] = bool(np.isfinite(samples.data[:, :5]).all())
    for k, peak in enumerate(peaks[:int(options.max_peaks)]):
        out["peak_drive_hz"][j, k] = peak.drive_hz
        out["peak_amplitude"][j, k] = peak.amplitude_m
        out["peak_response_hz"][j, k] = peak.response_hz
        out["peak_harmonic"][j, k] = peak.harmonic
        out["peak_mode"][j, k] = peak.mode


def compute_block(payload: Mapping[str, Any], slices: Sequence[tuple[int, int]],
                  threads: int = 1) -> dict[str, np.ndarray]:
    """The results of one block of the grid (``slices``: ``(start, stop)``
    per axis), as one ensemble call per set of effects.

    ``payload`` is :meth:`Campaign.payload` (plain data: it travels to the
    workers). Returns variable name -> array of the block's shape (plus
    the variable's extra dims).
    """
    from ...ensemble import Ensemble
    base = scenes.from_mapping(payload["scene"])
    experiment = payload["experiment"]
    options = experiment_options(experiment, payload["options"])
    axes = payload["axes"]
    shape = tuple(stop - start for start, stop in slices)
    points = list(np.ndindex(*shape))
    variables = result_variables(experiment, options)
    sizes = extra_sizes(experiment, options)
    out = {name: np.full((len(points), *(sizes[d] for d in dims)), fill, dtype=dtype)
           for name, (dims, dtype, fill, _) in variables.items()}
    lanes: dict[str, list[tuple[int, Any, Any, Any]]] = {}
    for j, index in enumerate(points):
        overrides = {key: values[start + i]
                     for (key, values), (start, _), i in zip(axes, slices, index)}
        try:
            scene = scenes.with_overrides(base, overrides)
            if experiment == "steady":
                sim = scene.simulator(sample_period=1.0 / options.sample_rate)
                duration, extra = options.settle + options.window, scene
            else:
                sim, duration, extra = experiments.sweep_setup(scene, options.f_from, options.f_to,
                                                               options.rate, options.sample_rate)
        except (ConfigError, ValueError, ArithmeticError) as exc:
            # a combination of values that is refused: stored, counted, the rest goes on
            out["error"][j] = str(exc)[:64]
            continue
        lanes.setdefault(sim.model.source, []).append((j, sim, extra, duration))
    for group in lanes.values():
        # one ensemble per set of effects (a key like gent.law changes the code)
        by_duration: dict[float, list] = {}
        for item in group:
            by_duration.setdefault(item[3], []).append(item)
        for duration, members in by_duration.items():
            ensemble = Ensemble([m[1] for m in members], threads=threads)
            results = ensemble.run(duration)
            for (j, sim, extra, _), samples in zip(members, results):
                out["guard_events"][j] = len(sim.events)
                out["guard_event_kinds"][j] = ",".join(sorted({e.kind for e in sim.events}))[:64]
                if experiment == "steady":
                    _steady_point(samples, sim, extra, options, out, j)
                else:
                    _sweep_point(samples, sim, extra, options, out, j)
    return {name: array.reshape(shape + array.shape[1:]) for name, array in out.items()}


@dataclasses.dataclass
class RunReport:
    out: str
    points: int
    points_stored_before: int
    points_computed: int
    points_failed: int
    blocks_computed: int
    retries: int
    engine: str
    workers: int
    wall_s: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _dask_task(payload: Mapping[str, Any], block: Sequence[tuple[int, int]], block_id: int,
               topic: str) -> dict[str, np.ndarray]:
    """A block on a Dask worker: its start is logged as an event first, so
    the client counts a block that runs twice (its worker died)."""
    from distributed import get_worker
    get_worker().log_event(topic, {"block": block_id})
    return compute_block(payload, block, threads=1)


def connect(scheduler: str | None, workers: int | None):
    """A Dask client: to ``scheduler`` (``tcp://HOST:PORT``, refused after
    a short timeout), or to a new LocalCluster of ``workers`` processes
    with one thread each. Returns (client, cluster or None)."""
    import logging

    from distributed import Client, LocalCluster
    if scheduler:
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except ValueError:
            raise ConfigError(f"--scheduler {scheduler}: not a scheduler address "
                              "(tcp://HOST:PORT)") from None
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: no scheduler answered within "
                              f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__})") from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise ConfigError(f"--scheduler {scheduler}: no worker joined within {WORKER_WAIT_S:g} s") from exc
        return client, None
    n = workers or os.cpu_count() or 1
    with _workers_ignore_sigint():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Start the worker processes with SIGINT ignored (an ignored signal
    stays ignored across their exec, and Python and asyncio then leave it
    so): Ctrl-C, which a terminal sends to the whole process group, reaches
    this process alone, which closes the cluster, workers and nannies in
    order. Each worker died of it with a KeyboardInterrupt traceback (its
    nanny with a CancelledError) while this process shut them down too.
    (A Ctrl-C in the seconds the workers start is ignored with them.)"""
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Ask ``address`` who it is (Dask's ``identity``), all within
    ``timeout`` s: a :class:`ConfigError` when nothing answers as a Dask
    scheduler in time (``Client`` alone waits without end on a port that
    accepts the connection and never replies, or on an HTTP server)."""
    import asyncio

    from distributed.comm import connect
    from distributed.comm.core import CommClosedError

    async def ask() -> Any:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), timeout))
    except ValueError:
        raise ConfigError(f"--scheduler {address}: not a scheduler address (tcp://HOST:PORT)") from None
    except (OSError, TimeoutError, CommClosedError) as exc:
        raise ConfigError(f"--scheduler {address}: no scheduler answered within {timeout:g} s "
                          f"({type(exc).__name__})") from None
    except Exception as exc:  # noqa: BLE001 - whatever a non-Dask peer makes the protocol raise
        raise ConfigError(f"--scheduler {address}: the peer is not a Dask scheduler "
                          f"({type(exc).__name__})") from None
    if not isinstance(reply, Mapping) or reply.get("type") != "Scheduler":
        raise ConfigError(f"--scheduler {address}: the peer is not a Dask scheduler "
                          f"(it answered {str(reply)[:60]!r})")


def run(campaign: Campaign, out: str | Path, *, scheduler: str | None = None,
        workers: int | None = None, client=None,
        progress: Callable[[float], None] | None = None) -> RunReport:
    """Compute every block of ``campaign`` not yet stored in ``out``.

    Parameters
    ----------
    scheduler:
        Address of an existing Dask scheduler (``tcp://HOST:PORT``).
    workers:
        Worker processes of the LocalCluster started when there is no
        scheduler (default: one per core); 0 computes in this process
        without Dask.
    client:
        An existing ``distributed.Client`` to use (not closed).
    progress:
        Optional ``progress(fraction of the grid stored)``.
    """
    start = time.perf_counter()
    resume = check_output(campaign, out)
    own_client = cluster = None
    if client is None and workers != 0:
        own_client, cluster = connect(scheduler, workers)
        client = own_client
    try:
        if not resume:
            try:
                create_store(campaign, out)
            except BaseException:     # a store half made (disk full) is no store: not kept
                from ...outputs import remove
                remove(Path(out))
                raise
        store = Store(out)
        pending = store.pending()
        total = campaign.size
        stored_before = total - sum(_points(b) for b in pending)
        counts = {"done": stored_before, "failed": 0}

        def finished(block, arrays) -> None:
            store.write(block, arrays)
            counts["done"] += _points(block)
            counts["failed"] += int(np.count_nonzero(arrays["error"] != ""))
            if progress:
                progress(counts["done"] / total)

        if progress:
            progress(stored_before / total)
        payload = campaign.payload()
        if client is None:
            for block in pending:
                finished(block, compute_block(payload, block, threads=1))
            retries, engine, nworkers = 0, "this process", 0
        else:
            retries = _run_dask(client, payload, pending, finished)
            engine = "dask " + str(client.scheduler.address)
            nworkers = len(client.scheduler_info(n_workers=-1)["workers"])
        store.add_to_attrs(retries=retries, runs=1, points_failed=counts["failed"])
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
            _stop_resource_tracker()
    return RunReport(str(out), total, stored_before, counts["done"] - stored_before,
                     counts["failed"], len(pending), retries, engine, nworkers,
                     time.perf_counter() - start)


def _stop_resource_tracker() -> None:
    """Stop and reap multiprocessing's resource tracker, which the worker
    processes' start began: left to itself it outlives this process a
    moment and, where nothing reaps orphans, stays as a zombie child."""
    from multiprocessing import resource_tracker
    stop = getattr(resource_tracker._resource_tracker, "_stop", None)
    if stop is not None:
        with contextlib.suppress(OSError, ChildProcessError):
            stop()


def _points(block: Sequence[tuple[int, int]]) -> int:
    return int(np.prod([e - s for s, e in block]))


def _run_dask(client, payload, pending, finished) -> int:
    """Submit the blocks (a bounded number in flight), write each as it
    finishes; returns the retries (extra starts of a block)."""
    from distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker
    topic = f"mcdea-campaign-{os.getpid()}-{time.monotonic_ns()}"
    starts: dict[int, int] = {}

    def on_event(event) -> None:
        _, message = event
        starts[message["block"]] = starts.get(message["block"], 0) + 1

    client.subscribe_topic(topic, on_event)
    try:
        threads = max(1, sum(client.nthreads().values()))
        window = 2 * threads + 2
        queue = list(enumerate(pending))[::-1]
        futures = as_completed()
        ids = {}
        attempts: dict[int, int] = {}

        def submit(block_id: int, block) -> None:
            future = client.submit(_dask_task, payload, block, block_id, topic, pure=False)
            ids[future.key] = (block_id, block)
            futures.add(future)

        while queue and len(ids) < window:
            submit(*queue.pop())
        for future in futures:
            block_id, block = ids.pop(future.key)
            try:
                arrays = future.result()
            except (KilledWorker, FutureCancelledError):
                attempts[block_id] = attempts.get(block_id, 0) + 1
                if attempts[block_id] > RESUBMITS:
                    raise
                submit(block_id, block)
                continue
            finished(block, arrays)
            future.release()
            while queue and len(ids) < window:
                submit(*queue.pop())
    finally:
        client.unsubscribe_topic(topic)
    # every start is logged, resubmitted ones too: the extra starts are the retries
    return sum(max(0, n - 1) for n in starts.values())
