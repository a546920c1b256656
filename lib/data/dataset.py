"""Training data from drive logs: frames at model resolution, sequences, augmentation, splits.

Frames are stored once (``FrameSet.frames``, already resized to the model input); a sample is
a row of ``FrameSet.index`` (T frame indices, oldest first) plus a brightness shift
(``FrameSet.shift``, grey levels, 0 for the original). The paper's x3 brightness augmentation
(original, +BRIGHTNESS_DELTA, -BRIGHTNESS_DELTA) is drawn per sample and epoch
(:class:`Photometric`, ``FrameSet.photometric``) instead of storing three index rows per
sample: the same augmentation in expectation at a third of the cost per epoch. The one
preprocessing chain, offline and live: :func:`to_real_format` (640x360 ->
rows 180:360 -> 224x224, as the authors made their real frames; other sizes: the same 32:9
bottom band) -> :func:`resize_frame` -> :func:`normalize` (z-score with statistics of the
training split).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.data.log import CAMERAS, DriveLog, parallel_map
from lib.data.photometric import Photometric, describe_photometric, grey_luts
from lib.errors import DataError

MIN_STD = 1.0
"""Floor of the z-score standard deviation, grey levels (a flat channel maps to 0)."""


# --------------------------------------------------------------------------------------------
# The preprocessing chain
# --------------------------------------------------------------------------------------------
def _check_image(img, what: str) -> np.ndarray:
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise DataError(f"{what}: image of {img.dtype} {img.shape}: expected (H, W, 3) uint8 BGR")
    return img


def crop_box(h: int, w: int) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the band :func:`to_real_format` keeps of an h x w frame."""
    r0, r1 = config.REAL_CROP_ROWS
    aspect = config.FRAME_W / (r1 - r0)            # 640 / 180: the authors' band, 32:9
    band_h = int(round(w / aspect))
    if band_h <= h:                                # the bottom band, full width
        return h - max(band_h, 1), h, 0, w
    band_w = max(int(round(h * aspect)), 1)        # wider than 32:9: full height, centre
    c0 = (w - band_w) // 2
    return 0, h, c0, c0 + band_w


def to_real_format(img: np.ndarray) -> np.ndarray:
    """A camera frame of any size -> (224, 224, 3) uint8, the authors' real-frame format.

    The authors made their real frames from the 640x360 ZED frames as rows 180:360 (the lower
    half: ground and tape, no horizon) resized to 224x224 (cv2.INTER_AREA). Policy for every
    size (h, w), decided to keep the geometry of that rule:

    - a 224x224 frame is already in real format and passes unchanged (the same array);
    - any other square frame is a real-format frame at another resolution: resized to 224x224;
    - any other frame is a camera frame: the kept band is that of the frame scaled to 640 px
      wide keeping its aspect, then cut to its bottom 180 rows, i.e. the bottom ``round(w * 9 /
      32)`` rows over the full width (a 32:9 band; 640x360 -> rows 180:360 exactly, 640x480 ->
      rows 300:480, 1280x720 -> rows 360:720). A frame wider than 32:9 keeps its full height
      and the centre ``round(h * 32 / 9)`` columns. The band is resized to 224x224 with
      cv2.INTER_AREA in one step (no intermediate rescale), see :func:`crop_box`.

    The band therefore always has the authors' aspect and the same horizontal field of view as
    the frame; a camera with another vertical field of view or mounting sees a different strip
    of ground, which no crop can undo.
    """
    img = _check_image(img, "to_real_format")
    side = config.REAL_SIZE
    h, w = img.shape[:2]
    if (h, w) == (side, side):
        return img
    if h == w:
        return cv2.resize(img, (side, side), interpolation=cv2.INTER_AREA)
    r0, r1, c0, c1 = crop_box(h, w)
    return cv2.resize(img[r0:r1, c0:c1], (side, side), interpolation=cv2.INTER_AREA)


def resize_frame(img_224: np.ndarray, size_hw) -> np.ndarray:
    """(224, 224, 3) uint8 -> (h, w, 3) uint8, cv2.INTER_AREA (the one resize); same size passes."""
    img = _check_image(img_224, "resize_frame")
    h, w = int(size_hw[0]), int(size_hw[1])
    if h <= 0 or w <= 0:
        raise DataError(f"resize_frame: size {size_hw!r}: expected (height, width) > 0")
    if img.shape[:2] == (h, w):
        return img
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


