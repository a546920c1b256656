"""Training for every model: Adam on the MSE loss, best-validation checkpoint, exact resume.

:func:`train_model` trains any ``nn.Module`` mapping ``(B, T, 3, H, W) -> (B,)`` on torch
Datasets of ``(x (T, 3, H, W) float32, y float32 rad)``. It keeps the best-validation model at
``out`` (:mod:`lib.models.checkpoint` format) and, every epoch, a resumable state at
``out.with_suffix(".last.pt")`` (model, optimizer, epoch, history, best validation loss, RNG
states), so a second call with more epochs continues where the first stopped and gives the
same weights, bit for bit, as one uninterrupted run. :func:`fit` is the one-call recipe of the
notebooks and ``python -m lib train``: logs -> frameset -> seeded 85/15 split -> z-score stats on
the training split -> train -> checkpoint.
"""
from __future__ import annotations

import contextlib
import copy
import math
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from lib import config
from lib.data.dataset import FrameSet, TorchFrames, build_frameset, split_train_val, zscore_stats
from lib.data.sources import load_logs
from lib.errors import CheckpointError, ConfigError, DataError
from lib.learning.evaluate import metrics, predict_loader
from lib.models import build_model
from lib.models.checkpoint import (CROP_TEXT, atomic_torch_save, plain, read_checkpoint, safe_load,
                                   save_checkpoint)
from lib.progress import tqdm

LAST_SUFFIX = ".last.pt"
"""Suffix of the resumable training state next to the best checkpoint."""
_META_KEYS = {"model_name", "model_cfg", "preprocess", "label_saturation", "data_description",
              "init", "profile"}


@dataclass
class TrainResult:
    """What :func:`train_model` returns; ``model`` holds the best-validation weights (eval mode)."""

    model: torch.nn.Module
    history: list[dict]
    """One dict per epoch: epoch (1-based), train_loss, val_loss (MSE, rad^2), seconds."""
    best_epoch: int
    best_val_loss: float
    """Validation MSE of the best epoch, rad^2."""
    val_metrics: dict
    """:func:`lib.learning.evaluate.metrics` of the best epoch on the validation set."""
    checkpoint: Path
    last_state: Path
    epochs_run: list[int] = field(default_factory=list)
    """Epochs trained by this call (empty when the state on disk was already complete)."""
    resumed_from: int = 0
    """Epoch the run continued from (0 = a fresh start)."""


def last_state_path(out) -> Path:
    """The resumable state that belongs to the checkpoint ``out`` (``x.pt`` -> ``x.last.pt``)."""
    return Path(out).with_suffix(LAST_SUFFIX)


@contextlib.contextmanager
def _deterministic():
    """Turn on torch's deterministic algorithms (warn only) for the duration of the block."""
    before, warn = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before, warn_only=warn)


