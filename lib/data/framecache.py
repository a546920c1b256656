"""Decode, crop and resize every frame of a log once: a uint8 cache keyed by content.

:func:`prepared_log` turns one bag or real folder into a DriveLog whose ``images`` are already
at the model's input size (``to_real_format`` -> ``resize_frame``), read from
``<work dir>/runs/cache/frames/<key>.npy`` (memory-mapped) when present. The key covers
everything the frames depend on: the source's files (names, sizes and SHA-1 of their bytes),
the lenses and frame cap asked, the topics of a bag, the size and the preprocessing code
(:data:`CODE_PARTS`). The frames file is written first and the metadata (``<key>.npz``:
labels, stamps, cameras, run, the frames' digest) last, both atomically; a missing, truncated
or altered file (the digest is checked) is rebuilt, never an error. :func:`cached_frameset` is
:func:`lib.data.dataset.build_frameset` for paths through this cache (DriveLogs and FrameSets
pass through).
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

import numpy as np

from lib import cache, config
from lib.data.dataset import FrameSet, build_frameset, resize_frame, to_real_format
from lib.data.log import DriveLog, parallel_map
from lib.data.photometric import Photometric
from lib.data.sources import open_log
from lib.errors import DataError
from lib.io import atomic_path

CODE_PARTS = ("data/dataset.py", "data/framecache.py", "data/images.py", "data/log.py",
              "data/real.py", "data/rosbag_read.py")
"""Sources whose change makes every cached frame stale (the readers and the preprocessing)."""
_META = ("steering", "stamps_ns", "camera", "speed")


def cache_dir() -> Path:
    """``<work dir>/runs/cache/frames``."""
    return config.runs_dir() / "cache" / "frames"


def _files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.is_file() and not p.name.startswith("."))
    return [path]


def source_digest(path) -> str:
    """SHA-1 over the names, sizes and bytes of every file of a bag or folder."""
    path = Path(path)
    h = hashlib.sha1()
    for f in _files(path):
        h.update(f"{f.relative_to(path) if f != path else f.name}\0{f.stat().st_size}\0".encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def frames_key(path, size_hw, camera: str = "both", max_frames: int = 0,
               topics: dict | None = None) -> str:
    """The content key of ``path``'s frames at ``size_hw`` (see the module docstring)."""
    return cache.content_key("frames", source_digest(path), [int(v) for v in size_hw], camera,
                             int(max_frames), sorted((topics or {}).items()),
                             cache.code_version(CODE_PARTS), length=20)


def _digest(frames: np.ndarray) -> str:
    h = hashlib.sha1()
    for start in range(0, len(frames), 256):
        h.update(np.ascontiguousarray(frames[start:start + 256]).data)
    return h.hexdigest()


def convert_log(log: DriveLog, size_hw, threads: int | None = None,
                progress: bool = False) -> np.ndarray:
    """(N, h, w, 3) uint8: every frame of ``log`` through to_real_format and resize_frame."""
    out = np.empty((len(log), int(size_hw[0]), int(size_hw[1]), 3), np.uint8)

    def one(i: int) -> None:
        try:
            out[i] = resize_frame(to_real_format(log.images[i]), size_hw)
        except DataError as exc:
            raise DataError(f"{log.source}: frame {i}: {exc}") from None

    parallel_map(one, range(len(log)), threads, desc="frames", progress=progress)
    return out


def prepared_from(log: DriveLog, size_hw, progress: bool = False) -> DriveLog:
    """``log`` with its images converted to ``size_hw`` (:func:`convert_log`)."""
    return dataclasses.replace(log, images=convert_log(log, size_hw, progress=progress))


def _load(key: str) -> tuple[np.ndarray, dict] | None:
    """The cached (frames memmap, metadata) of ``key``, or None when missing or damaged."""
    npy, meta_path = cache_dir() / f"{key}.npy", cache_dir() / f"{key}.npz"
    if not (npy.is_file() and meta_path.is_file()):
        return None
    try:
        with np.load(meta_path, allow_pickle=False) as z:
            meta = {k: z[k] for k in z.files}
        frames = np.load(npy, mmap_mode="r", allow_pickle=False)
        if frames.dtype != np.uint8 or len(frames) != len(meta["stamps_ns"]) \
                or str(meta["digest"]) != _digest(frames):
            return None
    except (OSError, ValueError, KeyError, EOFError):
        return None
    return frames, meta


