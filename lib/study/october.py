"""The paper's CNN protocol: train and test on one recording, the authors' October folder.

The paper's CNN row was trained and tested on the authors' own October recordings (the paper:
2000 training and 1000 test images, ResNet-18 at 224×224). The folder that holds them,
``cnn/data/resized_data_10_31_14_12``, has 1130 left-lens frames; we split it **by time**: the
first two thirds of its time span train (with the trainer's seeded validation split inside
them), the last third tests. This is the row that compares with the paper's CNN number; the
common protocol of notebooks 02-04 (train on the February CNN-LSTM folders, test on their
separate test run) is the one that compares our models with each other.
"""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from lib import config
from lib.config import Profile, get_profile
from lib.data.log import DriveLog
from lib.data.sources import load_logs
from lib.errors import ConfigError, DataError
from lib.learning.evaluate import constant_baseline
from lib.learning.train import fit
from lib.study.protocol import evaluate_cached, result_rows

TRAIN_SPAN = (0.0, 2 / 3)
"""Fractions of the recording's time span that train (the first two thirds)."""
TEST_SPAN = (2 / 3, 1.0)
"""Fractions of the recording's time span that test (the last third)."""


def parse_span(text: str) -> tuple[float, float]:
    """``"A:B"`` (fractions, 0 <= A < B <= 1, each a decimal or a ratio such as ``2/3``) as a pair
    of floats; ConfigError with the rule otherwise."""
    try:
        a, b = (float(Fraction(x.strip())) for x in text.split(":"))
    except (ValueError, ZeroDivisionError):
        raise ConfigError(f"span {text!r}: expected START:END fractions such as 0:2/3") from None
    if not 0.0 <= a < b <= 1.0:
        raise ConfigError(f"span {text!r}: need 0 <= START < END <= 1")
    return a, b


def time_span(log: DriveLog, start: float, end: float) -> DriveLog:
    """The frames of ``log`` whose stamps lie in the fractions [start, end) of its time span
    (``end`` = 1 includes the last frame). DataError when no frame is left."""
    if not 0.0 <= start < end <= 1.0:
        raise ConfigError(f"time span {start}:{end}: need 0 <= start < end <= 1")
    t = log.stamps_ns.astype(np.float64)
    if t.size == 0:
        raise DataError(f"{log.source}: no frames to split")
    frac = (t - t.min()) / max(t.max() - t.min(), 1.0)
    keep = (frac >= start) & ((frac < end) if end < 1.0 else (frac <= 1.0))
    if not keep.any():
        raise DataError(f"{log.source}: no frame in the time span {start:g}:{end:g}")
    return log.select(keep)


def october_folder(root: Path | None = None) -> Path:
    """The October folder under ``root`` (default ``RACECAR_REAL_DATA``); ConfigError when unset."""
    root = root or config.real_data_root()
    if root is None:
        raise ConfigError("the October protocol needs RACECAR_REAL_DATA (the authors' real data)")
    return Path(root) / config.REAL_CROSSDAY_DIR


def october_split(root: Path | None = None, profile: Profile | None = None) -> tuple[DriveLog, DriveLog]:
    """(training log, test log) of the October folder, left lens, split by time."""
    profile = profile or get_profile()
    log = load_logs([october_folder(root)], "left", False, profile.real_max_frames)[0]
    return time_span(log, *TRAIN_SPAN), time_span(log, *TEST_SPAN)


def checkpoint_path(profile: Profile | None = None) -> Path:
    """runs/<profile>/cnn_october.pt."""
    return config.runs_dir() / (profile or get_profile()).name / "cnn_october.pt"


def ensure_october_cnn(profile: Profile | None = None, root: Path | None = None,
                       progress: bool = False):
    """Train (or resume, or load) the CNN of the paper's protocol; returns fit's TrainResult."""
    profile = profile or get_profile()
    train, _ = october_split(root, profile)
    return fit("cnn", {}, [train], profile, checkpoint_path(profile), camera="left",
               progress=progress)


def october_rows(profile: Profile | None = None, root: Path | None = None,
                 model: str = "CNN (ResNet-18), the paper's protocol") -> list[dict]:
    """Table I rows of the October-protocol CNN on the last third of the October folder, beside
    the paper's CNN value, plus the constant (training-mean) reference of that split."""
    profile = profile or get_profile()
    train, test = october_split(root, profile)
    m = evaluate_cached(checkpoint_path(profile), [test], "october-last-third", "left")
    const = constant_baseline(np.clip(train.steering, -config.STEER_LIMIT, config.STEER_LIMIT),
                              np.clip(test.steering, -config.STEER_LIMIT, config.STEER_LIMIT))
    data = f"October folder, last third ({len(test)} frames, left lens)"
    return (result_rows({data: m}, model, config.TABLE_I["CNN"])
            + result_rows({data: const}, "constant (training mean of the first two thirds)"))
