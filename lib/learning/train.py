"""Training for every model: Adam on the MSE loss, best-validation checkpoint, exact resume.

:func:`train_model` trains any ``nn.Module`` mapping ``(B, T, 3, H, W) -> (B,)`` on torch
Datasets of ``(x (T, 3, H, W) float32, y float32 rad)``. It keeps the best-validation model at
``out`` (:mod:`lib.models.checkpoint` format) and, every epoch, a resumable state at
``out.with_suffix(".last.pt")`` (model, optimizer, epoch, history, best validation loss, RNG
states), so a second call with more epochs continues where the first stopped and gives the
same weights, bit for bit, as one uninterrupted run. Both files carry the run's ``run_id``: a
run resumes only when the checkpoint at ``out`` was written by the run of the state. The output
paths are checked before any work and held under :func:`lib.io.output_lock` (``out.lock``)
for the whole call, so a second run on the same ``out`` is refused at once. :func:`fit` is the one-call recipe of the
notebooks and ``python -m lib train``: logs -> frameset -> seeded 85/15 split -> z-score stats on
the training split -> train -> checkpoint.
"""
from __future__ import annotations

import contextlib
import copy
import math
import random
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from lib import config
from lib.data.dataset import FrameSet, TorchFrames, build_frameset, split_train_val, zscore_stats
from lib.data.sources import load_logs
from lib.errors import CheckpointError, ConfigError, DataError
from lib.io import check_writable, output_lock
from lib.learning.evaluate import metrics, predict_loader
from lib.models import build_model
from lib.models.checkpoint import (CROP_TEXT, LAST_SUFFIX, TRAIN_STATE_FORMAT, atomic_torch_save,
                                   last_state_path, plain, read_checkpoint, safe_load,
                                   save_checkpoint)
from lib.progress import tqdm

__all__ = ["LAST_SUFFIX", "SEED_MAX", "TrainResult", "check_out", "fit", "last_state_path", "read_state", "train_model"]
SEED_MAX = 2**32 - 1
"""Largest training seed (numpy's legacy seeding takes 32-bit seeds)."""
_STATE_KEYS = ("fingerprint", "epoch", "model", "optimizer", "history", "best_val", "best_epoch",
               "best_metrics", "rng")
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


