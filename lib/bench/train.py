"""Training throughput: samples/s of one epoch per model, the old data path against the new.

Run ``python -m lib bench train [--frames N] [--threads 2]``. Each model at the default
profile's input size trains one epoch of ``N`` samples (default 192, batch 64, Adam, MSE) on
synthetic frames, twice, interleaved per model:

- *before*: the old path, one item at a time (brightness LUT on uint8, :func:`normalize` to
  float32, torch's default collate), and for the CNN the x3 brightness stored as three index
  rows per sample (an epoch is 3N samples);
- *after*: :class:`lib.data.dataset.TorchFrames` (a batch gathered at once, one lookup table
  per channel with the z-score folded in), the x3 brightness drawn per sample and epoch (an
  epoch is N samples).

Printed: wall and CPU seconds of the epoch, samples/s, and the "x3-equivalent" speed-up of an
epoch that covers the same augmentation. The machine is shared: read the CPU columns.
"""
from __future__ import annotations

import time

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from lib import config
from lib.data.dataset import FrameSet, TorchFrames, brightness, normalize
from lib.data.photometric import Photometric
from lib.learning.train import profile_model_cfg
from lib.models import build_model
from lib.study.report import markdown_table

DEFAULT_SAMPLES = 192
"""Samples per timed epoch when ``--frames`` is not given."""
MODELS = (("cnn", {}), ("cnn_lstm", {}), ("cnn_node rk4 (a)", {"method": "rk4", "mode": "a"}))
"""The models timed, with their Table I configuration."""


def add_arguments(parser) -> None:
    """No options beyond the shared ``--frames`` and ``--threads`` of ``python -m lib bench``."""


class _OldItems(Dataset):
    """The pre-issue-14 TorchFrames: one item at a time, float conversion per item."""

    def __init__(self, fs: FrameSet, shifts: np.ndarray, mean, std):
        self.fs, self.shifts, self.mean, self.std = fs, shifts, mean, std
        self.targets = fs.targets

    def __len__(self) -> int:
        return len(self.fs.index)

    def __getitem__(self, m):
        frames = brightness(self.fs.frames[self.fs.index[m]], int(self.shifts[m]))
        return (torch.from_numpy(normalize(frames, self.mean, self.std)),
                torch.tensor(self.targets[m], dtype=torch.float32))


def _frameset(n: int, hw, seq_len: int) -> FrameSet:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n + seq_len, *hw, 3), dtype=np.uint8)
    index = np.arange(n)[:, None] + np.arange(seq_len)[None, :]
    labels = rng.uniform(-0.3, 0.3, n + seq_len).astype(np.float32)
    cams = np.full(n + seq_len, "left")
    return FrameSet(frames, labels, index, cams, cams, "bench", stamps_ns=np.arange(n + seq_len))


def _epoch(model, dataset, batch: int = 64) -> tuple[float, float, int]:
    """(wall s, CPU s, samples) of one training epoch over ``dataset``."""
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    loader = DataLoader(dataset, batch_size=batch, shuffle=True,
                        generator=torch.Generator().manual_seed(0))
    if hasattr(dataset, "set_epoch"):
        dataset.set_epoch(1)
    model.train()
    t0, c0 = time.perf_counter(), time.process_time()
    for x, y in loader:
        opt.zero_grad()
        torch.nn.functional.mse_loss(model(x).reshape(-1), y).backward()
        opt.step()
    return time.perf_counter() - t0, time.process_time() - c0, len(dataset)


def _data_only(dataset, batch: int = 64) -> float:
    """CPU s of fetching every batch of ``dataset`` (no model)."""
    if hasattr(dataset, "set_epoch"):
        dataset.set_epoch(1)
    c0 = time.process_time()
    for _ in DataLoader(dataset, batch_size=batch, shuffle=False):
        pass
    return time.process_time() - c0


def main(args) -> int:
    """Print the before / after table; return 0."""
    threads = int(getattr(args, "threads", 1) or 1)
    n = int(getattr(args, "frames", None) or DEFAULT_SAMPLES)
    torch.set_num_threads(threads)
    profile = config.get_profile("default")
    d = config.BRIGHTNESS_DELTA
    mean, std = np.full(3, 120, np.float32), np.full(3, 50, np.float32)
    rows = []
    for label, cfg in MODELS:
        name = label.split()[0]
        config.seed_everything(0)
        model = build_model(name, **profile_model_cfg(name, dict(cfg), profile))
        fs = _frameset(n, model.input_hw, model.seq_len)
        x3 = name == "cnn"   # the CNN trains on the x3 brightness
        old_fs = FrameSet(fs.frames, fs.labels, np.tile(fs.index, (3 if x3 else 1, 1)), fs.camera,
                          fs.run, fs.description, stamps_ns=fs.stamps_ns)
        shifts = np.repeat(np.array([0, d, -d] if x3 else [0]), n)
        old = _OldItems(old_fs, shifts, mean, std)
        new = TorchFrames(fs, mean, std, Photometric((0, d, -d)) if x3 else None, seed=0)
        before, after = _epoch(model, old), _epoch(model, new)
        rows.append({"model": f"{label} {model.seq_len}x{model.input_hw[0]}x{model.input_hw[1]}",
                     "before: epoch CPU s": before[1], "before: samples": before[2],
                     "before: samples/s (CPU)": before[2] / before[1],
                     "after: epoch CPU s": after[1], "after: samples": after[2],
                     "after: samples/s (CPU)": after[2] / after[1],
                     "data CPU s/1000 before": 1000 * _data_only(old) / len(old),
                     "data CPU s/1000 after": 1000 * _data_only(new) / len(new),
                     "epoch speed-up (same augmentation)": before[1] / after[1],
                     "wall before/after s": f"{before[0]:.1f}/{after[0]:.1f}"})
    print(f"Training epoch, batch 64, {threads} thread(s), {n} samples per epoch (the CNN's old "
          f"epoch: 3 x {n}, its x3 brightness stored as rows); synthetic frames at the default "
          "profile's input sizes; CPU seconds of this process")
    print(markdown_table(rows))
    return 0
