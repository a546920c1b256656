"""``python -m lib bench labels``: label statistics of recorded PD and person-like sets vs the real runs.

Records a short PD set and a short person-like set on the paper track at 0.6 m/s, both directions
(``--frames`` frames per direction, default 400), with the real timing of
:func:`lib.study.recording.record_set` (frame_timing "pd" / "person", the PD's latency
distribution), reads the bags back (the reader's pairing rule) and prints their label statistics
(:func:`lib.study.realstats.label_stats`) next to the real training runs' with issue 12's goal:
mean abs steering rate within 0.7-1.4x the real and |delta ac(0.2 s)| <= 0.08. Numbers printed,
not asserted (exit code 0).
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from lib.data.sources import load_logs
from lib.study.experts import goal_check, pool_stats, real_label_stats
from lib.study.realstats import label_stats
from lib.study.recording import RecordSpec, record_set

KEYS = ("mean_abs_rate", "ac_0.2s", "std", "big_share")
"""The statistics printed."""


def recorded_stats(controller: str, frames: int, folder: Path, seed: int = 0) -> dict:
    """Label statistics of ``frames`` recorded per direction by ``controller``, left lens."""
    per = []
    for i, (direction, start) in enumerate((("ccw", 0.0), ("cw", 0.5))):
        bags = record_set(RecordSpec(f"{controller}_{direction}", controller, frames, direction,
                                     start, seed + 10 * i), folder / f"{controller}_{direction}")
        for log in load_logs(bags, camera="left"):
            order = np.argsort(log.stamps_ns, kind="stable")
            per.append(label_stats(log.stamps_ns[order] / 1e9, log.steering[order]))
    return pool_stats(per)


def main(args) -> int:
    """Record, measure and print the table."""
    frames = int(getattr(args, "frames", None) or 400)
    real = real_label_stats()
    print(f"bench labels: paper track, 0.6 m/s, {frames} frames per direction and expert, "
          "real frame timing; left-lens labels as the reader pairs them")
    with tempfile.TemporaryDirectory(prefix="bench-labels-") as tmp:
        for kind, controller in (("pd", "pd"), ("person", "manual")):
            t0 = time.perf_counter()
            sim = recorded_stats(controller, frames, Path(tmp))
            wall = time.perf_counter() - t0
            r = real.get(kind)
            print(f"  {kind:7s} sim  " + "  ".join(f"{k} {sim[k]:.3f}" for k in KEYS)
                  + f"  (n {sim['n']}, {wall:.1f} s)")
            if r is None:
                print(f"  {kind:7s} real: RACECAR_REAL_DATA not set")
                continue
            print(f"  {kind:7s} real " + "  ".join(f"{k} {r[k]:.3f}" for k in KEYS)
                  + f"  ({r['folder']})")
            g = goal_check(sim, r)
            print(f"  {kind:7s} goal rate ratio {g['rate_ratio']:.2f} (0.7-1.4), "
                  f"ac diff {g['ac_diff']:+.3f} (|.| <= 0.08): {'met' if g['ok'] else 'NOT met'}")
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    raise SystemExit(main(parser.parse_args()))
