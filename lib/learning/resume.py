"""Exact resume of :func:`lib.learning.train.train_model`: RNG states, the run's fingerprint,
the saved state and whether a checkpoint belongs to its run."""
from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch

from lib.errors import CheckpointError
from lib.io import shown_path
from lib.models.checkpoint import TRAIN_STATE_FORMAT, plain, read_checkpoint, safe_load
from lib.progress import tqdm

_STATE_KEYS = ("fingerprint", "epoch", "model", "optimizer", "history", "best_val", "best_epoch",
               "best_metrics", "rng")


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


def _fingerprint(model, meta: dict, lr, batch_size, seed, n_train, n_val, levers=None) -> dict:
    """What must match for a saved state to be continued (everything but the epoch count).

    ``levers``: the recipe's non-default levers (schedule, weight decay, patience, epochs of a
    schedule); absent ones keep the fingerprints of older states, which therefore resume.
    """
    shapes = [list(p.shape) for p in model.state_dict().values()]
    return plain({**(levers or {}), "model_name": meta["model_name"], "model_cfg": meta["model_cfg"],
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
        tqdm.write(f"{shown_path(last)}: saved for another configuration (differs in "
                   f"{', '.join(differ)}); starting afresh")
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
