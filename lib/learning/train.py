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
import dataclasses
import math
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from lib import config
from lib.data.dataset import FrameSet, TorchFrames, build_frameset, split_train_val, zscore_stats
from lib.data.framecache import cached_frameset
from lib.data.photometric import Photometric
from lib.errors import CheckpointError, ConfigError, DataError
from lib.io import check_writable, file_digest, output_lock
from lib.learning.evaluate import metrics, predict_loader, sample_labels
from lib.learning.levers import (LabelUnits, check_schedule, fold_output, lr_at, make_optimizer,
                                 plot_history, split_by_time, zscore_output)
from lib.learning.resume import (_fingerprint, _load_last, _resumed_best, _rng_states,
                                 _set_rng_states, read_state)
from lib.models import build_model
from lib.models.checkpoint import (CROP_TEXT, LAST_SUFFIX, TRAIN_STATE_FORMAT, atomic_torch_save,
                                   last_state_path, load_checkpoint, plain, save_checkpoint)
from lib.progress import tqdm

__all__ = ["LAST_SUFFIX", "SEED_MAX", "TrainResult", "check_out", "fit", "last_state_path",
           "plot_history", "read_state", "train_model"]
SEED_MAX = 2**32 - 1
"""Largest training seed (numpy's legacy seeding takes 32-bit seeds)."""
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


def _train_epoch(model, loader, optimizer, progress: bool, desc: str, lr_of=None) -> float:
    """One pass of the optimizer over ``loader``; the sample-weighted mean training MSE, rad^2.

    ``lr_of(i)``: the learning rate of the epoch's batch i (None: leave it as it is).
    """
    model.train()
    total, count = 0.0, 0
    for i, (x, y) in enumerate(tqdm(loader, desc=desc, leave=False, nested=True,
                                    disable=not progress or len(loader) < 2)):
        if lr_of is not None:
            for group in optimizer.param_groups:
                group["lr"] = lr_of(i)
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


def _plain(model: torch.nn.Module) -> torch.nn.Module:
    """``model`` as saved: a copy with a z-scored output layer folded back (else itself)."""
    if any(isinstance(m, LabelUnits) for m in model.modules()):
        return fold_output(copy.deepcopy(model))
    return model


