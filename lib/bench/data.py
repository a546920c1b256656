"""Drive-log throughput: write, and read + pair, 640x360 frames in each bag format (frames/s).

``python -m lib bench data [--frames N] [--threads T]``. Raw bgr8 and JPEG images, one camera,
one command per frame. Reads are repeated; the first read of a process runs on memory the
kernel has not handed out before (page faults), later ones show the steady rate; "cpu" is
frames per second of this process's CPU time (what one core does when others share it). With
RACECAR_REAL_DATA set, it also times reading the authors' four real folders.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.data import FORMATS, DriveLogWriter, read_drive_log, read_real_folder

GOAL_RAW_READ_FPS = 2000
"""Target of read + pair for raw bgr8 frames on one core, frames/s."""
REPEATS = 3
"""Reads per bag."""


def _frames(k: int = 8) -> np.ndarray:
    """(k, 360, 640, 3) uint8 frames: a textured floor with a red line (realistic JPEG sizes)."""
    rng = config.make_rng(0, "bench-data")
    h, w = config.FRAME_H, config.FRAME_W
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.empty((k, h, w, 3), np.uint8)
    for i in range(k):
        base = 150 + 40 * np.sin(xx / 37.0 + i) * np.cos(yy / 23.0)
        img = np.clip(base[..., None] + rng.normal(0, 6, (h, w, 3)), 0, 255).astype(np.uint8)
        cx = int(w / 2 + 60 * np.sin(i))
        cv2.line(img, (cx, h), (w // 2, h // 2), (40, 40, 200), 12)
        out[i] = img
    return out


def _size_mb(path: Path) -> float:
    files = [path] if path.is_file() else list(path.rglob("*"))
    return sum(p.stat().st_size for p in files if p.is_file()) / 1e6


def main(args) -> int:
    """Print write and read + pair throughput per format and image kind; return 0."""
    n = int(args.frames or 300)
    threads = max(1, int(getattr(args, "threads", 1) or 1))
    cv2.setNumThreads(threads)
    imgs = _frames()
    period = int(config.DT * 1e9)
    print(f"data benchmark: {n} frames of {config.FRAME_W}x{config.FRAME_H}, {threads} thread(s)")
    print(f"{'format':<8} {'images':<6} {'MB':>7} {'write f/s':>10} {'read first':>11} "
          f"{'read best':>10} {'cpu best':>9}")
    raw_best = []
    with tempfile.TemporaryDirectory(prefix="bench-data-") as tmp:
        for fmt in FORMATS:
            for compressed in (False, True):
                kind = "jpeg" if compressed else "bgr8"
                path = Path(tmp) / (f"{fmt}-{kind}" + (".bag" if fmt == "ros1" else ""))
                t0 = time.perf_counter()
                with DriveLogWriter(path, fmt, compressed=compressed) as w:
                    for i in range(n):
                        stamp = 10**18 + i * period
                        w.write_steering(stamp - 5_000_000, 0.001 * (i % 300), config.SPEED_LOW)
                        w.write_image("left", stamp, imgs[i % len(imgs)])
                write_fps = n / (time.perf_counter() - t0)
                rates, cpu = [], []
                for _ in range(REPEATS):
                    t0, c0 = time.perf_counter(), time.process_time()
                    log = read_drive_log(path, threads=threads)
                    rates.append(len(log) / (time.perf_counter() - t0))
                    cpu.append(len(log) / max(time.process_time() - c0, 1e-9))
                    if len(log) != n or log.n_unpaired:
                        raise RuntimeError(f"{path}: read {len(log)} of {n} frames")
                    del log
                if not compressed:
                    raw_best.append((max(rates), max(cpu)))
                print(f"{fmt:<8} {kind:<6} {_size_mb(path):7.1f} {write_fps:10.0f} "
                      f"{rates[0]:11.0f} {max(rates):10.0f} {max(cpu):9.0f}")
    wall, cpu = min(r[0] for r in raw_best), min(r[1] for r in raw_best)
    print(f"read + pair raw bgr8, slowest format, best of {REPEATS}: {wall:.0f} frames/s wall, "
          f"{cpu:.0f} frames/s of CPU time (one core, single-threaded path); goal "
          f"{GOAL_RAW_READ_FPS} per core: {'met' if cpu >= GOAL_RAW_READ_FPS else 'NOT met'}")
    root = config.real_data_root()
    if root is not None:
        folders = [*config.REAL_TRAIN_DIRS, config.REAL_TEST_DIR, config.REAL_CROSSDAY_DIR]
        t0 = time.perf_counter()
        total = sum(len(read_real_folder(root / f, threads=threads)) for f in folders)
        dt = time.perf_counter() - t0
        print(f"real folders: {total} JPEGs of 224x224 in {dt:.2f} s ({total / dt:.0f} frames/s)")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None)
    parser.add_argument("--threads", type=int, default=1)
    raise SystemExit(main(parser.parse_args()))