def _rng_states(loader_gen: torch.Generator) -> dict:
    """Every RNG state a training epoch can touch, as tensors and plain values."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    return {"torch": torch.get_rng_state(), "loader": loader_gen.get_state(),
            "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *map(plain, np_state[2:])],
            "python": [py_state[0], list(py_state[1]), py_state[2]]}


def _set_rng_states(states: dict, loader_gen: torch.Generator) -> None:
    """Restore the states saved by :func:`_rng_states`."""
    torch.set_rng_state(states["torch"])
    loader_gen.set_state(states["loader"])
    name, keys, *rest = states["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), *rest))
    version, internal, gauss = states["python"]
    random.setstate((version, tuple(internal), gauss))


def _fingerprint(model, meta: dict, lr, batch_size, seed, n_train, n_val) -> dict:
    """What must match for a saved state to be continued (everything but the epoch count)."""
    shapes = [list(p.shape) for p in model.state_dict().values()]
    return plain({"model_name": meta["model_name"], "model_cfg": meta["model_cfg"],
                  "preprocess": meta["preprocess"], "data_description": meta.get("data_description", ""),
                  "init": meta.get("init", "scratch"), "lr": float(lr), "batch_size": int(batch_size),
                  "seed": int(seed), "n_train": int(n_train), "n_val": int(n_val), "shapes": shapes})


def _load_last(last: Path, fingerprint: dict) -> dict | None:
    """The resumable state at ``last`` when it exists and belongs to ``fingerprint``, else None."""
    if not last.exists():
        return None
    try:
        state = read_state(last)
    except CheckpointError as exc:
        raise CheckpointError(f"{exc}; delete it or train with resume=False (--fresh)") from None
    if state["fingerprint"] != fingerprint:
        differ = sorted(k for k in fingerprint if state["fingerprint"].get(k) != fingerprint[k])
        tqdm.write(f"{last}: saved for another configuration (differs in {', '.join(differ)}); "
                   "starting afresh")
        return None
    return state


def read_state(last) -> dict:
    """The resumable training state at ``last`` (a CheckpointError when unusable)."""
    state = safe_load(last)
    if not isinstance(state, dict) or state.get("format") != "racecar-il-train-state":
        raise CheckpointError(f"{last}: not a racecar-il training state")
    return state


def _train_epoch(model, loader, optimizer, progress: bool, desc: str) -> float:
    """One pass of Adam over ``loader``; the sample-weighted mean training MSE, rad^2."""
    model.train()
    total, count = 0.0, 0
    for x, y in tqdm(loader, desc=desc, leave=False, nested=True,
                     disable=not progress or len(loader) < 2):
        optimizer.zero_grad(set_to_none=True)
        pred = model(x).reshape(-1)
        loss = torch.nn.functional.mse_loss(pred, y.reshape(-1).to(pred.dtype))
        loss.backward()
        optimizer.step()
        total += float(loss.detach()) * len(y)
        count += len(y)
    return total / count


def train_model(model: torch.nn.Module, train_set, val_set, *, epochs: int, batch_size: int,
                lr: float, seed: int, out, resume: bool = True, progress: bool = True,
                meta: dict) -> TrainResult:
    """Train ``model`` (Adam, MSE) for ``epochs``; keep the best-validation checkpoint at ``out``.

    ``meta`` holds the :func:`lib.models.checkpoint.save_checkpoint` fields (model_name, model_cfg,
    preprocess, and optionally label_saturation, data_description, init, profile). With
    ``resume`` a state saved for the same configuration continues from its last epoch.
    """
    out = Path(out)
    last = last_state_path(out)
    if out.suffix != ".pt":
        raise ConfigError(f"{out}: a checkpoint path must end in .pt")
    unknown, missing = set(meta) - _META_KEYS, {"model_name", "model_cfg", "preprocess"} - set(meta)
    if unknown or missing:
        raise ConfigError(f"train_model meta: unknown keys {sorted(unknown)}, missing {sorted(missing)}")
    if len(train_set) == 0 or len(val_set) == 0:
        raise DataError(f"{out}: empty training ({len(train_set)}) or validation ({len(val_set)}) set")
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise ConfigError(f"{out}: need epochs >= 1, batch_size >= 1, lr > 0 "
                          f"(got {epochs}, {batch_size}, {lr})")

    fingerprint = _fingerprint(model, meta, lr, batch_size, seed, len(train_set), len(val_set))
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    loader_gen = config.torch_generator(seed, "train-loader")
    state = _load_last(last, fingerprint) if resume else None
    history, best_val, best_epoch, best_metrics, best_state, start = [], math.inf, 0, {}, None, 0
    if state is None:
        torch.manual_seed(int(config.make_rng(seed, "train-torch").integers(0, 2**62)))  # dropout
    else:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        _set_rng_states(state["rng"], loader_gen)
        history, start = state["history"], state["epoch"]
        best_val, best_epoch, best_metrics = state["best_val"], state["best_epoch"], state["best_metrics"]
        best_state = read_checkpoint(out, meta["model_name"])["state_dict"] if best_epoch else None

    # a last batch of one sample would break BatchNorm on a 1x1 feature map: drop it
    drop_last = len(train_set) > batch_size and len(train_set) % batch_size == 1
    train_loader = DataLoader(train_set, batch_size=batch_size, shuffle=True, generator=loader_gen,
                              num_workers=0, drop_last=drop_last)
    val_loader = DataLoader(val_set, batch_size=batch_size, shuffle=False, num_workers=0)
    if start > epochs:
        tqdm.write(f"{last}: already trained for {start} epochs (> {epochs} asked); returning its best "
                   "model (resume=False retrains)")
    epochs_run = []
    name = meta["model_name"]
    with _deterministic():
        bar = tqdm(range(start + 1, epochs + 1), desc=f"train {name}", initial=min(start, epochs),
                   total=epochs, unit="epoch", disable=not progress)
        for epoch in bar:
            t0 = time.perf_counter()
            train_loss = _train_epoch(model, train_loader, optimizer, progress, f"epoch {epoch}")
            m = metrics(*predict_loader(model, val_loader))
            history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": m["mse"],
                            "seconds": time.perf_counter() - t0})
            if m["mse"] < best_val:
                best_val, best_epoch, best_metrics = m["mse"], epoch, m
                best_state = copy.deepcopy(model.state_dict())
                save_checkpoint(out, model, **meta, history=history,
                                metrics={"val": best_metrics, "best_epoch": best_epoch})
            atomic_torch_save({"format": "racecar-il-train-state", "fingerprint": fingerprint,
                               "epoch": epoch, "model": model.state_dict(),
                               "optimizer": optimizer.state_dict(), "history": history,
                               "best_val": best_val, "best_epoch": best_epoch,
                               "best_metrics": best_metrics, "rng": _rng_states(loader_gen)}, last)
            epochs_run.append(epoch)
            bar.set_postfix(train=f"{train_loss:.3e}", val=f"{m['mse']:.3e}", best=best_epoch)
        bar.close()
    if best_state is None:
        raise DataError(f"{out}: no epoch gave a finite validation loss (training diverged?)")
    model.load_state_dict(best_state)
    model.eval()
    if epochs_run:  # the best checkpoint carries the whole history
        save_checkpoint(out, model, **meta, history=history,
                        metrics={"val": best_metrics, "best_epoch": best_epoch})
    return TrainResult(model=model, history=history, best_epoch=best_epoch, best_val_loss=best_val,
                       val_metrics=best_metrics, checkpoint=out, last_state=last,
                       epochs_run=epochs_run, resumed_from=start)


def plot_history(history: list[dict], title: str = ""):
    """Training and validation MSE (rad^2, log scale) against the epoch: a matplotlib Figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    epochs = [h["epoch"] for h in history]
    ax.plot(epochs, [h["train_loss"] for h in history], "o-", label="train")
    ax.plot(epochs, [h["val_loss"] for h in history], "s-", label="validation")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (rad²)")
    ax.set_title(title or "loss history")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def hyperparameters(model_name: str, profile: config.Profile) -> dict:
    """Epochs, batch size and learning rate of ``model_name`` in ``profile``."""
    cnn = model_name == "cnn"
    return {"epochs": profile.cnn_epochs if cnn else profile.seq_epochs,
            "batch_size": profile.cnn_batch if cnn else profile.seq_batch, "lr": profile.lr}