def train_model(model: torch.nn.Module, train_set, val_set, *, epochs: int, batch_size: int,
                lr: float, seed: int, out, resume: bool = True, progress: bool = True,
                meta: dict, schedule: str = "constant", weight_decay: float = 0.0,
                patience: int = 0, label_norm: tuple | None = None) -> TrainResult:
    """Train ``model`` (Adam, MSE) for ``epochs``; keep the best-validation checkpoint at ``out``.

    Levers: ``schedule`` of the learning rate per step ("constant" | "cosine" | "onecycle",
    :func:`lib.learning.levers.lr_at`, over ``epochs`` epochs); ``weight_decay`` > 0 trains
    with AdamW; ``patience`` > 0 stops early after that many epochs without a better
    validation loss; ``label_norm`` = (mean, std) of the training labels (rad) trains the
    output layer on z-scored labels (:class:`lib.learning.levers.LabelUnits`, folded back
    into the layer in every saved checkpoint). A training set with ``set_epoch``
    (:class:`TorchFrames`) is told the epoch before each one (its per-sample augmentation draws).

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
    check_schedule(schedule)
    if weight_decay < 0 or not isinstance(patience, (int, np.integer)) or patience < 0:
        raise ConfigError(f"{out}: need weight_decay >= 0 and an integer patience >= 0 "
                          f"(got {weight_decay}, {patience!r})")
    levers = {k: v for k, v in (("schedule", schedule), ("weight_decay", float(weight_decay)),
                                ("patience", int(patience)))
              if v != {"schedule": "constant", "weight_decay": 0.0, "patience": 0}[k]}
    if schedule != "constant":
        levers["epochs"] = int(epochs)   # the schedule spans the epochs: another count, another run
    if label_norm is not None:
        levers["label_zscore"] = [float(label_norm[0]), float(label_norm[1])]
    with output_lock(out, "checkpoint"):
        return _train_locked(model, train_set, val_set, epochs=epochs, batch_size=batch_size,
                             lr=lr, seed=seed, out=out, resume=resume, progress=progress, meta=meta,
                             levers=levers)


def _train_locked(model, train_set, val_set, *, epochs, batch_size, lr, seed, out: Path, resume,
                  progress, meta, levers) -> TrainResult:
    """:func:`train_model` once its arguments are checked and ``out`` is locked."""
    last = last_state_path(out)
    if "label_zscore" in levers:
        zscore_output(model, *levers["label_zscore"])
    fingerprint = _fingerprint(model, meta, lr, batch_size, seed, len(train_set), len(val_set),
                               levers)
    optimizer = make_optimizer(model.parameters(), lr, levers.get("weight_decay", 0.0))
    loader_gen = config.torch_generator(seed, "train-loader")
    run = _begin(model, optimizer, loader_gen, out, last, fingerprint, seed, resume,
                 meta["model_name"])
    # a last batch of one sample would break BatchNorm on a 1x1 feature map: drop it
    drop_last = len(train_set) > batch_size and len(train_set) % batch_size == 1
    train_loader = DataLoader(train_set, batch_size=batch_size, shuffle=True, generator=loader_gen,
                              num_workers=0, drop_last=drop_last)
    val_loader = DataLoader(val_set, batch_size=batch_size, shuffle=False, num_workers=0)
    schedule, patience = levers.get("schedule", "constant"), levers.get("patience", 0)
    steps = len(train_loader)
    if run.start > epochs:
        tqdm.write(f"{last}: already trained for {run.start} epochs (> {epochs} asked); returning "
                   "its best model (resume=False retrains)")
    epochs_run = []
    name = meta["model_name"]
    with _deterministic():
        bar = tqdm(range(run.start + 1, epochs + 1), desc=f"train {name}",
                   initial=min(run.start, epochs), total=epochs, unit="epoch", disable=not progress)
        for epoch in bar:
            if patience and run.best_epoch and epoch - 1 - run.best_epoch >= patience:
                tqdm.write(f"{out.name}: early stop after epoch {epoch - 1} (best {run.best_epoch}, "
                           f"patience {patience})")
                break
            t0 = time.perf_counter()
            if hasattr(train_set, "set_epoch"):
                train_set.set_epoch(epoch)
            lr_of = (None if schedule == "constant" else
                     (lambda i, e=epoch: lr_at(schedule, lr, (e - 1) * steps + i, epochs * steps)))
            train_loss = _train_epoch(model, train_loader, optimizer, progress, f"epoch {epoch}",
                                      lr_of)
            m = metrics(*predict_loader(model, val_loader))
            run.history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": m["mse"],
                                "seconds": time.perf_counter() - t0})
            if m["mse"] < run.best_val:
                run.best_val, run.best_epoch, run.best_metrics = m["mse"], epoch, m
                plain = _plain(model)   # best_state in the saved layout, as a resumed one
                run.best_state = copy.deepcopy(plain.state_dict())
                save_checkpoint(out, plain, **meta, history=run.history, run_id=run.run_id,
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
    if "label_zscore" in levers:
        fold_output(model)
    model.load_state_dict(run.best_state)   # the saved layout (a z-scored layer folded back)
    model.eval()
    if epochs_run:  # the best checkpoint carries the whole history
        save_checkpoint(out, model, **meta, history=run.history, run_id=run.run_id,
                        metrics={"val": run.best_metrics, "best_epoch": run.best_epoch})
    return TrainResult(model=model, history=run.history, best_epoch=run.best_epoch,
                       best_val_loss=run.best_val, val_metrics=run.best_metrics, checkpoint=out,
                       last_state=last, epochs_run=epochs_run, resumed_from=run.start)


def hyperparameters(model_name: str, profile: config.Profile) -> dict:
    """Epochs, batch size, learning rate and the recipe levers of ``model_name`` in ``profile``.

    The CNN's epochs are 3 x ``cnn_epochs``: its x3 brightness is drawn per sample and epoch,
    so one epoch of old (every sample in three brightnesses) is three epochs now, at the same
    cost and the same number of steps.
    """
    cnn = model_name == "cnn"
    return {"epochs": 3 * profile.cnn_epochs if cnn else profile.seq_epochs,
            "batch_size": profile.cnn_batch if cnn else profile.seq_batch, "lr": profile.lr,
            "schedule": profile.lr_schedule, "weight_decay": profile.weight_decay,
            "patience": profile.patience, "label_zscore": profile.label_zscore}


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


def photometric_of(profile: config.Profile) -> Photometric:
    """The profile's augmentation: the x3 brightness plus its ``jitter`` ranges."""
    b, c, k = (float(v) for v in profile.jitter)
    d = config.BRIGHTNESS_DELTA
    return Photometric(shifts=(0, d, -d), brightness=b, contrast=c, colour=k)


