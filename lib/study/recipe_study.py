"""The recipe study of issue 14: which training lever buys what, chosen on VALIDATION only.

``python -m lib.study.recipe_study --model cnn_lstm [--variants a,b] [--score VARIANT]``
trains each variant of :data:`VARIANTS` on the real TRAINING folders (both lenses) with the
validation split carved BY TIME from them (the last 15 % of each run,
:func:`lib.learning.levers.split_by_time`; the test folder is never looked at), with the
default profile's epoch budget, and prints (and appends to ``runs/study/<model>/study.json``)
a table: lever, best validation MSE, best epoch, wall and CPU time. ``--score`` evaluates one
chosen variant's checkpoint once on the test folder (both lenses) and the October folder
(cross-day, left lens). Variants: profile levers (:data:`VARIANTS`), input sizes
(:data:`CFG_VARIANTS`), fit levers (:data:`FIT_VARIANTS`: z-scored labels) and warm starts from
the model trained on the simulated sets (:data:`WARM_VARIANTS`). ``--export`` writes every
model's latest rows to ``docs/studies/recipe_study.json`` (:func:`study_table`,
:func:`scored_table` format it). Errors: one
line on stderr, exit code 2.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.io import atomic_write
from lib.learning.train import fit
from lib.study import zoo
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
    "zscore_brightness_x3": {"label_zscore": True, "seq_augment": True},
    "zscore_photometric": {"label_zscore": True, "seq_augment": True, "jitter": (10.0, 0.2, 0.1)},
    "zscore_epochs_x2": {"label_zscore": True, "seq_epochs": 14, "cnn_epochs": 8},
    "zscore_cosine_epochs_x2": {"label_zscore": True, "lr_schedule": "cosine", "seq_epochs": 14,
                                "cnn_epochs": 8},
}
"""Profile changes of each variant (beside the default profile and val_split="time"). The
``*_epochs_x2`` variants train twice the default profile's epochs (7 -> 14 for the sequence
models, 4 -> 8 x3 brightness draws for the CNN) on z-scored labels: does the recipe that won
keep improving with more steps? The ``zscore_*`` augmentation variants add the photometric
augmentation to the default recipe (z-scored labels)."""
CFG_VARIANTS = {
    "cnn_node": {"stacked_66x200": {"input_hw": list(config.PILOTNET_HW)}},
    "cnn": {"input_96": {"input_hw": [96, 96]}},
}
"""Input-resolution variants per model (model_cfg changes)."""
COMBOS = {"cnn_node": {"zscore_stacked_66x200": ("zscore_labels", "stacked_66x200")}}
"""Variants made of two others per model (both sets of changes at once): do two levers that
each won on their own add up?"""
FIT_VARIANTS = {"zscore_labels": {"label_zscore": True}}
"""fit() levers per variant, for every model: the output layer trained on z-scored labels."""
WARM_VARIANTS = {"cnn_lstm": {"sim_pretrain": "cnn_lstm_sim"},
                 "cnn_node": {"sim_pretrain": "cnn_node_rk4_sim"}}
"""Warm-start variants per model: the zoo recipe (trained on notebook 01's simulated sets, both
lenses) whose checkpoint starts the real training: our stand-in for the paper's ImageNet
transfer, which cannot be downloaded here."""
MODEL_CFG = {"cnn": {}, "cnn_lstm": {}, "cnn_node": {"method": "rk4", "mode": "a"}}
"""The Table I configuration of each model."""


def study_dir(model: str) -> Path:
    """``runs/study/<model>``."""
    return config.runs_dir() / "study" / model


STUDY_PROFILE = {"val_split": "time", "label_zscore": False}
"""What every variant's profile changes first: the split by time, and the paper's loss on radians
(the study's baseline; z-scored labels are one of its levers)."""


def variant_changes(model: str, name: str) -> tuple[dict, dict, dict, str | None]:
    """What variant ``name`` of ``model`` changes: (profile fields, model_cfg entries, fit()
    levers, warm-start zoo key or None); a :data:`COMBOS` name unites its parts' changes.
    ConfigError for a name that is no variant of ``model``."""
    profile, cfg, levers, warm = {}, {}, {}, None
    for part in COMBOS.get(model, {}).get(name, (name,)):
        tables = (VARIANTS, CFG_VARIANTS.get(model, {}), FIT_VARIANTS, WARM_VARIANTS.get(model, {}))
        if not any(part in t for t in tables):
            raise ConfigError(f"unknown variant {name!r} for {model}")
        profile.update(VARIANTS.get(part, {}))
        cfg.update(CFG_VARIANTS.get(model, {}).get(part, {}))
        levers.update(FIT_VARIANTS.get(part, {}))
        warm = WARM_VARIANTS.get(model, {}).get(part, warm)
    return profile, cfg, levers, warm


def run_variant(model: str, name: str, real_root: Path, base: config.Profile,
                threads: int = 2) -> dict:
    """Train one variant (resumable) and return its study row."""
    changes, cfg_changes, levers, warm = variant_changes(model, name)
    profile = dataclasses.replace(base, **{**STUDY_PROFILE, **changes, "threads": threads})
    cfg = {**MODEL_CFG[model], **cfg_changes}
    data = [Path(real_root) / d for d in config.REAL_TRAIN_DIRS]
    out = study_dir(model) / f"{name}.pt"
    start = None
    if warm is not None:   # the simulated pretraining is the zoo's model (its cost not counted)
        # the zoo's own recipe, threads included: its checkpoint is shared with the notebooks, and
        # a model trained with another thread count is another model (not bit-identical)
        start = zoo.ensure(warm, base, progress=False).checkpoint
    t0, c0 = time.perf_counter(), time.process_time()
    res = fit(model, cfg, data, profile, out, progress=False, warm_start=start,
              **levers)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"model": model, "lever": name, "val_mse": res.best_val_loss,
            "val_within_5deg": res.val_metrics.get("within_5deg"), "best_epoch": res.best_epoch,
            "epochs": len(res.history),
            "train_s (history)": sum(h["seconds"] for h in res.history),
            "wall_s (this call)": wall, "cpu_s (this call)": cpu,
            "checkpoint": res.checkpoint.name,
            "changes": {**changes, **cfg_changes, **levers, **({"warm_start": warm} if warm else {})}}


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


EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "recipe_study.json"
"""Where ``--export`` writes the study."""
TABLE_COLUMNS = ("model", "lever", "val_mse", "val_within_5deg", "best_epoch", "epochs")
"""The columns of :func:`study_table` (beside ``train_s``: the summed wall time of the epochs, one
thread, two runs sharing the machine's two cores; and ``vs_baseline_%``)."""


def collected_rows(models=tuple(MODEL_CFG), previous: dict | None = None) -> dict:
    """The latest training row per (model, lever) and the latest score row per (model, lever)
    of ``runs/study/<model>/study.json``: {"trained": [...], "scored": [...]}. ``previous`` (an
    exported study) supplies the rows this machine has not run; a local row of the same
    (model, lever) replaces its row."""
    trained, scored = {}, {}
    for row in (previous or {}).get("trained", []):
        trained[(row["model"], row["lever"])] = row
    for row in (previous or {}).get("scored", []):
        scored[(row["model"], row["lever"])] = row
    for model in models:
        path = study_dir(model) / "study.json"
        for row in (json.loads(path.read_text()) if path.is_file() else []):
            (scored if "test" in row else trained)[(row["model"], row["lever"])] = row
    return {"trained": list(trained.values()), "scored": list(scored.values())}


def export(path: Path = EXPORT_PATH, models=tuple(MODEL_CFG), profile: str = "default") -> Path:
    """Write :func:`collected_rows` with how they were made to ``path`` (DataError when none).
    The rows already exported at ``path`` are kept where this machine has no newer one, so a
    study run on part of the models adds to the recorded study instead of replacing it."""
    path = Path(path)
    previous = recorded_study(path) if path.is_file() else None
    rows = collected_rows(models, previous)
    if not rows["trained"]:
        raise DataError(f"{study_dir('*')}: no study rows to export; run the study first")
    doc = {"study": "training recipe (lib.study.recipe_study)", "profile": profile,
           "command": "python -m lib.study.recipe_study --model M --variants ... [--score V]",
           "validation": "last 15 % of each real training run (split by time); the test folder "
                         "only in the scored rows", **rows}
    atomic_write(Path(path), json.dumps(doc, indent=1, default=str) + "\n")
    return Path(path)


