"""The Dask layer of the safety maps: the engine runs of a map as tasks on a Dask cluster.

By default a local cluster of ``workers`` processes with one thread each (the engine is
single-threaded numpy: each task sets its process's BLAS threads to 1 unless the worker's
environment sets them, :func:`~vrbi_ros.engine.threads.engine_threads`; a local cluster's
workers also inherit the command's setting); with
``scheduler`` the tasks go to an existing cluster (``Client(address)``; its workers need
vrbi_ros installed).  One task per engine run (:class:`~.maps.MapBatch`: the runs of one
speed), longest first (Dask priority = estimated steps); results are collected as they
complete and handed to ``on_result`` in the caller's thread (which caches them at once),
so the order of completion never matters: every batch is computed on its own by the same
code, and the caller sorts before writing.

Each worker process (thread, on a multi-threaded worker) keeps one Simulation cache, so the
track-bridge system and its structure inverse (about 2 s and 60 MB for a 15-car map)
are built once per worker and reused by every speed.  Workers report their steps through
Dask events (``log_event``) so that a progress bar can move within long runs.

What a task ships, and what a worker reads: the batch's scenarios (data), whose records,
vertical record, zones' records, vehicle and track-bridge YAML are names - bundled names
and presets, which a worker reads from its own install, or file paths, which it opens
itself.  A worker of an external cluster runs in its own working directory, so the paths
the client names relatively are sent absolute (:func:`for_workers`; the runs' keys and
results keep the names as given), and each worker checks once that its install (engine
code and ``config/``) is the client's (:func:`install_digest`) before it computes anything:
a worker of another version would otherwise give numbers that the client caches under its
own key.  Results come back as data; the client alone writes the cache and the outputs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import signal
import threading
import uuid
from pathlib import Path

from .maps import MapBatch, run_map_batch

_local = threading.local()
PROGRESS_EVERY = 200        # [steps] between progress events of a running task


def run_on_dask(batches: list[MapBatch], on_result, *, workers: int | None = None, scheduler: str | None = None,
                on_progress=None) -> dict:
    """Run ``batches`` on Dask; ``on_result(batch, results)`` for each as it completes
    (``results``: one dict per run of the batch, :func:`~.maps.run_map_batch`).

    ``on_progress(batch_key, steps_done)`` is called (from the client's event thread) as
    workers advance.  Returns ``{"workers": n, "scheduler": address}``.  On an exception
    (a task's error, KeyboardInterrupt) the remaining tasks are cancelled and the
    cluster is closed before it propagates.
    """
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        with _workers_ignore_sigint():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)  # HTTP routes on a free port
        client = Client(cluster)
    futures = []
    try:
        topic = f"vrbi-map-progress-{uuid.uuid4().hex}"
        if on_progress is not None:
            client.subscribe_topic(topic, lambda event: on_progress(*event[1]))
        info = {"workers": len(client.scheduler_info()["workers"]), "scheduler": client.scheduler.address}
        by_future = {}
        digest = install_digest()
        for batch in sorted(batches, key=lambda b: (-b.estimated_steps, b.sort_key())):
            fut = client.submit(_task, for_workers(batch), topic if on_progress is not None else None, digest,
                                key=f"vrbi-map-batch-{batch.key}", priority=batch.estimated_steps, pure=False)
            futures.append(fut)
            by_future[fut.key] = batch
        for fut in as_completed(futures):
            batch, results = by_future[fut.key], fut.result()
            for run, res in zip(batch.runs, results):
                res["record"] = run.record               # the name as given, not the path sent
            on_result(batch, results)
        return info
    finally:
        if futures:
            client.cancel(futures)
        if on_progress is not None:
            try:
                client.unsubscribe_topic(topic)
            except Exception:         # the client may already be closing
                pass
        client.close()
        if cluster is not None:
            cluster.close()


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Start local worker processes with SIGINT ignored (the disposition survives their exec,
    and Python then installs no KeyboardInterrupt handler): a terminal's Ctrl-C reaches the
    whole process group, and only the client is to act on it - it cancels the tasks and closes
    the cluster, which stops the workers - instead of every worker printing a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _absolute(name: str | None, presets=()) -> str | None:
    """``name`` made absolute if it is a relative path to a file here (as the readers take
    it: a file first, except a preset name), else unchanged."""
    if not name or name in presets:
        return name
    p = Path(name)
    return str(p.absolute()) if not p.is_absolute() and p.is_file() else name


def for_workers(batch: MapBatch) -> MapBatch:
    """``batch`` as it is sent to the workers: every file its scenarios name by a path relative
    to the client's working directory (record, vertical record, zones' records, vehicle and
    track-bridge YAML) given absolute, so that a worker started elsewhere opens the same file
    (on a shared file system); bundled names and presets unchanged.  Keys and batch key stay."""
    from ..excitation import ZONES
    from ..vehicle import VEHICLE_PRESETS

    runs = []
    for run in batch.runs:
        sc = run.scenario
        ex = sc.excitation
        sent = {z: (getattr(ex, z), _absolute(getattr(ex, z).record)) for z in ZONES}
        zones = {z: dataclasses.replace(v, record=path) for z, (v, path) in sent.items() if path != v.record}
        changes = {"record": _absolute(sc.record), "vertical_record": _absolute(sc.vertical_record),
                   "vehicle": _absolute(sc.vehicle, VEHICLE_PRESETS), "track_bridge": _absolute(sc.track_bridge)}
        changes = {k: v for k, v in changes.items() if v != getattr(sc, k)}
        if zones:
            changes["excitation"] = dataclasses.replace(ex, **zones)
        runs.append(dataclasses.replace(run, scenario=dataclasses.replace(sc, **changes)) if changes else run)
    return MapBatch(tuple(runs))


def install_digest() -> str:
    """SHA-256 of this process's vrbi_ros as a map's numbers depend on it: the engine's source
    (``*.py``) and the files of ``config/`` (bundled records, track-bridge and vehicle YAML; as
    setup.py installs them: hidden files left out), by their paths relative to their folders."""
    from ..paths import config_dir
    from .setup_cache import code_digest

    h = hashlib.sha256(code_digest().encode())          # the engine's source, as the caches key it
    root = config_dir()
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and "__pycache__" not in rel.parts and not any(x.startswith(".") for x in rel.parts):
            h.update(str(rel).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _task(batch: MapBatch, topic: str | None, digest: str | None = None) -> list[dict]:
    """Runs on a worker: :func:`run_map_batch` with this worker thread's cache, once the
    worker's install is found to be the client's (``digest``, :func:`install_digest`)."""
    from ..threads import engine_threads

    engine_threads(1)
    if digest is not None:
        mine = getattr(_local, "digest", None)
        if mine is None:
            mine = _local.digest = install_digest()
        if mine != digest:
            raise ValueError(f"a Dask worker's vrbi_ros (engine code or config/) differs from the client's "
                             f"({_where()}): install the same version on every worker and restart it (docs/maps.md)")
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = {}
    progress = None
    if topic is not None:
        from distributed import get_worker
        worker = get_worker()

        def progress(i, n):
            if i % PROGRESS_EVERY == 0 or i == n:
                worker.log_event(topic, [batch.key, int(i)])
    return run_map_batch(batch, cache=cache, progress=progress)


def _where() -> str:
    """This worker's address and host, for messages ("not on a worker" outside one)."""
    import socket
    try:
        from distributed import get_worker
        return f"worker {get_worker().address} on {socket.gethostname()}"
    except (ImportError, ValueError):
        return "not on a worker"