def training_split(data, model, camera: str = "both", augment=False, seed: int = 0,
                   progress: bool = False, split: str = "random"):
    """(train FrameSet, val FrameSet, description) for ``model`` from DriveLogs or a FrameSet.

    ``split`` "random": 85/15 by sample, seeded; "time": the last 15 % of every run's time is
    validation (:func:`lib.learning.levers.split_by_time`). ``augment`` (True or a
    :class:`Photometric`) is drawn on the training side only; the validation side keeps the
    original frames (it measures what a test set would).
    """
    if isinstance(data, FrameSet):
        fs = data
        if tuple(fs.frames.shape[1:3]) != tuple(model.input_hw) or fs.seq_len != model.seq_len:
            raise DataError(f"frameset of {fs.seq_len} x {fs.frames.shape[1:3]} frames does not fit "
                            f"the model's {model.seq_len} x {tuple(model.input_hw)}")
        if augment:
            fs = dataclasses.replace(fs, photometric=augment if isinstance(augment, Photometric)
                                     else photometric_of(config.get_profile("paper")))
    else:
        fs = build_frameset(data, model.input_hw, seq_len=model.seq_len, camera=camera,
                            saturate=True, augment=augment, progress=progress)
    if split not in ("random", "time"):
        raise ConfigError(f"validation split {split!r}: choose random or time")
    train, val = split_train_val(fs, seed=seed) if split == "random" else split_by_time(fs)
    val = dataclasses.replace(val.subset(np.flatnonzero(val.shift == 0), val.description),
                              photometric=None)
    how = f"seeded split (seed {seed})" if split == "random" else "split by time (last 15 %)"
    text = f"{fs.description}; {how}: {len(train)} train / {len(val)} validation samples"
    return train, val, text


def load_logs(data, size_hw, seq_len, camera, augment, max_frames, topics, progress) -> FrameSet:
    """The one data read of :func:`fit`: ``data`` as a FrameSet through the frame cache
    (:func:`lib.data.framecache.cached_frameset`; the name is kept from when fit read DriveLogs,
    and tests intercept it to prove no data is read before the output checks)."""
    return cached_frameset(data, size_hw, seq_len, camera, augment=augment,
                           max_frames=max_frames, topics=topics, progress=progress)


def _warm_start(model, model_name: str, path) -> str:
    """Load the weights of the checkpoint ``path`` into ``model`` (same model and configuration,
    else CheckpointError naming the file); the run's ``init`` text."""
    src, ckpt = load_checkpoint(path, expect_model=model_name)
    if plain(ckpt["model_cfg"]) != plain(model.cfg):
        raise CheckpointError(f"{path}: warm start needs the configuration {plain(model.cfg)}, "
                              f"the checkpoint has {plain(ckpt['model_cfg'])}")
    model.load_state_dict(src.state_dict())
    return f"warm start: {Path(path).name} sha1 {file_digest(path)[:12]}"


