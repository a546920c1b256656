"""Offline evaluation: metrics, predictions, reference baselines and the Fig. 4 plot.

A checkpoint is scored with its own preprocessing (:func:`checkpoint_frameset`); the live
counterpart, a checkpoint driving the simulator, is :class:`lib.control.policy.ModelPolicy`.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from lib import config
from lib.data.dataset import TorchFrames, build_frameset
from lib.data.sources import load_logs
from lib.errors import CheckpointError, DataError
from lib.models.checkpoint import load_checkpoint
from lib.progress import tqdm

WITHIN_DEG = 5.0
"""Tolerance of the paper's "within 5 degrees" score, degrees."""
_PROGRESS_MIN_BATCHES = 4
"""Show a progress bar when a prediction takes at least this many batches."""


def metrics(pred, true) -> dict:
    """Scores of predictions ``pred`` against labels ``true`` (both (M,) rad).

    Returns ``mse`` (rad^2), ``rmse_deg`` (degrees), ``within_5deg`` (% of samples with
    |pred - true| <= 5 degrees) and ``n``.
    """
    pred = np.asarray(pred, dtype=np.float64).reshape(-1)
    true = np.asarray(true, dtype=np.float64).reshape(-1)
    if pred.shape != true.shape:
        raise DataError(f"metrics: {pred.size} predictions for {true.size} labels")
    if pred.size == 0:
        raise DataError("metrics: no samples to score")
    err = pred - true
    mse = float(np.mean(err ** 2))
    return {"mse": mse, "rmse_deg": config.deg(math.sqrt(mse)),
            "within_5deg": float(100.0 * np.mean(np.degrees(np.abs(err)) <= WITHIN_DEG)),
            "n": int(pred.size)}


def sample_labels(frameset_or_labels) -> np.ndarray:
    """The (M,) float32 labels of a FrameSet's samples (label of each sample's last frame), or the array given."""
    if hasattr(frameset_or_labels, "targets"):
        return np.asarray(frameset_or_labels.targets, np.float32)
    return np.asarray(frameset_or_labels, np.float32).reshape(-1)


@torch.no_grad()
def predict_loader(model, loader, progress: bool = False, desc: str = "predict") -> tuple[np.ndarray, np.ndarray]:
    """Predictions and labels over a loader of ``(x, y)``: two (M,) float32 arrays, rad (eval mode)."""
    was_training = model.training
    model.eval()
    preds, labels = [], []
    try:
        for x, y in tqdm(loader, desc=desc, leave=False, nested=True,
                     disable=not progress or len(loader) < 2):
            preds.append(model(x).reshape(-1).float().numpy())
            labels.append(np.asarray(y, dtype=np.float32).reshape(-1))
    finally:
        model.train(was_training)
    return np.concatenate(preds), np.concatenate(labels)


def predict(model: torch.nn.Module, frameset, mean, std, batch_size: int = 256,
            progress: bool = True) -> np.ndarray:
    """The model's (M,) float32 predictions (rad) for every sample of ``frameset`` (eval, no grad)."""
    loader = DataLoader(TorchFrames(frameset, mean, std), batch_size=batch_size, shuffle=False)
    pred, _ = predict_loader(model, loader, progress=progress and len(loader) >= _PROGRESS_MIN_BATCHES)
    return pred


