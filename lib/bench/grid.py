"""``python -m lib bench grid``: a closed-loop grid on 1 worker and on 2, same rows, the speed-up.

The grid: the authors' PD (camera, detector, 30 + 20 ms delay) on the paper track, 3 laps,
both directions, 4 starts, both speeds: 16 independent runs. Goal: 2 workers >= 1.7x faster
than 1 on 2 cores, with the same rows bit for bit (wall time aside); timed with the workers
started inside the timing, and again on the workers kept from that grid (what every later grid
of a notebook meets). Then eight small grids
(two 1-lap runs each), with the local pool's workers started afresh for each grid against kept
between them (:func:`lib.study.executor.local_pool`), same rows.
"""
from __future__ import annotations

import time

from lib import config
from lib.study import executor, grids

LAPS = 3
"""Laps per run (the headline grid's length: long enough that starting the workers is small)."""
GOAL_SPEEDUP = 1.7
"""Speed-up of 2 workers over 1 that the grid should reach on 2 cores."""
SMALL_GRIDS = 8
"""Grids of the second part (two short runs each): what starting the workers costs each time."""


def _grid(workers: int, conds) -> tuple[list[dict], float]:
    t0 = time.perf_counter()
    rows = grids.closed_loop_grid("pd", "bench", conds, config.PROFILES["smoke"], laps=LAPS,
                                  workers=workers, use_cache=False, progress=False)
    wall = time.perf_counter() - t0
    for r in rows:
        r.pop("wall_time_s")
    return rows, wall


def _small_grids(conds, keep: bool) -> tuple[list[list[dict]], float]:
    """:data:`SMALL_GRIDS` grids of two 1-lap runs each on 2 workers, as a notebook's short
    evaluations call them: with the workers kept between grids, or started afresh for each."""
    executor.shutdown_pool()
    out, t0 = [], time.perf_counter()
    for i in range(SMALL_GRIDS):
        pair = [conds[(2 * i) % len(conds)], conds[(2 * i + 1) % len(conds)]]   # two jobs: the pool
        rows = grids.closed_loop_grid("pd", "bench", pair,
                                      config.PROFILES["smoke"], laps=1, workers=2,
                                      use_cache=False, progress=False)
        out.append([{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows])
        if not keep:
            executor.shutdown_pool()
    wall = time.perf_counter() - t0
    executor.shutdown_pool()
    return out, wall


def main(args) -> int:
    n = args.frames or 16
    conds = grids.conditions(config.PROFILES["smoke"], starts=(0.0, 0.25, 0.5, 0.75),
                             lightings=("constant",))[:n]
    one, t1 = _grid(1, conds)
    executor.shutdown_pool()
    two, t2 = _grid(2, conds)             # the workers start inside the timing
    warm, t2w = _grid(2, conds)           # the same grid again on the kept workers, as a notebook's next grid
    same = one == two == warm
    print(f"bench grid: {len(conds)} PD runs of {LAPS} laps on the paper track")
    print(f"  1 worker (in this process)      {t1:7.1f} s")
    for name, t in (("2 workers, started for the grid", t2), ("2 workers, kept from a grid before", t2w)):
        print(f"  {name:34s}{t:7.1f} s   speed-up {t1 / t:.2f}x "
              f"({'meets' if t1 / t >= GOAL_SPEEDUP else 'misses'} the {GOAL_SPEEDUP}x goal)")
    print(f"  rows identical: {same}")
    fresh, tf = _small_grids(conds, keep=False)
    kept, tk = _small_grids(conds, keep=True)
    same_small = fresh == kept
    print(f"bench grid: {SMALL_GRIDS} small grids of 2 PD runs of 1 lap, 2 workers")
    print(f"  workers started for each grid  {tf:7.1f} s")
    print(f"  workers kept between grids     {tk:7.1f} s   {tf / tk:.2f}x")
    print(f"  rows identical: {same_small}")
    return 0 if same and same_small else 1
