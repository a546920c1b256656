"""The real-data protocol shared by notebooks 02-04, so that Table I compares like with like.

Train on both folders of ``cnn-lstm/data/train`` (PD and human driving, both lenses), test on
``cnn-lstm/data/test`` (both lenses; left-only and right-only reported too), labels saturated to
±0.34 rad, and a cross-day check on ``cnn/data/resized_data_10_31_14_12`` (left lens, recorded
months earlier). Every number comes from a checkpoint evaluated here; the test metrics are
cached next to the checkpoint under its content hash, so a later notebook reads them back.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lib import cache, config
from lib.data.dataset import build_frameset, check_separate
from lib.data.sources import load_logs
from lib.errors import CheckpointError, ConfigError, DataError
from lib.io import file_digest
from lib.learning.evaluate import (checkpoint_frameset, constant_baseline, metrics, predict,
                                   previous_label_baseline, sample_labels)
from lib.models.checkpoint import load_checkpoint
from lib.study import zoo

PAPER_NAMES = {"cnn": "CNN", "cnn_lstm": "CNN-LSTM", "cnn_node": "CNN-NODE"}
"""Model names of the paper's Table I."""


def real_paths(root: Path) -> dict:
    """The protocol's folders under the real-data root: train (list), test, crossday."""
    root = Path(root)
    return {"train": [root / d for d in config.REAL_TRAIN_DIRS],
            "test": root / config.REAL_TEST_DIR, "crossday": root / config.REAL_CROSSDAY_DIR}


def require_real_root(study: str) -> Path:
    """The real-data root (``RACECAR_REAL_DATA``), or a ConfigError naming ``study`` that needs it."""
    root = config.real_data_root()
    if root is None:
        raise ConfigError(f"{study} scores on the real data: set RACECAR_REAL_DATA")
    return Path(root)


def predict_checkpoint(path, data, camera: str = "both", max_frames: int = 0,
                       progress: bool = False) -> dict:
    """Predictions of the checkpoint at ``path`` on ``data`` (paths or DriveLogs).

    Returns metrics (mse rad², rmse_deg, within_5deg %, n) plus ``pred`` and ``true`` (M,) rad.
    """
    model, ckpt = load_checkpoint(path)
    logs = load_logs(data, camera, progress, max_frames)
    fs = checkpoint_frameset(ckpt, logs, camera, progress)
    pre = ckpt["preprocess"]
    pred = predict(model, fs, np.float32(pre["mean"]), np.float32(pre["std"]), progress=progress)
    true = sample_labels(fs)
    return {**metrics(pred, true), "pred": pred, "true": true}


def evaluate_cached(path, data, key: str, camera: str = "both", max_frames: int = 0) -> dict:
    """:func:`predict_checkpoint`, cached in ``<checkpoint>.metrics.json`` under ``key``.

    The cache is tied to the checkpoint's content hash; ``pred`` and ``true`` are kept too.
    """
    path = Path(path)
    items = data if isinstance(data, (list, tuple)) else [data]
    sources = [str(getattr(x, "source", x)) + (f"#{len(x)}" if hasattr(x, "source") else "")
               for x in items]
    store = cache.JsonCache(path.with_name(path.name + ".metrics.json"), tag=file_digest(path))
    key = cache.content_key(key, camera, max_frames, sources)
    hit = store.get(key)
    cache.count("metrics", hit=hit is not None)
    if hit is None:
        r = predict_checkpoint(path, data, camera, max_frames)
        hit = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
        store.put({key: hit})
    return {k: (np.asarray(v, np.float32) if k in ("pred", "true") else v) for k, v in hit.items()}


def real_results(path, root: Path, profile: config.Profile) -> dict:
    """Test (both, left, right) and cross-day results of a checkpoint on the real data."""
    paths = real_paths(root)
    check_separate([paths["test"], paths["crossday"]], paths["train"])
    cap = profile.real_max_frames
    return {"test, both lenses": evaluate_cached(path, [paths["test"]], "test-both", "both", cap),
            "test, left lens": evaluate_cached(path, [paths["test"]], "test-left", "left", cap),
            "test, right lens": evaluate_cached(path, [paths["test"]], "test-right", "right", cap),
            "cross-day (left)": evaluate_cached(path, [paths["crossday"]], "crossday", "left", cap)}


PAPER_ROWS = {"CNN": "CNN", "CNN-LSTM": "CNN-LSTM", "CNN-NODE (RK4)": "CNN-NODE"}
"""Our Table I row names that are the paper's configuration -> the paper's Table I key. The paper's
single CNN-NODE value is its RK4 model ("The test showed the model underperformed ... switched
from Euler to Runge-Kutta fourth-order (RK4)"), so Euler and the ODE-RNN get none."""


def paper_mse(row: str) -> float | None:
    """The paper's test MSE (rad²) for our row ``row``, or None where the paper has no such model."""
    key = PAPER_ROWS.get(row)
    return config.TABLE_I[key] if key else None


def result_rows(results: dict, model: str, paper_mse: float | None = None) -> list[dict]:
    """Table rows of {data name: metrics}, with the paper's MSE beside them."""
    rows = []
    for data, m in results.items():
        rows.append({"model": model, "data": data, "mse_rad2": m["mse"],
                     "rmse_deg": m["rmse_deg"], "within_5deg_%": m["within_5deg"], "n": m["n"],
                     "paper_mse_rad2": paper_mse if paper_mse is not None else ""})
    return rows