def _store(key: str, frames: np.ndarray, log: DriveLog) -> None:
    folder = cache_dir()
    with atomic_path(folder / f"{key}.npy", ".npy") as tmp:
        np.save(tmp, frames, allow_pickle=False)
    meta = {k: np.asarray(getattr(log, k)) for k in _META if getattr(log, k) is not None}
    meta["camera"] = meta["camera"].astype(str)
    meta.update(run=np.asarray(log.run), source=np.asarray(str(log.source)),
                n_unpaired=np.asarray(log.n_unpaired), digest=np.asarray(_digest(frames)))
    with atomic_path(folder / f"{key}.npz", ".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **meta)


def prepared_log(path, size_hw, camera: str = "both", max_frames: int = 0,
                 topics: dict | None = None, progress: bool = False) -> DriveLog:
    """The DriveLog of the bag or folder ``path`` with its frames already at ``size_hw``
    (from the cache when current: no image is decoded; else read, converted and cached)."""
    path = Path(path)
    size_hw = (int(size_hw[0]), int(size_hw[1]))
    t = dict(topics or {})
    args = (t.get("image_topic"), t.get("steering_topic"), camera, t.get("max_skew_s", 0.1),
            max_frames, progress)
    if not (path.is_file() or path.is_dir()):   # missing, a FIFO, a device: the reader says so
        return prepared_from(open_log(path, *args), size_hw, progress)
    key = frames_key(path, size_hw, camera, max_frames, topics)
    hit = _load(key)
    cache.count("frames", hit=hit is not None)
    if hit is None:
        log = open_log(path, *args)
        out = prepared_from(log, size_hw, progress)
        try:
            _store(key, out.images, log)
        except OSError:   # a read-only work dir: use the frames, cache nothing
            pass
        return out
    frames, meta = hit
    return DriveLog(images=frames, steering=meta["steering"].astype(np.float32),
                    stamps_ns=meta["stamps_ns"].astype(np.int64), camera=meta["camera"],
                    source=Path(str(meta["source"])), n_unpaired=int(meta["n_unpaired"]),
                    run=str(meta["run"]),
                    speed=meta["speed"].astype(np.float32) if "speed" in meta else None)


def cached_frameset(data, size_hw, seq_len: int = 1, camera: str = "both", augment=False,
                    max_frames: int = 0, topics: dict | None = None,
                    progress: bool = False) -> FrameSet:
    """:func:`~lib.data.dataset.build_frameset` (labels saturated) of paths through the cache.

    ``data``: a path, a DriveLog, a list of them, or a FrameSet (returned, with ``augment``
    set as its photometric augmentation when given).
    """
    if isinstance(data, FrameSet):
        if not augment:
            return data
        d = config.BRIGHTNESS_DELTA
        return dataclasses.replace(data, photometric=augment if isinstance(augment, Photometric)
                       else Photometric(shifts=(0, d, -d)))
    items = data if isinstance(data, (list, tuple)) else [data]
    if not items:
        raise DataError("no drive logs given")
    logs = []
    for x in items:
        if isinstance(x, (str, os.PathLike)):
            logs.append(prepared_log(x, size_hw, camera, max_frames, topics, progress))
        elif isinstance(x, DriveLog):
            logs.append(prepared_from(x, size_hw, progress))
        else:
            raise DataError(f"cached_frameset: {type(x).__name__} is not a path or a DriveLog")
    return build_frameset(logs, size_hw, seq_len=seq_len, camera=camera, saturate=True,
                          augment=augment, progress=progress, prepared=True)


__all__ = ["CODE_PARTS", "cache_dir", "cached_frameset", "convert_log", "frames_key",
           "prepared_log", "source_digest"]