def recorded_study(path: Path = EXPORT_PATH) -> dict:
    """The exported study; DataError naming the file when it is missing or malformed."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        ok = isinstance(doc["trained"], list) and isinstance(doc["scored"], list) and doc["trained"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: no recipe-study rows ({exc}); run python -m lib.study.recipe_study "
                        "and --export") from None
    if not ok:
        raise DataError(f"{path}: malformed recipe-study rows")
    return doc


def _zscored(row: dict) -> bool:
    """Whether the row's recipe trains on z-scored labels (the default recipe's lever)."""
    return bool(row.get("changes", {}).get("label_zscore")) and row["lever"] != "zscore_labels"


def _order(rows: list[dict], key: str) -> list[dict]:
    """``rows`` by model (Table I's order), the baseline first, then ``key`` ascending."""
    order = {m: i for i, m in enumerate(MODEL_CFG)}
    return sorted(rows, key=lambda r: (order.get(r["model"], 9), r["lever"] != "baseline",
                                       r["lever"] != "zscore_labels", key(r)))


def study_table(doc: dict) -> list[dict]:
    """The trained rows, each model's baseline first, with the change of validation MSE
    against that model's baseline (%, - = better) and, for the variants built on z-scored
    labels, against the ``zscore_labels`` row (the default recipe)."""
    base = {r["model"]: r["val_mse"] for r in doc["trained"] if r["lever"] == "baseline"}
    zs = {r["model"]: r["val_mse"] for r in doc["trained"] if r["lever"] == "zscore_labels"}
    return [{**{k: r.get(k) for k in TABLE_COLUMNS}, "train_s": r.get("train_s (history)"),
             "vs_baseline_%": (100 * (r["val_mse"] / base[r["model"]] - 1)
                               if r["model"] in base else None),
             "vs_zscore_labels_%": (100 * (r["val_mse"] / zs[r["model"]] - 1)
                                    if _zscored(r) and r["model"] in zs else None)}
            for r in _order(doc["trained"], lambda r: r["val_mse"])]


def scored_table(doc: dict) -> list[dict]:
    """The scored rows: test folder (both lenses) and October folder (left lens), each model's
    baseline and ``zscore_labels`` rows first."""
    return [{"model": r["model"], "lever": r["lever"], "test_mse_rad2": r["test"]["mse"],
             "test_within_5deg_%": r["test"]["within_5deg"],
             "october_mse_rad2": r["october_left"]["mse"], "october_over_test": r["october_over_test"]}
            for r in _order(doc["scored"], lambda r: r["test"]["mse"])]


def main(argv=None) -> int:
    """Run the study's command line; print one JSON line per row."""
    p = argparse.ArgumentParser(prog="python -m lib.study.recipe_study", description=__doc__)
    p.add_argument("--model", choices=tuple(MODEL_CFG), default="cnn_lstm")
    p.add_argument("--variants", default="baseline", help="comma-separated names")
    p.add_argument("--score", default=None, help="score this variant on test + October")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--profile", default="default")
    p.add_argument("--export", nargs="?", const=str(EXPORT_PATH), default=None, metavar="FILE",
                   help="write every model's latest rows to FILE (default docs/studies/recipe_study.json) and stop")
    args = p.parse_args(argv)
    if args.export is not None:
        print(export(Path(args.export), profile=args.profile))
        return 0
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


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())

__all__ = ["EXPORT_PATH", "collected_rows", "export", "recorded_study", "scored_table", "study_table",
           "CFG_VARIANTS", "COMBOS", "FIT_VARIANTS", "STUDY_PROFILE", "VARIANTS", "WARM_VARIANTS", "run_variant", "score", "variant_changes"]
