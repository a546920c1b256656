"""``python -m lib bench grid``: a closed-loop grid on 1 worker and on 2, same rows, the speed-up.

The grid: the authors' PD (camera, detector, 30 + 20 ms delay) on the paper track, 3 laps,
both directions, 4 starts, both speeds: 16 independent runs. Goal: 2 workers >= 1.7x faster
than 1 on 2 cores, with the same rows bit for bit (wall time aside).
"""
from __future__ import annotations

import time

from lib import config
from lib.study import grids

LAPS = 3
"""Laps per run (the headline grid's length: long enough that starting the workers is small)."""
GOAL_SPEEDUP = 1.7
"""Speed-up of 2 workers over 1 that the grid should reach on 2 cores."""


def _grid(workers: int, conds) -> tuple[list[dict], float]:
    t0 = time.perf_counter()
    rows = grids.closed_loop_grid("pd", "bench", conds, config.PROFILES["smoke"], laps=LAPS,
                                  workers=workers, use_cache=False, progress=False)
    wall = time.perf_counter() - t0
    for r in rows:
        r.pop("wall_time_s")
    return rows, wall


def main(args) -> int:
    n = args.frames or 16
    conds = grids.conditions(config.PROFILES["smoke"], starts=(0.0, 0.25, 0.5, 0.75),
                             lightings=("constant",))[:n]
    one, t1 = _grid(1, conds)
    two, t2 = _grid(2, conds)
    same = one == two
    print(f"bench grid: {len(conds)} PD runs of {LAPS} laps on the paper track")
    print(f"  1 worker   {t1:7.1f} s")
    print(f"  2 workers  {t2:7.1f} s   speed-up {t1 / t2:.2f}x "
          f"({'meets' if t1 / t2 >= GOAL_SPEEDUP else 'misses'} the {GOAL_SPEEDUP}x goal)")
    print(f"  rows identical: {same}")
    return 0 if same else 1