def reference_rows(root: Path, profile: config.Profile, seq_len: int = 1) -> list[dict]:
    """The constant (training mean) and previous-true-label reference points on the real test set."""
    paths = real_paths(root)
    cap = profile.real_max_frames
    return logs_reference_rows(load_logs(paths["train"], "both", False, cap),
                               load_logs([paths["test"]], "both", False, cap), seq_len)


def logs_reference_rows(train_logs: list, test_logs: list, seq_len: int = 1,
                        data: str = "test, both lenses") -> list[dict]:
    """Constant (training mean) and previous-true-label rows from training and test DriveLogs."""
    hw = (8, 8)  # only the labels matter here
    train = build_frameset(train_logs, hw, seq_len=seq_len)
    test = build_frameset(test_logs, hw, seq_len=seq_len)
    const = constant_baseline(sample_labels(train), sample_labels(test))
    prev = previous_label_baseline(test)
    return [{"model": name, "data": data, "mse_rad2": m["mse"], "rmse_deg": m["rmse_deg"],
             "within_5deg_%": m["within_5deg"], "n": m["n"], "paper_mse_rad2": ""}
            for name, m in (("constant (training mean)", const),
                            ("previous true label (oracle)", prev))]


def table_one(entries: list[tuple], data, key: str, camera: str = "both",
              data_name: str = "test, both lenses", max_frames: int = 0) -> list[dict]:
    """Rows of Table I: every entry ``(row name, checkpoint path, paper MSE or None)`` scored on
    ``data`` (paths or DriveLogs) from its checkpoint (cached under ``key``, see
    :func:`evaluate_cached`); a missing checkpoint raises, so no row is ever filled by hand."""
    rows = []
    for name, path, paper in entries:
        if not Path(path).is_file():
            raise CheckpointError(f"{path}: no checkpoint for the Table I row {name!r}")
        m = evaluate_cached(path, data, key, camera, max_frames)
        rows += result_rows({data_name: m}, name, paper)
        rows[-1]["checkpoint"] = Path(path).name
    return rows


def offline_row(name: str, path, data, key: str, camera: str = "left") -> dict:
    """Test metrics of a checkpoint plus smoothness: mean |change| of the prediction and of the
    label between consecutive test samples (rad per frame)."""
    m = evaluate_cached(path, data, key, camera)
    return {"model": name, "mse_rad2": m["mse"], "rmse_deg": m["rmse_deg"],
            "within_5deg_%": m["within_5deg"], "n": m["n"],
            "mean_abs_dpred_rad": float(np.mean(np.abs(np.diff(m["pred"])))),
            "mean_abs_dlabel_rad": float(np.mean(np.abs(np.diff(m["true"]))))}


def seed_rows(keys: dict, root: Path, profile: config.Profile, seeds=(0, 1, 2),
              progress: bool = False) -> list[dict]:
    """Table I rows as mean and spread over ``seeds``: ``keys`` maps a row name to a zoo key.

    Each seed's model is trained (or loaded) by :func:`lib.study.zoo.ensure` (the profile's
    seed is the main checkpoint; others go beside it as ``<key>-seed<k>.pt``) and scored on
    the test folder (both lenses) and the October folder (left lens). A row gives the mean,
    the sample standard deviation and the min-max of the test MSE, the mean within-5-degree
    share, the October/test ratio and the training seconds summed over the seeds; and the
    seeds as an ensemble (the mean of their predictions, each test sample): its test MSE and
    within-5-degree share say how much of a single model's error is the seed's variance (a
    different predictor from the paper's single model, reported beside the rows, not as one).
    """
    paths = real_paths(root)
    cap = profile.real_max_frames
    rows = []
    for name, key in keys.items():
        mse, within, other, secs, preds, true = [], [], [], 0.0, [], None
        for seed in seeds:
            res = zoo.ensure(key, profile, root, progress, seed=seed)
            secs += sum(h["seconds"] for h in res.history)
            path = zoo.checkpoint_path(key, profile, seed)
            t = evaluate_cached(path, [paths["test"]], "test-both", "both", cap)
            o = evaluate_cached(path, [paths["crossday"]], "crossday", "left", cap)
            mse.append(t["mse"]), within.append(t["within_5deg"]), other.append(o["mse"])
            if true is not None and not np.array_equal(true, t["true"]):
                raise DataError(f"{path}: its test samples differ from seed {seeds[0]}'s")
            true = t["true"]
            preds.append(t["pred"])
        a = np.asarray(mse)
        ens = metrics(np.mean(preds, axis=0), true)
        rows.append({"model": name, "data": "test, both lenses", "seeds": len(seeds),
                     "mse_rad2 (mean)": float(a.mean()),
                     "mse_rad2 (std)": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
                     "mse_rad2 (min-max)": f"{a.min():.3e}-{a.max():.3e}",
                     "within_5deg_% (mean)": float(np.mean(within)),
                     "october/test (mean)": float(np.mean(np.asarray(other) / a)),
                     "mse_rad2 (seed ensemble)": float(ens["mse"]),
                     "within_5deg_% (seed ensemble)": float(ens["within_5deg"]),
                     "train_s (all seeds)": secs})
    return rows