def profile_model_cfg(model_name: str, model_cfg: dict | None, profile: config.Profile) -> dict:
    """``model_cfg`` with the profile's input size filled in when it has none.

    cnn: ``cnn_input`` square (and ``pretrained="env"``: ImageNet weights when
    RACECAR_RESNET18_WEIGHTS is set); sequence models: ``seq_input``, or ``stacked_input`` per
    frame when the model stacks its frames into one tall image.
    """
    cfg = dict(model_cfg or {})
    if model_name == "cnn":
        cfg.setdefault("input_hw", [profile.cnn_input] * 2)
        cfg.setdefault("pretrained", "env")
    elif "input_hw" not in cfg:
        probe = build_model(model_name, **cfg, input_hw=list(profile.seq_input))
        cfg["input_hw"] = list(profile.stacked_input if getattr(probe, "stacked", False)
                               else profile.seq_input)
    return cfg


def training_split(data, model, camera: str = "both", augment: bool = False, seed: int = 0,
                   progress: bool = False):
    """(train FrameSet, val FrameSet, description) for ``model`` from DriveLogs or a FrameSet.

    The split is 85/15 by sample, seeded; brightness twins stay on one side, and the
    validation side keeps the original frames only (it measures what a test set would).
    """
    if isinstance(data, FrameSet):
        fs = data
        if tuple(fs.frames.shape[1:3]) != tuple(model.input_hw) or fs.seq_len != model.seq_len:
            raise DataError(f"frameset of {fs.seq_len} x {fs.frames.shape[1:3]} frames does not fit "
                            f"the model's {model.seq_len} x {tuple(model.input_hw)}")
    else:
        fs = build_frameset(data, model.input_hw, seq_len=model.seq_len, camera=camera,
                            saturate=True, augment=augment, progress=progress)
    train, val = split_train_val(fs, seed=seed)
    val = val.subset(np.flatnonzero(val.shift == 0), val.description)
    text = (f"{fs.description}; seeded split (seed {seed}): {len(train)} train / {len(val)} "
            "validation samples")
    return train, val, text