def normalize(frames: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """(..., h, w, 3) uint8 -> (..., 3, h, w) float32 z-scored per channel (the one z-score)."""
    frames = np.asarray(frames)
    if frames.shape[-1:] != (3,):
        raise DataError(f"normalize: frames of shape {frames.shape}: expected (..., h, w, 3)")
    mean = np.asarray(mean, np.float32).reshape(3)
    inv = (1.0 / np.asarray(std, np.float32)).reshape(3)
    x = (frames.astype(np.float32) - mean) * inv
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))


def brightness(frames: np.ndarray, delta: int) -> np.ndarray:
    """uint8 frames shifted by ``delta`` grey levels, saturated to [0, 255] (the augmentation)."""
    if delta == 0:
        return frames
    lut = np.clip(np.arange(256) + int(delta), 0, 255).astype(np.uint8)
    return lut[frames]


def saturate_steering(steering: np.ndarray) -> np.ndarray:
    """Steering labels clipped to +-STEER_LIMIT rad, float32."""
    return np.clip(np.asarray(steering, np.float32), -config.STEER_LIMIT, config.STEER_LIMIT)


# --------------------------------------------------------------------------------------------
# FrameSet
# --------------------------------------------------------------------------------------------
@dataclass
class FrameSet:
    """Frames stored once at model resolution; samples index into them."""

    frames: np.ndarray
    """(N, h, w, 3) uint8 BGR, already resized to the model input."""
    labels: np.ndarray
    """(N,) float32 rad, saturated to +-STEER_LIMIT when asked."""
    index: np.ndarray
    """(M, T) int64: sample m uses frames index[m] (oldest first), label labels[index[m, -1]]."""
    camera: np.ndarray
    """(N,) str."""
    run: np.ndarray
    """(N,) str."""
    description: str
    """Short text: which logs, cameras, augmentation."""
    shift: np.ndarray | None = None
    """(M,) int16 brightness shift of each sample, grey levels (0 = original frames)."""
    stamps_ns: np.ndarray | None = None
    """(N,) int64 stamps of the frames."""
    sources: tuple = ()
    """Sources (bags / folders) of the logs, as resolved path strings."""
    photometric: "Photometric | None" = None
    """Augmentation drawn per sample and epoch by :class:`TorchFrames` (None: none)."""

    def __post_init__(self) -> None:
        if self.shift is None:
            self.shift = np.zeros(len(self.index), np.int16)

    def __len__(self) -> int:
        return int(self.index.shape[0])

    @property
    def seq_len(self) -> int:
        """Frames per sample, T."""
        return int(self.index.shape[1])

    @property
    def targets(self) -> np.ndarray:
        """(M,) float32 label of every sample (that of its last frame)."""
        return self.labels[self.index[:, -1]]

    def sample(self, m: int) -> np.ndarray:
        """(T, h, w, 3) uint8 frames of sample ``m``, brightness shift applied."""
        return brightness(self.frames[self.index[m]], int(self.shift[m]))

    def subset(self, rows: np.ndarray, description: str | None = None) -> "FrameSet":
        """The samples ``rows`` (frames shared, not copied)."""
        rows = np.asarray(rows, np.int64)
        return replace(self, index=self.index[rows], shift=self.shift[rows],
                       description=description or self.description)


def sequence_index(stamps_ns: np.ndarray, group: np.ndarray, seq_len: int,
                   max_gap_s: float) -> np.ndarray:
    """(M, T) windows of T consecutive frames of one group with no gap > max_gap_s between them.

    stamps_ns (N,) int64 and group (N,) int: frames in time order within each group's block.
    """
    n = len(stamps_ns)
    if seq_len == 1:
        return np.arange(n, dtype=np.int64)[:, None]
    step = np.diff(stamps_ns)
    breaks = np.concatenate([[True], (group[1:] != group[:-1]) | (step > max_gap_s * 1e9)
                             | (step < 0)])
    segment = np.cumsum(breaks)
    last = np.arange(seq_len - 1, n)
    ok = segment[last] == segment[last - (seq_len - 1)]
    return last[ok][:, None] + np.arange(-(seq_len - 1), 1)[None, :]


