"""Offline evaluation (metrics, predictions, reference baselines, Fig. 4 plot) and ModelPolicy.

:class:`ModelPolicy` turns any checkpoint into a controller for ``lib.sim.world.run_closed_loop``:
it feeds live 640x360 frames through exactly the offline preprocessing (``to_real_format`` ->
``resize_frame`` -> ``normalize`` of :mod:`lib.data.dataset`), buffers the model's ``seq_len``
frames, saturates the output to the checkpoint's steering limit and times every step.
"""
from __future__ import annotations

import collections
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from lib.progress import tqdm

from lib import config
from lib.checkpoint import load_checkpoint
from lib.errors import DataError

CAMERAS = ("both", "left", "right")
"""Lens choices of the data commands."""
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
    from torch.utils.data import DataLoader

    from lib.data.dataset import TorchFrames

    loader = DataLoader(TorchFrames(frameset, mean, std), batch_size=batch_size, shuffle=False)
    pred, _ = predict_loader(model, loader, progress=progress and len(loader) >= _PROGRESS_MIN_BATCHES)
    return pred


def read_logs(path, camera: str = "both", progress: bool = False, max_frames: int = 0):
    """The DriveLog of one bag or real folder, with the lenses ``camera`` asks for.

    Bags: "left" / "right" read that ZED topic; "both" reads both ZED topics, or the bag's one
    image topic when it has not the ZED names (e.g. the authors' ``rgb_raw`` topic). Real
    folders: at most ``max_frames`` frames per camera (0 = all).
    """
    from lib.data import read_drive_log, read_real_folder
    from lib.data.bags import bag_format
    from lib.errors import BagError

    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag or folder")
    if camera not in CAMERAS:
        raise DataError(f"{path}: camera={camera!r}, choose one of {', '.join(CAMERAS)}")
    if bag_format(path) == "real":
        return read_real_folder(path, camera=camera, max_frames=max_frames, progress=progress)
    if camera != "both":
        return read_drive_log(path, config.TOPIC_LEFT if camera == "left" else config.TOPIC_RIGHT,
                              progress=progress)
    try:
        return read_drive_log(path, [config.TOPIC_LEFT, config.TOPIC_RIGHT], progress=progress)
    except BagError:
        return read_drive_log(path, progress=progress)


def load_logs(data, camera: str = "both", progress: bool = False, max_frames: int = 0):
    """``data`` (a path, a DriveLog, a list of them, or a FrameSet) as a list of DriveLogs, or the FrameSet."""
    from lib.data.dataset import FrameSet

    if isinstance(data, FrameSet):
        return data
    items = data if isinstance(data, (list, tuple)) else [data]
    if not items:
        raise DataError("no drive logs given")
    return [read_logs(x, camera, progress, max_frames) if isinstance(x, (str, Path)) else x
            for x in items]


def checkpoint_frameset(ckpt: dict, logs_or_frameset, camera: str = "both", progress: bool = False):
    """The FrameSet a checkpoint expects (its input size, sequence length and label saturation)."""
    from lib.data.dataset import build_frameset

    pre = ckpt["preprocess"]
    hw, seq_len, sat = tuple(pre["input_hw"]), int(pre["seq_len"]), ckpt.get("label_saturation")
    data = load_logs(logs_or_frameset, camera, progress)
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
                        progress: bool = True) -> dict:
    """Metrics of the checkpoint at ``path`` on logs (paths or DriveLogs) or a FrameSet."""
    model, ckpt = load_checkpoint(path)
    fs = checkpoint_frameset(ckpt, logs_or_frameset, camera, progress)
    pre = ckpt["preprocess"]
    pred = predict(model, fs, np.float32(pre["mean"]), np.float32(pre["std"]), batch_size, progress)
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


