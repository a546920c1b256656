"""The training recipe's levers beside Adam + MSE: learning-rate schedules, weight decay
(AdamW), a validation split carved by time, the output layer on z-scored labels
(:class:`LabelUnits`), and the loss-history plot.

Every schedule is a pure function of the global step (:func:`lr_at`), so a resumed run sets the
same learning rate at every step as an uninterrupted one (no scheduler state to save).
"""
from __future__ import annotations

import copy
import math

import numpy as np
import torch

from lib.errors import ConfigError, DataError

SCHEDULES = ("constant", "cosine", "onecycle")
"""Learning-rate schedules of :func:`lr_at`."""
ONECYCLE_WARMUP = 0.3
"""Share of the steps of the one-cycle warm-up (as torch's OneCycleLR default)."""
ONECYCLE_DIV = 25.0
"""One-cycle: the first learning rate is lr / ONECYCLE_DIV."""
FINAL_DIV = 1e3
"""Cosine and one-cycle end at lr / FINAL_DIV."""


def check_schedule(schedule: str) -> str:
    """``schedule`` if known, else a ConfigError listing the choices."""
    if schedule not in SCHEDULES:
        raise ConfigError(f"lr schedule {schedule!r}: choose one of {', '.join(SCHEDULES)}")
    return schedule


def lr_at(schedule: str, lr: float, step: int, total: int) -> float:
    """Learning rate of (0-based) ``step`` of ``total`` steps.

    constant: lr. cosine: lr * (f + (1 - f) * (1 + cos(pi * t)) / 2), t = step / total, from lr
    down to lr / FINAL_DIV. onecycle: a cosine rise from lr / ONECYCLE_DIV to lr over the first
    ONECYCLE_WARMUP of the steps, then a cosine fall to lr / FINAL_DIV.
    """
    check_schedule(schedule)
    if schedule == "constant" or total <= 1:
        return float(lr)
    t = min(max(step / max(total - 1, 1), 0.0), 1.0)
    low = lr / FINAL_DIV

    def cos_between(a, b, u):  # a at u = 0 -> b at u = 1
        return b + (a - b) * (1 + math.cos(math.pi * u)) / 2

    if schedule == "cosine":
        return float(cos_between(lr, low, t))
    if t < ONECYCLE_WARMUP:
        return float(cos_between(lr / ONECYCLE_DIV, lr, t / ONECYCLE_WARMUP))
    return float(cos_between(lr, low, (t - ONECYCLE_WARMUP) / (1 - ONECYCLE_WARMUP)))


def make_optimizer(params, lr: float, weight_decay: float = 0.0):
    """Adam (weight_decay 0, the paper's) or AdamW with decoupled ``weight_decay``."""
    if weight_decay < 0:
        raise ConfigError(f"weight_decay {weight_decay}: must be >= 0")
    if weight_decay == 0:
        return torch.optim.Adam(params, lr=lr)
    return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)


def split_by_time(frameset, val_frac: float = 0.15):
    """(train, val) FrameSets split BY TIME: in each run, the samples whose frames all lie in the
    last ``val_frac`` of the run's time span are validation, those whose frames all lie before
    it are training (a sequence across the cut is dropped). Both lenses of one instant fall on
    the same side, so no near-twin of a validation frame is trained on."""
    if not 0.0 < val_frac < 1.0:
        raise DataError(f"split by time: val_frac {val_frac}: expected 0 < val_frac < 1")
    first, last = frameset.index[:, 0], frameset.index[:, -1]
    cut = np.zeros(len(frameset.index), np.float64)
    for r in np.unique(frameset.run):
        st = frameset.stamps_ns[frameset.run == r]
        cut[frameset.run[last] == r] = st.max() - val_frac * float(st.max() - st.min())
    val = np.flatnonzero(frameset.stamps_ns[first] > cut)
    train = np.flatnonzero(frameset.stamps_ns[last] <= cut)
    if not len(train) or not len(val):
        raise DataError(f"split by time: {len(train)} train / {len(val)} validation samples")
    d = frameset.description
    return (frameset.subset(train, f"train: {d}"), frameset.subset(val, f"val: {d}"))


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


class LabelUnits(torch.nn.Module):
    """The z-scored-label lever: the model's output layer ``linear`` trained on z-scored labels,
    put back into label units, out = ``sigma`` * linear(x) + ``mu`` (rad).

    Training the wrapped layer is training on (label - mu) / sigma: at initialisation the output
    sits at the training mean, and Adam's steps act on the z-scale. :func:`fold_output` writes
    the scale into a plain ``nn.Linear`` again, so checkpoints keep the model's own layout."""

    def __init__(self, linear: torch.nn.Linear, mu: float, sigma: float):
        super().__init__()
        if not sigma > 0:
            raise ConfigError(f"z-scored labels: label std {sigma} must be > 0")
        self.linear, self.mu, self.sigma = linear, float(mu), float(sigma)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(x) * self.sigma + self.mu

    def folded(self) -> torch.nn.Linear:
        """A copy of ``linear`` with the scale folded in: weight * sigma, bias * sigma + mu."""
        lin = copy.deepcopy(self.linear)
        with torch.no_grad():
            lin.weight.mul_(self.sigma)
            lin.bias.mul_(self.sigma).add_(self.mu)
        return lin


def _output_slot(model: torch.nn.Module, kind) -> tuple:
    """(parent module, attribute name) of the model's one output layer of type ``kind``
    (an ``nn.Linear`` with one output, or a :class:`LabelUnits`)."""
    hits = [(parent, name) for parent in model.modules()
            for name, child in parent.named_children()
            if isinstance(child, kind) and (kind is LabelUnits or child.out_features == 1)
            and not isinstance(parent, LabelUnits)]
    if len(hits) != 1:
        raise ConfigError(f"z-scored labels: expected one output layer, found {len(hits)}")
    return hits[0]


def zscore_output(model: torch.nn.Module, mu: float, sigma: float) -> torch.nn.Module:
    """Wrap ``model``'s output layer (the one ``nn.Linear`` with one output) in
    :class:`LabelUnits` in place; returns ``model``."""
    parent, name = _output_slot(model, torch.nn.Linear)
    setattr(parent, name, LabelUnits(getattr(parent, name), mu, sigma))
    return model


def fold_output(model: torch.nn.Module) -> torch.nn.Module:
    """Undo :func:`zscore_output` in place, the scale folded into the layer; returns ``model``."""
    parent, name = _output_slot(model, LabelUnits)
    setattr(parent, name, getattr(parent, name).folded())
    return model