def build_frameset(logs, size_hw, seq_len: int = 1, camera: str = "both", saturate: bool = True,
                   augment=False, max_gap: float = config.SEQ_MAX_GAP, *,
                   threads: int | None = None, progress: bool = False,
                   prepared: bool = False) -> FrameSet:
    """A FrameSet from DriveLogs: frames resized to ``size_hw``, samples of ``seq_len`` frames.

    Sequences are consecutive frames of one camera of one log; a gap longer than ``max_gap``
    nominal frame periods (config.DT) breaks them. ``augment`` (True: the paper's x3 brightness,
    or a :class:`Photometric`) is drawn per sample and epoch by :class:`TorchFrames`.
    ``prepared``: the logs' images are already at ``size_hw`` (the frame cache's logs,
    :mod:`lib.data.framecache`) and are only gathered.
    """
    logs = [logs] if isinstance(logs, DriveLog) else list(logs)
    if not logs:
        raise DataError("build_frameset: no drive logs given")
    if camera not in CAMERAS:
        raise DataError(f"build_frameset: camera {camera!r}: choose one of {', '.join(CAMERAS)}")
    if not (isinstance(seq_len, (int, np.integer)) and seq_len >= 1):
        raise DataError(f"build_frameset: seq_len {seq_len!r}: expected an integer >= 1")
    size_hw = (int(size_hw[0]), int(size_hw[1]))
    parts, groups = [], []
    for g, log in enumerate(logs):
        if not isinstance(log, DriveLog):
            raise DataError(f"build_frameset: {type(log).__name__} is not a DriveLog")
        keep = np.ones(len(log), bool) if camera == "both" else log.camera == camera
        if not keep.any():
            raise DataError(f"{log.source}: no frames of camera {camera!r} "
                            f"(it has {', '.join(sorted(set(log.camera))) or 'none'})")
        idx = np.flatnonzero(keep)
        idx = idx[np.lexsort((log.stamps_ns[idx], log.camera[idx]))]
        parts.append((log, idx))
        cams = log.camera[idx]
        groups.append(g * 1000 + np.unique(cams, return_inverse=True)[1])
    n = sum(len(idx) for _, idx in parts)
    frames = np.empty((n, *size_hw, 3), np.uint8)
    starts = np.cumsum([0] + [len(idx) for _, idx in parts])
    jobs = [(log, i, j) for (log, idx), start in zip(parts, starts)
            for j, i in enumerate(idx, start)]

    def convert(job) -> None:
        log, i, j = job
        try:
            frames[j] = resize_frame(to_real_format(log.images[i]), size_hw)
        except DataError as exc:
            raise DataError(f"{log.source}: frame {i}: {exc}") from None

    if prepared:
        for (log, idx), start in zip(parts, starts):
            if tuple(log.images.shape[1:3]) != size_hw:
                raise DataError(f"{log.source}: prepared frames of {log.images.shape[1:3]}, "
                                f"not {size_hw}")
            frames[start:start + len(idx)] = log.images[idx]
    else:
        parallel_map(convert, jobs, threads, desc="frames", progress=progress)
    cat = (lambda key: np.concatenate([getattr(log, key)[idx] for log, idx in parts]))
    stamps, labels = cat("stamps_ns").astype(np.int64), cat("steering").astype(np.float32)
    if not np.all(np.isfinite(labels)):
        for log, idx in parts:
            bad = np.flatnonzero(~np.isfinite(np.asarray(log.steering[idx], np.float32)))
            if bad.size:
                raise DataError(f"{log.source}: {bad.size} steering label(s) not finite as "
                                f"float32, the first at frame {int(idx[bad[0]])} "
                                f"({float(log.steering[idx[bad[0]]])!r})")
    if saturate:
        labels = saturate_steering(labels)
    cams = cat("camera").astype(str)
    run = np.concatenate([np.full(len(idx), log.run or Path(log.source).name)
                          for log, idx in parts])
    index = sequence_index(stamps, np.concatenate(groups), int(seq_len), max_gap * config.DT)
    if len(index) == 0:
        raise DataError(f"build_frameset: no sequence of {seq_len} consecutive frames without a "
                        f"gap > {max_gap} frame periods in {len(logs)} log(s)")
    d = config.BRIGHTNESS_DELTA
    shift = np.zeros(len(index), np.int16)
    photometric = (augment if isinstance(augment, Photometric)
                   else Photometric(shifts=(0, d, -d)) if augment else None)
    names = sorted({str(r) for r in run})
    label_text = f"saturated to +-{config.STEER_LIMIT} rad" if saturate else "raw"
    desc = (f"{len(logs)} log(s) ({', '.join(names[:4])}{', ...' if len(names) > 4 else ''}); "
            f"camera {camera}; {n} frames {size_hw[1]}x{size_hw[0]}; {len(index)} samples of "
            f"{seq_len} frame(s); labels {label_text}"
            f"{'; ' + describe_photometric(photometric) if photometric else ''}")
    sources = tuple(dict.fromkeys(str(Path(log.source).resolve()) for log in logs))
    return FrameSet(frames, labels, index, cams, run, desc, shift, stamps, sources, photometric)