def _check_seed(seed) -> int:
    """``seed`` if it is an integer in 0..SEED_MAX, else a ConfigError."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed <= SEED_MAX:
        raise ConfigError(f"seed {seed!r}: must be an integer in 0..{SEED_MAX}")
    return int(seed)


def check_out(out) -> Path:
    """``out`` as a Path if a checkpoint (and its ``.last.pt`` state) can be written there.

    A ConfigError for a name that is not ``*.pt`` or is itself a state's name; an
    :class:`~lib.errors.OutputError` for a folder, a parent that is a file, or a read-only folder.
    """
    out = Path(out)
    if out.suffix != ".pt":
        raise ConfigError(f"{out}: a checkpoint path must end in .pt")
    if out.name.endswith(LAST_SUFFIX):
        raise ConfigError(f"{out}: *{LAST_SUFFIX} names a resumable training state; give the "
                          "checkpoint path (x.pt), its state goes beside it")
    check_writable(out, "checkpoint")
    check_writable(last_state_path(out), "training state")
    return out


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
    if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT:
        raise CheckpointError(f"{last}: not a racecar-il training state")
    missing = [k for k in _STATE_KEYS if k not in state]
    if missing or not isinstance(state["fingerprint"], dict) or not isinstance(state["history"], list):
        raise CheckpointError(f"{last}: incomplete training state (lacks or mistypes "
                              f"{', '.join(missing) or 'fingerprint/history'})")
    return state


def _same_run(ckpt: dict, state: dict) -> bool:
    """True when the checkpoint was written by the run of the resumable ``state``.

    Both carry a ``run_id``; files of older versions (no run id in either) count as one run when
    the checkpoint's history is a non-empty prefix of the state's (wall times included).
    """
    if state.get("run_id") or ckpt.get("run_id"):
        return state.get("run_id") == ckpt.get("run_id")
    hist = ckpt.get("history") or []
    return 0 < len(hist) <= len(state["history"]) and state["history"][:len(hist)] == hist


def _resumed_best(out: Path, last: Path, state: dict, model_name: str) -> tuple[bool, dict | None]:
    """``(resume?, best weights)`` for a resumable ``state`` whose checkpoint is ``out``.

    Resumes only into a checkpoint its own run wrote (:func:`_same_run`); a missing ``out``
    after a best epoch means starting afresh (said on stdout); another run's checkpoint at
    ``out`` is a CheckpointError, and the file is left untouched.
    """
    if not out.exists():
        if state["best_epoch"]:
            tqdm.write(f"{out}: missing, so {last.name} (its run's state) cannot be resumed; "
                       "starting afresh")
            return False, None
        return True, None
    try:
        ckpt = read_checkpoint(out, model_name)
    except CheckpointError as exc:
        raise CheckpointError(f"{exc}; move it away or train with resume=False (--fresh)") from None
    if not _same_run(ckpt, state):
        raise CheckpointError(f"{out}: not written by the run saved in {last.name} (another run's "
                              "checkpoint); refusing to resume into it: move one of them away or "
                              "train with resume=False (--fresh)")
    return True, (ckpt["state_dict"] if state["best_epoch"] else None)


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


@dataclass
class _Run:
    """The mutable state of one training call (what the ``.last.pt`` file saves)."""

    run_id: str
    history: list = field(default_factory=list)
    best_val: float = math.inf
    best_epoch: int = 0
    best_metrics: dict = field(default_factory=dict)
    best_state: dict | None = None
    start: int = 0


def _begin(model, optimizer, loader_gen, out: Path, last: Path, fingerprint: dict, seed: int,
           resume: bool, model_name: str) -> _Run:
    """A fresh run, or the run saved at ``last`` (loaded into model, optimizer and RNGs)."""
    state = _load_last(last, fingerprint) if resume else None
    best_state = None
    if state is not None:
        resume_ok, best_state = _resumed_best(out, last, state, model_name)
        state = state if resume_ok else None
    if state is None:
        torch.manual_seed(int(config.make_rng(seed, "train-torch").integers(0, 2**62)))  # dropout
        return _Run(run_id=uuid.uuid4().hex)
    model.load_state_dict(state["model"])
    optimizer.load_state_dict(state["optimizer"])
    _set_rng_states(state["rng"], loader_gen)
    return _Run(run_id=state.get("run_id") or uuid.uuid4().hex, history=state["history"],
                best_val=state["best_val"], best_epoch=state["best_epoch"],
                best_metrics=state["best_metrics"], best_state=best_state, start=state["epoch"])


def train_model(model: torch.nn.Module, train_set, val_set, *, epochs: int, batch_size: int,
                lr: float, seed: int, out, resume: bool = True, progress: bool = True,
                meta: dict) -> TrainResult:
    """Train ``model`` (Adam, MSE) for ``epochs``; keep the best-validation checkpoint at ``out``.

    ``meta`` holds the :func:`lib.models.checkpoint.save_checkpoint` fields (model_name, model_cfg,
    preprocess, and optionally label_saturation, data_description, init, profile). With
    ``resume`` a state saved for the same configuration (and whose run wrote ``out``) continues
    from its last epoch. ``out`` is locked for the call (:func:`lib.io.output_lock`).
    """
    out = check_out(out)
    unknown, missing = set(meta) - _META_KEYS, {"model_name", "model_cfg", "preprocess"} - set(meta)
    if unknown or missing:
        raise ConfigError(f"train_model meta: unknown keys {sorted(unknown)}, missing {sorted(missing)}")
    if len(train_set) == 0 or len(val_set) == 0:
        raise DataError(f"{out}: empty training ({len(train_set)}) or validation ({len(val_set)}) set")
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise ConfigError(f"{out}: need epochs >= 1, batch_size >= 1, lr > 0 "
                          f"(got {epochs}, {batch_size}, {lr})")
    _check_seed(seed)
    with output_lock(out, "checkpoint"):
        return _train_locked(model, train_set, val_set, epochs=epochs, batch_size=batch_size,
                             lr=lr, seed=seed, out=out, resume=resume, progress=progress, meta=meta)


def _train_locked(model, train_set, val_set, *, epochs, batch_size, lr, seed, out: Path, resume,
                  progress, meta) -> TrainResult:
    """:func:`train_model` once its arguments are checked and ``out`` is locked."""
    last = last_state_path(out)
    fingerprint = _fingerprint(model, meta, lr, batch_size, seed, len(train_set), len(val_set))
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    loader_gen = config.torch_generator(seed, "train-loader")
    run = _begin(model, optimizer, loader_gen, out, last, fingerprint, seed, resume,
                 meta["model_name"])
    # a last batch of one sample would break BatchNorm on a 1x1 feature map: drop it
    drop_last = len(train_set) > batch_size and len(train_set) % batch_size == 1
    train_loader = DataLoader(train_set, batch_size=batch_size, shuffle=True, generator=loader_gen,
                              num_workers=0, drop_last=drop_last)
    val_loader = DataLoader(val_set, batch_size=batch_size, shuffle=False, num_workers=0)
    if run.start > epochs:
        tqdm.write(f"{last}: already trained for {run.start} epochs (> {epochs} asked); returning "
                   "its best model (resume=False retrains)")
    epochs_run = []
    name = meta["model_name"]
    with _deterministic():
        bar = tqdm(range(run.start + 1, epochs + 1), desc=f"train {name}",
                   initial=min(run.start, epochs), total=epochs, unit="epoch", disable=not progress)
        for epoch in bar:
            t0 = time.perf_counter()
            train_loss = _train_epoch(model, train_loader, optimizer, progress, f"epoch {epoch}")
            m = metrics(*predict_loader(model, val_loader))
            run.history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": m["mse"],
                                "seconds": time.perf_counter() - t0})
            if m["mse"] < run.best_val:
                run.best_val, run.best_epoch, run.best_metrics = m["mse"], epoch, m
                run.best_state = copy.deepcopy(model.state_dict())
                save_checkpoint(out, model, **meta, history=run.history, run_id=run.run_id,
                                metrics={"val": run.best_metrics, "best_epoch": run.best_epoch})
            atomic_torch_save({"format": TRAIN_STATE_FORMAT, "run_id": run.run_id,
                               "fingerprint": fingerprint, "epoch": epoch,
                               "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                               "history": run.history, "best_val": run.best_val,
                               "best_epoch": run.best_epoch, "best_metrics": run.best_metrics,
                               "rng": _rng_states(loader_gen)}, last)
            epochs_run.append(epoch)
            bar.set_postfix(train=f"{train_loss:.3e}", val=f"{m['mse']:.3e}", best=run.best_epoch)
        bar.close()
    if run.best_state is None:
        raise DataError(f"{out}: no epoch gave a finite validation loss (training diverged?)")
    model.load_state_dict(run.best_state)
    model.eval()
    if epochs_run:  # the best checkpoint carries the whole history
        save_checkpoint(out, model, **meta, history=run.history, run_id=run.run_id,
                        metrics={"val": run.best_metrics, "best_epoch": run.best_epoch})
    return TrainResult(model=model, history=run.history, best_epoch=run.best_epoch,
                       best_val_loss=run.best_val, val_metrics=run.best_metrics, checkpoint=out,
                       last_state=last, epochs_run=epochs_run, resumed_from=run.start)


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
        resume: bool = True, progress: bool = True, topics: dict | None = None) -> TrainResult:
    """Train ``model_name`` on ``data`` (paths, DriveLogs or a FrameSet) and save it at ``out``.

    Builds the frameset at the model's input size and sequence length (labels saturated to
    +-STEER_LIMIT; ``augment`` defaults to the paper's x3 brightness for "cnn" only, applied
    to the training split alone), splits 85/15 with the profile's seed, takes the z-score
    statistics of the training split, and trains with the profile's hyper-parameters (each
    overridable). Real folders given as paths are capped at ``profile.real_max_frames`` per
    camera; ``topics`` (image_topic, steering_topic, max_skew_s) say how bags are read.
    """
    out = check_out(out)  # before any work: a bad output path fails in a second, not an epoch
    if not isinstance(profile, config.Profile):
        profile = config.get_profile(profile)
    seed = _check_seed(profile.seed if seed is None else seed)
    hp = hyperparameters(model_name, profile)
    hp.update({k: v for k, v in (("epochs", epochs), ("batch_size", batch_size), ("lr", lr))
               if v is not None})
    cfg = profile_model_cfg(model_name, model_cfg, profile)
    with output_lock(out, "checkpoint"), config.torch_threads(profile.threads):
        config.seed_everything(seed)
        model = build_model(model_name, **cfg)
        augment = (model_name == "cnn") if augment is None else augment
        logs = load_logs(data, camera, progress, profile.real_max_frames, **(topics or {}))
        train_fs, val_fs, description = training_split(logs, model, camera, augment, seed, progress)
        mean, std = zscore_stats(train_fs)
        meta = {"model_name": model_name, "model_cfg": model.cfg,
                "preprocess": {"input_hw": list(model.input_hw), "mean": mean, "std": std,
                               "crop": CROP_TEXT, "seq_len": model.seq_len},
                "label_saturation": config.STEER_LIMIT, "data_description": description,
                "init": model.init, "profile": config.profile_dict(profile)}
        return train_model(model, TorchFrames(train_fs, mean, std), TorchFrames(val_fs, mean, std),
                           seed=seed, out=out, resume=resume, progress=progress, meta=meta, **hp)
