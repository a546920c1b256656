"""Where closed-loop runs execute: a local process pool by default, a Dask cluster when asked.

Every run of a grid is an independent, deterministic function call (seeded by its condition),
so the engine changes only the wall time, never a result: the same jobs give the same rows,
bit for bit, serially, in a local pool or on a cluster. Set ``RACECAR_DASK_SCHEDULER`` to a
scheduler address (``tcp://host:8786``) to spread a sweep over a lab's machines; each worker
must have this repository installed (``pip install -e .``) and the same data under its work dir.

The local pool is started on first use and kept for the next grid (:func:`local_pool`): a
spawned worker takes seconds to import torch and OpenCV and to build its first track's camera,
which a notebook's many small grids would otherwise pay each time. The workers keep the code
they imported, so the pool is replaced when a file of ``lib`` changes (and when the working
directory or a ``RACECAR_*`` variable does); :func:`shutdown_pool` stops it by hand.
"""
from __future__ import annotations

import atexit
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Sequence

from lib.errors import ConfigError
from lib.progress import tqdm

SCHEDULER_ENV = "RACECAR_DASK_SCHEDULER"
"""Environment variable naming a Dask scheduler address; unset = a local process pool."""
_POOL: dict = {"key": None, "pool": None}
"""The kept local pool and what it was started with (:func:`local_pool`)."""


def dask_client(address: str | None = None, timeout_s: float = 10.0):
    """A ``dask.distributed.Client`` for ``address`` (default: ``$RACECAR_DASK_SCHEDULER``), or
    None when neither names one; ConfigError when no scheduler answers within ``timeout_s``."""
    address = address or os.environ.get(SCHEDULER_ENV, "").strip()
    if not address:
        return None
    from dask.distributed import Client  # lazily: dask is only needed when a cluster is named

    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"{SCHEDULER_ENV}={address}: no Dask scheduler answers ({exc})") from None


def one_thread() -> tuple[int, int]:
    """Give this process one OpenCV and one torch thread; returns the previous (cv2, torch) counts.

    The local engine's unit of parallelism is the process: a run rendering with OpenCV's own
    threads takes both cores for about 15 % less wall time, so two such workers fight over
    the cores and one of them is no baseline. One thread each changes no result (rendering
    and inference give the same numbers on any thread count)."""
    import cv2  # lazily: only the local engine's workers need it
    import torch

    before = (cv2.getNumThreads(), torch.get_num_threads())
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    return before


def _lib_stamp() -> tuple:
    """The ``.py`` and ``.json`` files of ``lib/`` with their modification times and sizes: a
    worker runs the code (and the calibration) it imported, so an edit must start new ones."""
    root = Path(__file__).resolve().parents[1]
    return tuple((str(p.relative_to(root)), st.st_mtime_ns, st.st_size)
                 for p in sorted(root.rglob("*")) if p.suffix in (".py", ".json")
                 for st in (p.stat(),))


def _pool_key(workers: int) -> tuple:
    """What a spawned worker took from this process when it started: the number of workers,
    the working directory, the ``RACECAR_*`` variables (profile, work dir, real data) and the
    state of ``lib``'s files (:func:`_lib_stamp`)."""
    return (int(workers), os.getcwd(),
            tuple(sorted((k, v) for k, v in os.environ.items() if k.startswith("RACECAR_"))),
            _lib_stamp())


def local_pool(workers: int) -> ProcessPoolExecutor:
    """The kept pool of ``workers`` spawned processes, each with one thread (:func:`one_thread`):
    started on first use and reused by later calls; replaced when ``workers``, the working
    directory, a ``RACECAR_*`` variable or a file of ``lib`` differ from its start
    (:func:`_pool_key`), or when a worker has died since; shut down at exit (or by
    :func:`shutdown_pool`)."""
    key = _pool_key(workers)
    pool = _POOL["pool"]
    if pool is None or _POOL["key"] != key or getattr(pool, "_broken", False):
        shutdown_pool()
        _POOL.update(key=key, pool=ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_start,
            initargs=(os.getpid(),)))
    return _POOL["pool"]


def _worker_start(parent_pid: int) -> None:
    """A kept worker's start: one thread (:func:`one_thread`), and a watch that ends it when
    the process that started it has gone (a killed kernel would leave idle workers behind)."""
    one_thread()
    threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True).start()


def _exit_with_parent(parent_pid: int, every_s: float = 2.0) -> None:
    """End this process (``os._exit``) once its parent is no longer ``parent_pid``, checked every
    ``every_s`` seconds."""
    while os.getppid() == parent_pid:
        time.sleep(every_s)
    os._exit(0)


def shutdown_pool(cancel: bool = False) -> None:
    """Stop the kept pool's workers (the next grid starts new ones); ``cancel``: drop the jobs
    not yet started instead of waiting for them."""
    pool, _POOL["pool"], _POOL["key"] = _POOL["pool"], None, None
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=cancel)


atexit.register(shutdown_pool, True)


def _restore_threads(before: tuple[int, int]) -> None:
    import cv2
    import torch

    cv2.setNumThreads(before[0])
    torch.set_num_threads(before[1])


def map_jobs(fn: Callable, jobs: Sequence, workers: int = 2, client=None, desc: str = "",
             progress: bool = True) -> list:
    """``[fn(job) for job in jobs]``, in that order, on the chosen engine, with a progress bar.

    client: a ``dask.distributed.Client`` (e.g. on a ``LocalCluster``) — else the scheduler of
    ``$RACECAR_DASK_SCHEDULER`` — else ``workers`` spawned local processes (1 = in this process),
    each with one OpenCV and one torch thread (:func:`one_thread`): ``workers`` cores, kept
    for the next call (:func:`local_pool`).
    ``fn`` must be importable by name (a module-level function) for the pools.
    """
    jobs = list(jobs)
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress or not jobs, leave=False)
    own_client = client is None
    client = client if client is not None else (dask_client() if jobs else None)
    try:
        if client is not None:
            from dask.distributed import as_completed  # lazily, with the client

            futures = client.map(fn, jobs, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            results = [None] * len(jobs)
            for future in as_completed(futures):
                results[index[future.key]] = future.result()
                bar.update()
            return results
        if workers > 1 and len(jobs) > 1:
            pool = local_pool(workers)
            try:
                results = []
                for r in pool.map(fn, jobs):
                    results.append(r)
                    bar.update()
                return results
            except BaseException:   # a job's error, a dead worker or an interrupt: the pool
                shutdown_pool(cancel=True)   # starts afresh, its queued jobs dropped
                raise
        results, before = [], one_thread()
        try:
            for job in jobs:
                results.append(fn(job))
                bar.update()
        finally:
            _restore_threads(before)
        return results
    finally:
        bar.close()
        if own_client and client is not None:
            client.close()