def split_train_val(frameset: FrameSet, val_frac: float = 0.15, seed: int = 0
                    ) -> tuple[FrameSet, FrameSet]:
    """Seeded random split of the samples into (train, val).

    Samples that end on the same frame (the brightness copies of one sample) go to the same
    side, so no augmented twin of a validation sample is trained on.
    """
    if not 0.0 <= val_frac < 1.0:
        raise DataError(f"split_train_val: val_frac {val_frac}: expected 0 <= val_frac < 1")
    ends, group = np.unique(frameset.index[:, -1], return_inverse=True)
    n_val = int(round(val_frac * len(ends)))
    if val_frac > 0 and len(ends) >= 2:
        n_val = min(max(n_val, 1), len(ends) - 1)
    if len(ends) - n_val < 1:
        raise DataError(f"split_train_val: {len(ends)} sample(s) cannot be split")
    perm = config.make_rng(seed, "split_train_val").permutation(len(ends))
    is_val = np.zeros(len(ends), bool)
    is_val[perm[:n_val]] = True
    val = is_val[group]
    return (frameset.subset(np.flatnonzero(~val), f"train: {frameset.description}"),
            frameset.subset(np.flatnonzero(val), f"val: {frameset.description}"))


def zscore_stats(frameset: FrameSet) -> tuple[np.ndarray, np.ndarray]:
    """(mean (3,), std (3,)) float32 per BGR channel, grey levels, over the samples' inputs.

    Every (frame, brightness shift) pair that some sample uses counts once, the shifts of the
    set's :class:`Photometric` included (each discrete shift with every sample: the statistics
    of the x3 augmentation); std is floored at MIN_STD. Call it on the training split only.
    """
    if len(frameset) == 0:
        raise DataError("zscore_stats: empty frame set")
    hist = np.zeros((3, 256), np.float64)
    values = np.arange(256, dtype=np.float64)
    extra = frameset.photometric.values() if frameset.photometric else [0]
    pairs = {}
    for s0 in np.unique(frameset.shift):
        for e in extra:
            pairs.setdefault(int(s0) + e, []).append(frameset.index[frameset.shift == s0])
    for s, parts in sorted(pairs.items()):
        used = np.unique(np.concatenate(parts))
        h = np.zeros((3, 256), np.float64)
        for start in range(0, len(used), 256):
            chunk = frameset.frames[used[start:start + 256]]
            flat = chunk.reshape(-1, chunk.shape[-2], 3)
            for c in range(3):
                h[c] += cv2.calcHist([flat], [c], None, [256], [0, 256]).ravel()
        shifted = np.clip(values + int(s), 0, 255).astype(np.int64)
        for c in range(3):
            hist[c] += np.bincount(shifted, weights=h[c], minlength=256)
    total = hist.sum(axis=1)
    mean = (hist * values).sum(axis=1) / total
    var = (hist * (values - mean[:, None]) ** 2).sum(axis=1) / total
    return mean.astype(np.float32), np.maximum(np.sqrt(var), MIN_STD).astype(np.float32)


def check_separate(test, train) -> None:
    """DataError if a test log's source is one of the training sources.

    ``test`` and ``train``: DriveLogs, FrameSets, paths, or lists of them.
    """
    def sources(items) -> dict:
        items = [items] if isinstance(items, (DriveLog, FrameSet, str, Path)) else list(items)
        out = {}
        for item in items:
            if isinstance(item, FrameSet):
                out.update({s: s for s in item.sources})
            else:
                src = item.source if isinstance(item, DriveLog) else item
                out[str(Path(src).resolve())] = str(src)
        return out

    train_sources = sources(train)
    if not train_sources:
        raise DataError("check_separate: no training sources to compare with")
    for resolved, shown in sources(test).items():
        if resolved in train_sources:
            raise DataError(f"{shown}: the test log is also a training source; a test set must "
                            "come from a separate recording")