def fit(model_name: str, model_cfg: dict | None, data, profile: config.Profile | str | None,
        out, *, camera: str = "both", augment=None, epochs: int | None = None,
        batch_size: int | None = None, lr: float | None = None, seed: int | None = None,
        resume: bool = True, progress: bool = True, topics: dict | None = None,
        warm_start=None, **levers) -> TrainResult:
    """Train ``model_name`` on ``data`` (paths, DriveLogs or a FrameSet) and save it at ``out``.

    Builds the frameset at the model's input size and sequence length (labels saturated to
    +-STEER_LIMIT; real folders and bags given as paths go through the frame cache,
    :mod:`lib.data.framecache`); ``augment`` defaults to the paper's x3 brightness (plus the
    profile's ``jitter``) for "cnn", and for the sequence models when ``profile.seq_augment``,
    drawn per sample and epoch on the training split alone. Splits by ``profile.val_split``
    with the profile's seed, takes the z-score statistics of the training split, and trains
    with the profile's hyper-parameters and levers (each overridable: epochs, batch_size, lr,
    and ``levers`` schedule, weight_decay, patience, label_zscore: True trains
    the output layer on z-scored labels). Real folders given as paths are capped at
    ``profile.real_max_frames`` per camera; ``topics`` (image_topic, steering_topic, max_skew_s)
    say how bags are read. ``warm_start``: a checkpoint of the same model and configuration
    whose weights start the training instead of the random initialisation (fine-tuning, e.g.
    a trunk trained on simulated frames); its file name and digest become the run's ``init``.
    """
    out = check_out(out)  # before any work: a bad output path fails in a second, not an epoch
    if not isinstance(profile, config.Profile):
        profile = config.get_profile(profile)
    seed = _check_seed(profile.seed if seed is None else seed)
    hp = hyperparameters(model_name, profile)
    unknown = set(levers) - {"schedule", "weight_decay", "patience", "label_zscore"}
    if unknown:
        raise ConfigError(f"fit: unknown keyword(s) {', '.join(sorted(unknown))}")
    hp.update({k: v for k, v in (("epochs", epochs), ("batch_size", batch_size), ("lr", lr),
                                 *levers.items()) if v is not None})
    cfg = profile_model_cfg(model_name, model_cfg, profile)
    with output_lock(out, "checkpoint"), config.torch_threads(profile.threads):
        config.seed_everything(seed)
        model = build_model(model_name, **cfg)
        init = model.init if warm_start is None else _warm_start(model, model_name, warm_start)
        if augment is None:
            augment = model_name == "cnn" or profile.seq_augment
        if augment is True:
            augment = photometric_of(profile)
        fs = load_logs(data, model.input_hw, model.seq_len, camera, augment,
                       profile.real_max_frames, topics, progress)
        train_fs, val_fs, description = training_split(fs, model, camera, False, seed, progress,
                                                       profile.val_split)
        mean, std = zscore_stats(train_fs)
        if hp.pop("label_zscore", False):
            y = sample_labels(train_fs)
            hp["label_norm"] = (float(y.mean()), float(y.std()))
        meta = {"model_name": model_name, "model_cfg": model.cfg,
                "preprocess": {"input_hw": list(model.input_hw), "mean": mean, "std": std,
                               "crop": CROP_TEXT, "seq_len": model.seq_len},
                "label_saturation": config.STEER_LIMIT, "data_description": description,
                "init": init, "profile": config.profile_dict(profile)}
        return train_model(model, TorchFrames(train_fs, mean, std, seed=seed),
                           TorchFrames(val_fs, mean, std), seed=seed, out=out, resume=resume,
                           progress=progress, meta=meta, **hp)