def fit(model_name: str, model_cfg: dict | None, data, profile: config.Profile | str | None,
        out, *, camera: str = "both", augment: bool | None = None, epochs: int | None = None,
        batch_size: int | None = None, lr: float | None = None, seed: int | None = None,
        resume: bool = True, progress: bool = True) -> TrainResult:
    """Train ``model_name`` on ``data`` (paths, DriveLogs or a FrameSet) and save it at ``out``.

    Builds the frameset at the model's input size and sequence length (labels saturated to
    +-STEER_LIMIT; ``augment`` defaults to the paper's x3 brightness for "cnn" only, applied
    to the training split alone), splits 85/15 with the profile's seed, takes the z-score
    statistics of the training split, and trains with the profile's hyper-parameters (each
    overridable). Real folders given as paths are capped at ``profile.real_max_frames`` per
    camera.
    """
    if not isinstance(profile, config.Profile):
        profile = config.get_profile(profile)
    seed = profile.seed if seed is None else int(seed)
    hp = hyperparameters(model_name, profile)
    hp.update({k: v for k, v in (("epochs", epochs), ("batch_size", batch_size), ("lr", lr))
               if v is not None})
    cfg = profile_model_cfg(model_name, model_cfg, profile)
    with config.torch_threads(profile.threads):
        config.seed_everything(seed)
        model = build_model(model_name, **cfg)
        augment = (model_name == "cnn") if augment is None else augment
        logs = load_logs(data, camera, progress, profile.real_max_frames)
        train_fs, val_fs, description = training_split(logs, model, camera, augment, seed, progress)
        mean, std = zscore_stats(train_fs)
        meta = {"model_name": model_name, "model_cfg": model.cfg,
                "preprocess": {"input_hw": list(model.input_hw), "mean": mean, "std": std,
                               "crop": CROP_TEXT, "seq_len": model.seq_len},
                "label_saturation": config.STEER_LIMIT, "data_description": description,
                "init": model.init, "profile": config.profile_dict(profile)}
        return train_model(model, TorchFrames(train_fs, mean, std), TorchFrames(val_fs, mean, std),
                           seed=seed, out=out, resume=resume, progress=progress, meta=meta, **hp)