def checkpoint_frameset(ckpt: dict, logs_or_frameset, camera: str = "both", progress: bool = False,
                        topics: dict | None = None):
    """The FrameSet a checkpoint expects (its input size, sequence length and label saturation).

    ``topics``: keywords for :func:`lib.data.sources.load_logs` (image_topic, steering_topic,
    max_skew_s) when bags are read from paths.
    """
    pre = ckpt["preprocess"]
    hw, seq_len, sat = tuple(pre["input_hw"]), int(pre["seq_len"]), ckpt.get("label_saturation")
    data = load_logs(logs_or_frameset, camera, progress, **(topics or {}))
    if isinstance(data, list):
        fs = build_frameset(data, hw, seq_len=seq_len, camera=camera,
                            saturate=sat == config.STEER_LIMIT, progress=progress)
    else:
        fs = data
        if tuple(fs.frames.shape[1:3]) != hw or fs.seq_len != seq_len:
            raise DataError(f"frameset of {fs.seq_len} x {fs.frames.shape[1:3]} frames does not "
                            f"match the checkpoint's {seq_len} x {hw}")
    if sat is not None and not np.all(np.abs(fs.labels) <= sat):  # the checkpoint's saturation
        fs = dataclasses.replace(fs, labels=np.clip(fs.labels, -sat, sat).astype(np.float32),
                                 description=f"{fs.description}; labels clipped to +-{sat:g} rad")
    return fs


def evaluate_checkpoint(path, logs_or_frameset, camera: str = "both", batch_size: int = 256,
                        progress: bool = True, topics: dict | None = None) -> dict:
    """Metrics of the checkpoint at ``path`` on logs (paths or DriveLogs) or a FrameSet.

    The checkpoint is loaded and checked before any data is read (no bar starts for a bad file);
    predictions that are not finite are a CheckpointError, never a NaN score.
    """
    model, ckpt = load_checkpoint(path)
    fs = checkpoint_frameset(ckpt, logs_or_frameset, camera, progress, topics)
    pre = ckpt["preprocess"]
    pred = predict(model, fs, np.float32(pre["mean"]), np.float32(pre["std"]), batch_size, progress)
    bad = int(np.count_nonzero(~np.isfinite(pred)))
    if bad:
        raise CheckpointError(f"{path}: the model predicts NaN or infinite steering for {bad} of "
                              f"{pred.size} samples of {fs.description}")
    return {**metrics(pred, sample_labels(fs)), "model_name": ckpt["model_name"],
            "checkpoint": str(path), "data": fs.description}


def constant_baseline(train_labels, test_labels) -> dict:
    """Metrics of predicting the training mean everywhere (labels as arrays or FrameSets)."""
    train, test = sample_labels(train_labels), sample_labels(test_labels)
    if train.size == 0:
        raise DataError("constant_baseline: no training labels")
    return metrics(np.full_like(test, train.astype(np.float64).mean()), test)


def previous_label_baseline(frameset) -> dict:
    """Metrics of copying the previous frame's true label (same camera and run): an oracle.

    Samples whose last frame is the first of its camera and run have no predecessor and are
    left out (``n`` counts the rest).
    """
    last = frameset.index[:, -1]
    prev = last - 1
    ok = prev >= 0
    prev_c = np.where(ok, prev, 0)
    ok &= (frameset.camera[prev_c] == frameset.camera[last]) & (frameset.run[prev_c] == frameset.run[last])
    labels = np.asarray(frameset.labels, np.float32)
    return metrics(labels[prev_c[ok]], labels[last[ok]])


def plot_predictions(true, pred, title: str = "", dt: float | None = config.DT):
    """Prediction and truth (rad) over the test sequence, as the paper's Fig. 4: a Figure.

    The x axis is time in s (sample index x ``dt``), or the sample index when ``dt`` is None.
    """
    from matplotlib.figure import Figure

    true, pred = sample_labels(true), np.asarray(pred, np.float32).reshape(-1)
    m = metrics(pred, true)
    x = np.arange(true.size) * dt if dt else np.arange(true.size)
    fig = Figure(figsize=(9, 3.2))
    ax = fig.subplots()
    ax.plot(x, true, lw=1.2, color="k", label="true")
    ax.plot(x, pred, lw=1.0, color="tab:red", alpha=0.85, label="predicted")
    ax.set_xlabel("time (s)" if dt else "sample")
    ax.set_ylabel("steering (rad)")
    ax.set_title(f"{title + ': ' if title else ''}MSE {m['mse']:.3e} rad², "
                 f"{m['within_5deg']:.1f} % within {WITHIN_DEG:g}°")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right")
    fig.tight_layout()
    return fig