# --------------------------------------------------------------------------------------------
# torch
# --------------------------------------------------------------------------------------------
try:
    import torch
    from torch.utils.data import Dataset as _TorchDataset
except ImportError:  # pragma: no cover - torch is part of the environment
    torch, _TorchDataset = None, object


class TorchFrames(_TorchDataset):
    """A FrameSet as a torch Dataset: item m -> (x (T, 3, h, w) float32 z-scored, y float32 rad).

    Batches are fetched whole (``__getitems__``: one gather of the uint8 frames and one lookup
    table per channel, the z-score folded in, bit-identical to :func:`normalize`), so an epoch
    runs from memory without a per-item float conversion. ``photometric`` (default: the
    frameset's) is drawn per sample and epoch from ``seed`` and the epoch set by
    :meth:`set_epoch` (1-based; the trainer calls it), so a resumed run draws the same.
    """

    def __init__(self, frameset: FrameSet, mean: np.ndarray, std: np.ndarray,
                 photometric: Photometric | None | bool = True, seed: int = 0):
        self.frameset = frameset
        self.mean = np.asarray(mean, np.float32)
        self.std = np.asarray(std, np.float32)
        self.targets = frameset.targets
        self.photometric = (frameset.photometric if photometric is True
                            else photometric or None)
        self.seed = int(seed)
        self._inv = (1.0 / self.std).reshape(3)
        self._draws: dict | None = None
        self.epoch = 0
        self._base = self._zluts(grey_luts(np.zeros(1)))[0]

    def set_epoch(self, epoch: int) -> None:
        """Draw the photometric change of every sample for ``epoch`` (no-op without one)."""
        self.epoch = int(epoch)
        self._draws = (self.photometric.draw(len(self), self.seed, self.epoch)
                       if self.photometric else None)

    def _zluts(self, grey: np.ndarray) -> np.ndarray:
        return (grey - self.mean.reshape(1, 3, 1)) * self._inv.reshape(1, 3, 1)

    def __len__(self) -> int:
        return len(self.frameset)

    def batch(self, rows) -> np.ndarray:
        """(B, T, 3, h, w) float32 inputs of samples ``rows``."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        fs = self.frameset
        u = fs.frames[fs.index[rows]]                      # (B, T, h, w, 3) uint8
        out = np.empty((len(rows), u.shape[1], 3, *u.shape[2:4]), np.float32)
        shift = fs.shift[rows].astype(np.float64)
        if self.photometric and self._draws is None:
            self.set_epoch(max(self.epoch, 1))
        d = self._draws
        if d is not None:
            shift = shift + d["shift"][rows]
        if d is not None and self.photometric.affine:
            luts = self._zluts(grey_luts(shift, d["contrast"][rows], d["gain"][rows]))
            groups = [(np.array([b]), luts[b]) for b in range(len(rows))]
        else:
            uniq, inv = np.unique(shift, return_inverse=True)
            luts = [self._base if v == 0 else self._zluts(grey_luts([v]))[0] for v in uniq]
            groups = [(np.flatnonzero(inv == k), luts[k]) for k in range(len(uniq))]
        for sel, lut in groups:
            for c in range(3):
                out[sel, :, c] = lut[c][u[sel, ..., c]]
        return out

    def __getitems__(self, rows):
        """The samples ``rows`` as (x, y) views of one batch (the default collate stacks them)."""
        rows = [int(m) for m in rows]
        x = torch.from_numpy(self.batch(rows))
        y = torch.from_numpy(np.ascontiguousarray(self.targets[rows], np.float32))
        return list(zip(x, y))

    def __getitem__(self, m: int):
        return self.__getitems__([m])[0]


__all__ = ["FrameSet", "Photometric", "TorchFrames", "describe_photometric", "brightness", "build_frameset", "check_separate",
           "crop_box", "normalize", "resize_frame", "saturate_steering", "sequence_index",
           "split_train_val", "to_real_format", "zscore_stats"]
