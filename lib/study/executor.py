"""Where closed-loop runs execute: a local process pool by default, a Dask cluster when asked.

Every run of a grid is an independent, deterministic function call (seeded by its condition),
so the engine changes only the wall time, never a result: the same jobs give the same rows,
bit for bit, serially, in a local pool or on a cluster. Set ``RACECAR_DASK_SCHEDULER`` to a
scheduler address (``tcp://host:8786``) to spread a sweep over a lab's machines; each worker
must have this repository installed (``pip install -e .``) and the same data under its work dir.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Callable, Sequence

from lib.errors import ConfigError
from lib.progress import tqdm

SCHEDULER_ENV = "RACECAR_DASK_SCHEDULER"
"""Environment variable naming a Dask scheduler address; unset = a local process pool."""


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
    each with one OpenCV and one torch thread (:func:`one_thread`): ``workers`` cores.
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
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                     initializer=one_thread) as pool:
                results = []
                for r in pool.map(fn, jobs):
                    results.append(r)
                    bar.update()
                return results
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
