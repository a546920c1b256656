"""lib.study.executor: the same rows serially, in a local pool and on a 2-worker Dask cluster."""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lib import config
from lib.errors import ConfigError
from lib.study import executor, grids
from lib.study.grids import Condition

CONDS = [Condition(1.2, d, s, "constant") for d in ("ccw", "cw") for s in (0.0, 0.5)]
"""Four short runs of the person-like driver (it renders nothing: fast)."""


def _rows(**kw):
    rows = grids.closed_loop_grid("manual", "Human", CONDS, config.PROFILES["smoke"],
                                  track="oval", laps=1, use_cache=False, progress=False, **kw)
    for r in rows:
        r.pop("wall_time_s")          # the only field that measures the machine
    return rows


def test_local_pool_and_dask_cluster_give_the_serial_rows_bit_for_bit():
    from dask.distributed import Client, LocalCluster

    serial = _rows(workers=1)
    assert len(serial) == 4 and all(r["laps_completed"] == 1 for r in serial)
    assert _rows(workers=2) == serial
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        assert _rows(client=client) == serial


def test_map_jobs_keeps_the_order_of_the_jobs():
    assert executor.map_jobs(abs, [-3, 1, -2], workers=1, progress=False) == [3, 1, 2]
    assert executor.map_jobs(abs, [], workers=2, progress=False) == []


def test_the_scheduler_comes_from_the_environment(monkeypatch):
    monkeypatch.delenv(executor.SCHEDULER_ENV, raising=False)
    assert executor.dask_client() is None
    monkeypatch.setenv(executor.SCHEDULER_ENV, "tcp://127.0.0.1:9")   # nothing listens there
    with pytest.raises(ConfigError, match=r"RACECAR_DASK_SCHEDULER=tcp://127\.0\.0\.1:9: no Dask"):
        executor.dask_client(timeout_s=1)


def test_local_workers_run_one_thread_each_and_the_caller_keeps_its_own():
    import cv2
    import torch

    from helpers import thread_counts

    before = thread_counts()
    torch.set_num_threads(2)
    cv2.setNumThreads(2)
    try:
        assert executor.map_jobs(thread_counts, [0, 1], workers=2, progress=False) == [(1, 1)] * 2
        assert executor.map_jobs(thread_counts, [0], workers=1, progress=False) == [(1, 1)]
        assert thread_counts() == (2, 2)      # restored after the in-process jobs
    finally:
        cv2.setNumThreads(before[0])
        torch.set_num_threads(before[1])


def test_the_local_pool_is_kept_between_calls_and_restarted_when_its_start_differs(monkeypatch, tmp_path):
    from helpers import worker_pid

    executor.shutdown_pool()

    def pool_pids():
        return set(executor._POOL["pool"]._processes)

    first = set(executor.map_jobs(worker_pid, range(6), workers=2, progress=False))
    pool, pids = executor._POOL["pool"], pool_pids()
    assert first <= pids
    assert executor.map_jobs(worker_pid, [0], workers=2, progress=False) == [worker_pid()]  # 1 job: here
    assert set(executor.map_jobs(worker_pid, range(6), workers=2, progress=False)) <= pool_pids()
    assert executor._POOL["pool"] is pool and pids <= pool_pids()           # the same workers
    other = "paper" if os.environ.get("RACECAR_PROFILE") != "paper" else "smoke"
    monkeypatch.setenv("RACECAR_PROFILE", other)        # what a worker read at its start
    second = set(executor.map_jobs(worker_pid, range(6), workers=2, progress=False))
    assert executor._POOL["pool"] is not pool and not second & pids
    pids = pool_pids()
    monkeypatch.chdir(tmp_path)                          # another working directory
    assert not set(executor.map_jobs(worker_pid, range(6), workers=2, progress=False)) & pids
    pool = executor._POOL["pool"]
    key = executor._POOL["key"]
    stamp = executor._lib_stamp()
    executor._POOL["key"] = (*key[:3], stamp[:-1])      # as if a file of lib had changed
    executor.map_jobs(worker_pid, range(2), workers=2, progress=False)
    assert executor._POOL["pool"] is not pool and executor._POOL["key"][3] == stamp
    executor.shutdown_pool()
    assert executor._POOL["pool"] is None


def test_a_pool_whose_worker_died_is_replaced():
    from helpers import worker_pid

    executor.shutdown_pool()
    executor.map_jobs(worker_pid, range(4), workers=2, progress=False)
    pool = executor._POOL["pool"]
    for pid in list(pool._processes):
        os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 30.0
    while not getattr(pool, "_broken", False) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pool._broken
    assert len(executor.map_jobs(worker_pid, range(4), workers=2, progress=False)) == 4
    assert executor._POOL["pool"] is not pool
    executor.shutdown_pool()


def test_a_failing_job_drops_the_kept_pool():
    from helpers import worker_pid

    executor.shutdown_pool()
    before = set(executor.map_jobs(worker_pid, range(4), workers=2, progress=False))
    with pytest.raises(TypeError):
        executor.map_jobs(abs, ["not a number", 1, 2], workers=2, progress=False)
    assert executor._POOL["pool"] is None
    assert not set(executor.map_jobs(worker_pid, range(4), workers=2, progress=False)) & before
    executor.shutdown_pool()


def test_kept_workers_end_when_the_process_that_started_them_is_killed(tmp_path):
    script = tmp_path / "start_pool.py"
    script.write_text(
        "import sys, time\n"
        f"sys.path.insert(0, {str(config.ROOT / 'tests')!r})\n"
        "from lib.study import executor\n"
        "from helpers import worker_pid\n"
        "if __name__ == '__main__':\n"
        "    executor.map_jobs(worker_pid, range(4), workers=2, progress=False)\n"
        "    pids = executor._POOL['pool']._processes\n"
        "    print(' '.join(map(str, sorted(pids))), flush=True)\n"
        "    time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            cwd=config.ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 120.0)
        assert ready, "the script printed no worker pids within 120 s"
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert pids and proc.pid not in pids
        assert all(_alive(p) for p in pids)
    finally:
        os.kill(proc.pid, signal.SIGKILL)        # no atexit: the workers' own watch must act
        proc.wait()
    deadline = time.monotonic() + 30.0
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not any(_alive(p) for p in pids)


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live (not zombie) process."""
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False
