"""The recipe study of issue 14: which training lever buys what, chosen on VALIDATION only.

``python -m lib.study.recipe_study --model cnn_lstm [--variants a,b] [--score VARIANT]``
trains each variant of :data:`VARIANTS` on the real TRAINING folders (both lenses) with the
validation split carved BY TIME from them (the last 15 % of each run,
:func:`lib.learning.levers.split_by_time`; the test folder is never looked at), with the
default profile's epoch budget, and prints (and appends to ``runs/study/<model>/study.json``)
a table: lever, best validation MSE, best epoch, wall and CPU time. ``--score`` evaluates one
chosen variant's checkpoint once on the test folder (both lenses) and the October folder
(cross-day, left lens).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from lib import config
from lib.errors import ConfigError
from lib.io import atomic_write
from lib.learning.train import fit
from lib.study.protocol import predict_checkpoint, real_paths

VARIANTS = {
    "baseline": {},
    "cosine": {"lr_schedule": "cosine"},
    "onecycle": {"lr_schedule": "onecycle", "lr": 2e-3},
    "adamw": {"weight_decay": 1e-2},
    "photometric": {"seq_augment": True, "jitter": (10.0, 0.2, 0.1)},
    "brightness_x3": {"seq_augment": True},
    "early_stop": {"patience": 2},
    "cosine_photometric": {"lr_schedule": "cosine", "seq_augment": True,
                           "jitter": (10.0, 0.2, 0.1)},
}
"""Profile changes of each variant (beside the default profile and val_split="time")."""
CFG_VARIANTS = {
    "cnn_node": {"stacked_66x200": {"input_hw": list(config.PILOTNET_HW)}},
    "cnn": {"input_96": {"input_hw": [96, 96]}},
}
"""Input-resolution variants per model (model_cfg changes)."""
MODEL_CFG = {"cnn": {}, "cnn_lstm": {}, "cnn_node": {"method": "rk4", "mode": "a"}}
"""The Table I configuration of each model."""


def study_dir(model: str) -> Path:
    """``runs/study/<model>``."""
    return config.runs_dir() / "study" / model


def variant_profile(name: str, base: config.Profile) -> config.Profile:
    """``base`` with the variant's levers and the split by time."""
    changes = {k: v for k, v in VARIANTS.get(name, {}).items()}
    return dataclasses.replace(base, val_split="time", **changes)


def run_variant(model: str, name: str, real_root: Path, base: config.Profile,
                threads: int = 2) -> dict:
    """Train one variant (resumable) and return its study row."""
    if name not in VARIANTS and name not in CFG_VARIANTS.get(model, {}):
        raise ConfigError(f"unknown variant {name!r} for {model}")
    profile = dataclasses.replace(variant_profile(name, base), threads=threads)
    cfg = {**MODEL_CFG[model], **CFG_VARIANTS.get(model, {}).get(name, {})}
    data = [Path(real_root) / d for d in config.REAL_TRAIN_DIRS]
    out = study_dir(model) / f"{name}.pt"
    t0, c0 = time.perf_counter(), time.process_time()
    res = fit(model, cfg, data, profile, out, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"model": model, "lever": name, "val_mse": res.best_val_loss,
            "val_within_5deg": res.val_metrics.get("within_5deg"), "best_epoch": res.best_epoch,
            "epochs": len(res.history),
            "train_s (history)": sum(h["seconds"] for h in res.history),
            "wall_s (this call)": wall, "cpu_s (this call)": cpu,
            "checkpoint": res.checkpoint.name, "changes": {**VARIANTS.get(name, {}),
                                                             **CFG_VARIANTS.get(model, {}).get(name, {})}}


def score(model: str, name: str, real_root: Path, base: config.Profile) -> dict:
    """The chosen variant's checkpoint on the test folder (both lenses) and the October folder."""
    paths = real_paths(real_root)
    out = study_dir(model) / f"{name}.pt"
    test = predict_checkpoint(out, [paths["test"]], "both")
    oct_ = predict_checkpoint(out, [paths["crossday"]], "left")
    keep = ("mse", "rmse_deg", "within_5deg", "n")
    return {"model": model, "lever": name, "test": {k: test[k] for k in keep},
            "october_left": {k: oct_[k] for k in keep},
            "october_over_test": oct_["mse"] / test["mse"]}


def _append(model: str, rows: list[dict]) -> None:
    path = study_dir(model) / "study.json"
    old = json.loads(path.read_text()) if path.is_file() else []
    atomic_write(path, json.dumps(old + rows, indent=1, default=str))


def main(argv=None) -> int:
    """Run the study's command line; print one JSON line per row."""
    p = argparse.ArgumentParser(prog="python -m lib.study.recipe_study", description=__doc__)
    p.add_argument("--model", choices=tuple(MODEL_CFG), default="cnn_lstm")
    p.add_argument("--variants", default="baseline", help="comma-separated names")
    p.add_argument("--score", default=None, help="score this variant on test + October")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--profile", default="default")
    args = p.parse_args(argv)
    root = config.real_data_root()
    if root is None:
        raise ConfigError("set RACECAR_REAL_DATA")
    base = config.get_profile(args.profile)
    rows = []
    if args.score:
        rows.append(score(args.model, args.score, root, base))
    else:
        for name in [v for v in args.variants.split(",") if v]:
            rows.append(run_variant(args.model, name, root, base, args.threads))
            print(json.dumps(rows[-1], default=str), flush=True)
    _append(args.model, rows)
    if args.score:
        print(json.dumps(rows[-1], default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["CFG_VARIANTS", "VARIANTS", "run_variant", "score", "variant_profile"]