class ModelPolicy:
    """A trained model as a simulator controller: ``policy(obs) -> steering (rad)``.

    Sequence models see the last ``seq_len`` frames, oldest first; at the start (and after
    :meth:`reset`) the buffer is filled by repeating the first frame, so the first command
    needs no warm-up. Models with per-frame trunk features (``frame_features``) buffer those
    (T, 50) instead of frames, so each call runs the trunk once (``encode`` + ``forward_features``,
    equal to ``model(x)`` up to float rounding); the stacked layout re-runs its trunk each call. ``timings_ms`` holds the wall time of every call (preprocessing and
    forward pass), ms.
    """

    def __init__(self, model: torch.nn.Module, preprocess: dict, lens: str = "left",
                 saturation: float | None = config.STEER_LIMIT, name: str = "model"):
        if lens not in ("left", "right"):
            raise DataError(f"ModelPolicy: lens must be 'left' or 'right', not {lens!r}")
        self.model = model.eval()
        self.lens = lens
        self.cameras = (lens,)
        self.name = name
        self.input_hw = tuple(int(v) for v in preprocess["input_hw"])
        self.seq_len = int(preprocess["seq_len"])
        self.mean = np.asarray(preprocess["mean"], np.float32)
        self.std = np.asarray(preprocess["std"], np.float32)
        self.saturation = saturation
        self.cache_features = bool(getattr(model, "frame_features", False)) and self.seq_len > 1
        """Sequence models with per-frame features keep the last seq_len trunk features, not frames."""
        self._buffer: collections.deque = collections.deque(maxlen=self.seq_len)
        self.timings_ms: list[float] = []

    @classmethod
    def from_checkpoint(cls, path, lens: str = "left", expect_model: str | None = None) -> "ModelPolicy":
        """The policy of the checkpoint at ``path`` (its preprocessing and saturation)."""
        model, ckpt = load_checkpoint(path, expect_model)
        return cls(model, ckpt["preprocess"], lens=lens, saturation=ckpt.get("label_saturation"),
                   name=f"{ckpt['model_name']}:{Path(path).name}")

    def reset(self) -> None:
        """Forget the frame buffer and the timings (a new run)."""
        self._buffer.clear()
        self.timings_ms.clear()

    @property
    def mean_ms(self) -> float:
        """Mean wall time per call, ms (nan before the first call)."""
        return float(np.mean(self.timings_ms)) if self.timings_ms else float("nan")

    def preprocess(self, frame: np.ndarray) -> torch.Tensor:
        """A live (360, 640, 3) uint8 BGR frame (or a 224x224 one) -> the model input (3, h, w) float32."""
        from lib.data.dataset import normalize, resize_frame, to_real_format

        small = resize_frame(to_real_format(frame), self.input_hw)
        return torch.from_numpy(np.ascontiguousarray(normalize(small, self.mean, self.std)))

    def __call__(self, obs) -> float:
        """Steering angle (rad, saturated) for an Observation (or a bare BGR frame)."""
        t0 = time.perf_counter()
        frame = obs if isinstance(obs, np.ndarray) else getattr(obs, self.lens)
        if frame is None:
            raise DataError(f"{self.name}: the observation has no {self.lens!r} frame")
        with torch.no_grad(), torch.inference_mode():
            x = self.preprocess(frame)
            if self.cache_features:           # the trunk runs on the newest frame only
                x = self.model.encode(x[None])[0]
            if not self._buffer:
                self._buffer.extend([x] * self.seq_len)
            else:
                self._buffer.append(x)
            batch = torch.stack(tuple(self._buffer))[None]
            out = self.model.forward_features(batch) if self.cache_features else self.model(batch)
            u = float(out.reshape(-1)[0])
        if self.saturation is not None:
            u = float(np.clip(u, -self.saturation, self.saturation))
        self.timings_ms.append((time.perf_counter() - t0) * 1e3)
        return u


def _cmd_evaluate(args) -> int:
    """``python -m lib evaluate``: score a checkpoint on drive logs."""
    result = evaluate_checkpoint(args.model, list(args.data), camera=args.camera,
                                 progress=not args.json)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"{result['model_name']} {args.model} on {result['data']}: MSE {result['mse']:.3e} "
              f"rad^2, RMSE {result['rmse_deg']:.2f} deg, {result['within_5deg']:.1f} % within "
              f"{WITHIN_DEG:g} deg (n={result['n']})")
    return 0


def register(subparsers) -> None:
    """Add ``evaluate`` to the command line."""
    p = subparsers.add_parser("evaluate", help="score a checkpoint on drive logs",
                              description="MSE, RMSE and %% within 5 degrees of a checkpoint on "
                              "bags or real folders, with the checkpoint's own preprocessing.")
    p.add_argument("--model", required=True, type=Path, metavar="PATH.pt")
    p.add_argument("--data", required=True, nargs="+", type=Path, metavar="BAG_OR_FOLDER")
    p.add_argument("--camera", choices=CAMERAS, default="both")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cmd_evaluate)
