"""The model's input reduced to the tape: how much of the sim-to-real gap is the frame's
appearance, and how much the tape's geometry and the labels? (a side study of issue 12's
sim-to-real figure of merit).

Every probe so far changed how the training frames look (colours, the scene around the tape,
the layout, the lens geometry) and left the sim-trained CNN-LSTM reading the real test folder at
1.4-1.7e-2 rad², its right lens at 1.8-2.7e-2, while the authors' detector, which sees only the
red pixels, relates to the real labels with r 0.91 / 0.93 on the two lenses
(:mod:`lib.study.lens_reading`). This study changes what the model sees instead, identically on
the simulated frames it trains on and on every frame it is scored on:

- ``"frames"`` — the 224x224 crops as they are (the calibrated model, read back);
- ``"tape emphasised"`` — :func:`emphasise`: the tape's pixels (:func:`tape_pixels`) at full
  saturation, everything else as it was (the tape's weight against the rest of the frame raised
  in both worlds alike);
- ``"tape mask only"`` — :func:`mask_only`: the binary tape mask, white on black, nothing else
  (a learned detector: the appearance gone, the tape's position and shape kept);
- ``"tape mask, near rows"`` — the mask with the rows above :func:`reach_row` cleared: the real
  tape's pixels reach less far up the crop than the simulated tape's (the recorded sets' median
  top row of the mask 56-58 on the left lens, 88-89 on the right, against about 88 and 122 on
  the real frames), so the mask alone still shows the two worlds apart; cut at the row the real
  training folders' tape reaches in a typical frame, both worlds show the same stretch of floor.

If the mask-only model transfers where the frame model does not, the gap is in the frames'
appearance; if it fails on the real right lens too, the tape's geometry or the labels of that
lens differ between the worlds. The variants are fixed before any score was seen (no
thresholds of their own: the tape's pixels are the calibration's loose red window, closed, as
:func:`lib.study.scene_randomisation.tape_mask` keeps them), nothing is fitted to a real folder.
The two real training folders are the column a choice may use; the test and October folders
only score. Nothing in the simulator or the recorded sets changes.

``python -m lib.study.tape_input [--inputs ...] [--sets ...] [--seeds 0 1] [--closed-loop]
[--export]`` prints one JSON object per row (``--export`` merges them into
``docs/studies/tape_input.json``); each new row trains a CNN-LSTM (about 5 min on 2 cores).
``--sets`` trains on other sets (:data:`SETS`); ``--closed-loop`` drives the calibrated sets'
frame and near-mask models on the paper track (:func:`closed_loop`, about 5 min on 2 cores).
Notebook 03 shows the export (:func:`rows_table`, :func:`inputs_figure`, the closed-loop summary).
"""
from __future__ import annotations

import argparse
import functools
import json
import shlex
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.study.calibration_features import S

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "tape_input.json"
"""Where ``--export`` writes the study."""
COMMAND = "python -m lib.study.tape_input"
"""The study's command."""


def tape_pixels(crop: np.ndarray) -> np.ndarray:
    """(224, 224) bool: the red tape of a 224x224 BGR crop (the loose red window, 3x3 close)."""
    from lib.study.scene_randomisation import tape_mask
    return tape_mask(crop, grow_px=0).astype(bool)


def emphasise(crop: np.ndarray) -> np.ndarray:
    """``crop`` with its tape's pixels (:func:`tape_pixels`) at saturation 255, hue and value
    kept, the rest unchanged -> a new (224, 224, 3) uint8 crop."""
    hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
    hsv[..., 1][tape_pixels(crop)] = 255
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def mask_only(crop: np.ndarray) -> np.ndarray:
    """The tape mask of ``crop`` (:func:`tape_pixels`) as a (224, 224, 3) uint8 image: 255 on the
    tape, 0 elsewhere."""
    return np.repeat(tape_pixels(crop)[..., None].astype(np.uint8) * 255, 3, axis=2)


def near_mask(crop: np.ndarray, row: int) -> np.ndarray:
    """:func:`mask_only` with the rows above ``row`` (0..224) cleared."""
    if not 0 <= row <= S:
        raise ConfigError(f"near_mask: row {row} outside 0..{S}")
    out = mask_only(crop)
    out[:row] = 0
    return out


def top_rows(crops) -> np.ndarray:
    """Per 224x224 crop the top row of its tape's pixels (:func:`tape_pixels`), NaN without tape."""
    out = []
    for c in crops:
        r = np.flatnonzero(tape_pixels(c).any(axis=1))
        out.append(float(r[0]) if len(r) else np.nan)
    return np.array(out)


@functools.lru_cache(maxsize=4)
def reach_row(root: Path, stride: int = 2) -> int:
    """The row the real tape reaches in a typical frame: per lens the median :func:`top_rows` of
    the two real training folders (every ``stride``-th frame, both runs pooled), the larger of
    the two lenses (the one that sees less far) -> a row of the 224x224 crop."""
    from lib.data.sources import load_logs
    from lib.study.protocol import real_paths
    med = []
    for lens in ("left", "right"):
        tops = np.concatenate([top_rows(g.images[::stride]) for g in load_logs(real_paths(root)["train"], lens)])
        if not np.isfinite(tops).any():
            raise DataError(f"{root}: no tape found on the real training folders' {lens} lens")
        med.append(float(np.nanmedian(tops)))
    return int(round(max(med)))


INPUTS = {"frames": None, "tape emphasised": emphasise, "tape mask only": mask_only,
          "tape mask, near rows": near_mask}
"""The model's input: name -> the transform of a 224x224 crop (None: the crop as it is;
``near_mask`` takes :func:`reach_row` as its second argument)."""
CHECKPOINT_TAGS = {"frames": None, "tape emphasised": "tapeemph", "tape mask only": "tapemask",
                   "tape mask, near rows": "tapemasknear"}
"""Each input's checkpoint beside the ablation's (``cnn_lstm_sim-<tag>[-seedK].pt``; None: the
calibrated model itself)."""


SETS = ("calibrated", "64 random layouts", "reconstructed track, trimmed")
"""What a row trains on: the calibrated sets (the paper track), the same sets spread over 64
random layouts (:mod:`lib.study.track_variety`'s probe sets), or recorded on the reconstructed
real track with the real PD run's measured steering trim (:func:`lib.study.track_variety.real_track_sets`,
the trim from the committed ``docs/studies/real_track.json``): the two changes that bring the
experts' labels to the real ones (docs/DECISIONS.md, "Where the real car drove")."""


def check_sets(names) -> list[str]:
    """``names`` as a list, or ConfigError naming the first that is not one of :data:`SETS`."""
    for n in names:
        if n not in SETS:
            raise ConfigError(f"sets {n!r}: needs one of {', '.join(SETS)}")
    return list(names)


def measured_trim() -> float:
    """The real PD run's zero-yaw command (rad, 3 decimals) of the committed real-track study."""
    from lib.study import real_track as rt
    row = next((r for r in rt.load_export()["rows"] if r["source"] == "real PD run"), None)
    if row is None:
        raise DataError(f"{rt.EXPORT_PATH}: no real PD run row; run python -m lib.study.real_track --export")
    return round(float(row["zero_yaw_command_rad"]), 3)


def training_sets(name: str, profile) -> tuple[dict, str | None]:
    """Sets ``name`` (:data:`SETS`) -> ({set name: bags}, the checkpoint tag's suffix or None),
    recorded or reused."""
    from lib.study import track_variety as tv
    from lib.study.recording import ensure_datasets
    name = check_sets([name])[0]
    if name == "calibrated":
        return ensure_datasets(profile), None
    if name == "64 random layouts":
        tag = "layouts-64random"
        return tv.variety_sets(profile, tv.layouts(64), config.data_dir() / profile.name / "track_probe" / tag), tag
    track, sets = tv.real_track_sets(profile, offset_rad=measured_trim())
    return sets, "track-" + track


def check_inputs(names) -> list[str]:
    """``names`` as a list, or ConfigError naming the first that is not one of :data:`INPUTS`."""
    for n in names:
        if n not in INPUTS:
            raise ConfigError(f"input {n!r}: needs one of {', '.join(INPUTS)}")
    return list(names)


def input_fn(name: str, row: int | None = None):
    """Input ``name``'s transform of one crop (None for ``"frames"``); ``row``: the cut of
    ``"tape mask, near rows"`` (needed there, ConfigError without it)."""
    fn = INPUTS[check_inputs([name])[0]]
    if fn is near_mask:
        if row is None:
            raise ConfigError(f"input {name!r} needs its row (reach_row of the real training folders)")
        return functools.partial(near_mask, row=row)
    return fn


def transformed(logs: list, name: str, row: int | None = None) -> list:
    """``logs`` with every image in the real crop format (:func:`lib.data.dataset.to_real_format`)
    through input ``name``'s transform (``"frames"``: the crops as they are; ``row``: see
    :func:`input_fn`)."""
    from lib.data.dataset import to_real_format
    fn = input_fn(name, row)
    out = []
    for log in logs:
        crops = [to_real_format(im) for im in log.images]
        out.append(replace(log, images=np.stack([c if fn is None else fn(c) for c in crops])))
    return out


def checkpoint(profile, name: str, seed: int, sets_tag: str | None = None) -> Path:
    """Where input ``name``'s CNN-LSTM at training ``seed`` is kept (``sets_tag``: of sets other
    than the calibrated ones, :func:`training_sets`). The training's fingerprint holds no digest
    of the transformed frames: a checkpoint is read back whatever transform (or cut row) made
    it, so delete it when an input's transform changes."""
    from lib.study.timing_study import row_checkpoint
    tag = "-".join(x for x in (CHECKPOINT_TAGS[check_inputs([name])[0]], sets_tag) if x) or None
    return row_checkpoint(profile, tag, seed)


def scored_folders(root: Path, profile) -> list[tuple[str, list, str]]:
    """(key, paths, lens) of every folder a row is scored on: the real test folder's lenses, the
    October folder's left lens, each lens of the two real training folders, the recorded
    ``pd_test`` (both lenses)."""
    from lib.study.protocol import real_paths
    from lib.study.recording import ensure_datasets
    paths = real_paths(root)
    out = [("test left", [paths["test"]], "left"), ("test right", [paths["test"]], "right"),
           ("october", [paths["crossday"]], "left")]
    out += [(f"train {Path(p).name} {lens}", [p], lens) for p in paths["train"] for lens in ("left", "right")]
    return out + [("sim pd_test", ensure_datasets(profile)["pd_test"], "both")]


def score(ckpt: Path, name: str, root: Path, profile, row: int | None = None) -> dict:
    """MSE (rad²), mean error (rad) and correlation with the labels of ``ckpt`` on every
    :func:`scored_folders` entry, its frames through input ``name`` (``row``: see
    :func:`input_fn`) -> {key: {...}}; cached beside the checkpoint under the input's name."""
    from lib.data.sources import load_logs
    from lib.study.protocol import evaluate_cached
    out = {}
    for key, paths, lens in scored_folders(root, profile):
        cap = 0 if key == "sim pd_test" else profile.real_max_frames
        logs = transformed(load_logs(paths, lens, max_frames=cap), name, row)
        r = evaluate_cached(ckpt, logs, f"tape-input {name} {key}" + (f" row {row}" if row is not None else ""), lens)
        e = r["pred"] - r["true"]
        out[key] = {"mse_rad2": float(r["mse"]), "bias_rad": float(e.mean()), "n": int(len(e)),
                    "corr": float(np.corrcoef(r["pred"], r["true"])[0, 1]) if np.std(r["pred"]) > 0 else 0.0}
    return out


def run_row(name: str, seed: int, profile=None, root: Path | None = None, progress: bool = True,
            sets: str = "calibrated") -> dict:
    """The calibration ablation's CNN-LSTM trained (or read back) at training ``seed`` on
    ``sets`` (:data:`SETS`) through input ``name``, scored through the same input -> one row."""
    from lib.study.calibration_ablation import train_recipe
    profile = profile or config.get_profile()
    root = Path(root or _root())
    train_sets, sets_tag = training_sets(sets, profile)
    ckpt = checkpoint(profile, name, seed, sets_tag)
    row = reach_row(root) if INPUTS[name] is near_mask else None
    res = train_recipe(train_sets, ckpt, profile, progress, seed,
                       transform=None if INPUTS[name] is None else (lambda logs: transformed(logs, name, row)))
    s = score(ckpt, name, root, profile, row)
    left, right = s["test left"], s["test right"]
    both = (left["mse_rad2"] * left["n"] + right["mse_rad2"] * right["n"]) / (left["n"] + right["n"])
    train = {k: v["mse_rad2"] for k, v in s.items() if k.startswith("train ")}
    return {"input": name, "sets": sets, "seed": seed, "checkpoint": ckpt.name, "cut_row": row, "test_mse_rad2": both,
            "test_left_mse_rad2": left["mse_rad2"], "test_right_mse_rad2": right["mse_rad2"],
            "october_mse_rad2": s["october"]["mse_rad2"], "real_train_mse_rad2": train,
            "real_train_mean_mse_rad2": float(np.mean(list(train.values()))),
            "sim_pd_test_mse_rad2": s["sim pd_test"]["mse_rad2"],
            "val_mse_rad2 (sim)": float(res.best_val_loss), "scores": s}


def input_policy(ckpt: Path, name: str, row: int | None = None):
    """The closed-loop policy of ``ckpt`` (:class:`lib.control.policy.ModelPolicy`, left lens)
    seeing every live frame through input ``name`` (``row``: see :func:`input_fn`), as in
    training: the real crop, the input's transform, then the checkpoint's preprocessing."""
    from lib.control.policy import ModelPolicy
    from lib.data.dataset import to_real_format
    from lib.models.checkpoint import load_checkpoint
    fn = input_fn(name, row)

    class InputPolicy(ModelPolicy):
        def preprocess(self, frame):
            return super().preprocess(to_real_format(frame) if fn is None else fn(to_real_format(frame)))

    model, c = load_checkpoint(ckpt)
    return InputPolicy(model, c["preprocess"], saturation=c.get("label_saturation"),
                       name=f"{c['model_name']}:{Path(ckpt).name} [{name}]")


def input_cost_ms(name: str, row: int | None = None, n: int = 40) -> float:
    """Median wall time of input ``name``'s transform of one crop, ms (rendered paper-track views),
    added to the network's drive latency in the closed loop."""
    import time
    from lib.data.dataset import to_real_format
    from lib.sim.camera import camera_views
    fn = input_fn(name, row)
    if fn is None:
        return 0.0
    crops = [to_real_format(camera_views("paper", s_frac=f)["left"]) for f in np.linspace(0, 1, 8, endpoint=False)]
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(crops[i % len(crops)])
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def _closed_loop_job(job) -> dict:
    """One closed-loop run of a job of :func:`closed_loop_rows` (in a worker process)."""
    from lib.study import grids
    ckpt, name, row, cond, laps, latency_ms, seed = job
    return grids.run_condition(input_policy(Path(ckpt), name, row), cond, laps=laps,
                               latency_ms=latency_ms, seed=seed)


def closed_loop_rows(ckpt: Path, name: str, row: int | None, conds: list, label: str,
                     profile=None, workers: int = 2) -> list[dict]:
    """Input ``name``'s policy of ``ckpt`` driven in every condition of ``conds``
    (:func:`lib.study.grids.conditions`) for the profile's laps, with the network's drive latency
    (:func:`lib.study.timing.drive_latency_ms`) plus :func:`input_cost_ms` -> the grid's rows
    (``controller = label``), not cached."""
    from lib.study.executor import map_jobs
    from lib.study.timing import drive_latency_ms
    profile = profile or config.get_profile()
    latency = round(drive_latency_ms(ckpt) + input_cost_ms(name, row), 1)
    jobs = [(str(ckpt), name, row, c, profile.laps, latency, profile.seed) for c in conds]
    rows = map_jobs(_closed_loop_job, jobs, workers, desc=f"closed loop: {label}")
    return [dict(r, controller=label, latency_ms=latency) for r in rows]


CLOSED_LOOP_INPUTS = ("frames", "tape mask, near rows")
"""The inputs driven in the closed loop (the calibrated sets' models at the profile's seed)."""
CLOSED_LOOP_STARTS = (0.0, 0.5)
"""Start points of the closed-loop grid (fractions of the lap), driven at both speeds, in both
directions and in both lightings (constant, varied)."""


def closed_loop(profile=None, root: Path | None = None, workers: int = 2) -> dict:
    """Each of :data:`CLOSED_LOOP_INPUTS` driven on the paper track: {"rows": the runs,
    "summary": :func:`lib.study.grids.aggregate` by input and speed}."""
    from lib.study import grids
    profile = profile or config.get_profile()
    root = Path(root or _root())
    conds = grids.conditions(profile, starts=CLOSED_LOOP_STARTS, lightings=("constant", "varied"))
    rows = []
    for name in CLOSED_LOOP_INPUTS:
        ckpt = checkpoint(profile, name, profile.seed)
        if not ckpt.is_file():
            raise DataError(f"{ckpt}: no checkpoint; run {COMMAND} --inputs {shlex.quote(name)} --seeds {profile.seed}")
        row = reach_row(root) if INPUTS[name] is near_mask else None
        rows += closed_loop_rows(ckpt, name, row, conds, name, profile, workers)
    return {"rows": rows, "summary": grids.aggregate(rows, by=("controller", "speed", "lighting"))}


def rows_table(rows: list[dict]) -> list[dict]:
    """The study's rows, the columns worth a table (MSE rad²; bias and correlation on the test
    folder's lenses)."""
    out = []
    for r in rows:
        s = r["scores"]
        out.append({"input": r["input"], "sets": r.get("sets", "calibrated"), "seed": r["seed"], "test": r["test_mse_rad2"],
                    "test left": r["test_left_mse_rad2"], "test right": r["test_right_mse_rad2"],
                    "October": r["october_mse_rad2"], "real train (mean of 4)": r["real_train_mean_mse_rad2"],
                    "sim pd_test": r["sim_pd_test_mse_rad2"],
                    "r left / right": f"{s['test left']['corr']:.2f} / {s['test right']['corr']:.2f}",
                    "bias left / right, rad": f"{s['test left']['bias_rad']:+.3f} / {s['test right']['bias_rad']:+.3f}"})
    return out


def frames_row(study: dict, seed: int) -> dict | None:
    """The study's row of the calibrated frame model (``"frames"`` on the calibrated sets) at
    ``seed``: notebook 03's model 2, read back (None when the study has none)."""
    return next((r for r in study["rows"] if r["input"] == "frames" and r["seed"] == seed
                 and r.get("sets", "calibrated") == "calibrated"), None)


def inputs_figure(frames: list, study: dict):
    """Each ``(caption, 224x224 BGR crop)`` of ``frames`` (one figure row) through every input of
    :data:`INPUTS` (one column), the near mask cut at the exported ``study``'s ``cut_row``."""
    import matplotlib.pyplot as plt
    row = next(r["cut_row"] for r in study["rows"] if r.get("cut_row") is not None)
    fig, axes = plt.subplots(len(frames), len(INPUTS), figsize=(2.4 * len(INPUTS), 2.5 * len(frames)), squeeze=False)
    for ax_row, (caption, crop) in zip(axes, frames):
        for ax, name in zip(ax_row, INPUTS):
            fn = input_fn(name, row)
            ax.imshow(cv2.cvtColor(crop if fn is None else fn(crop), cv2.COLOR_BGR2RGB))
            ax.set(xticks=[], yticks=[]), ax.set_title(name, fontsize=8)
        ax_row[0].set_ylabel(caption, fontsize=7)
    fig.suptitle(f"What each input shows the CNN-LSTM (224x224 crops; near rows: cleared above crop row {row})",
                 fontsize=10)
    fig.tight_layout()
    return fig


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path`` (DataError naming the file when missing or malformed)."""
    from lib.study.calibration_ablation import recorded_rows
    return recorded_rows(path, f"{COMMAND} --export", keys=("input", "seed", "test_mse_rad2", "scores"))


def _root() -> Path:
    from lib.study.protocol import require_real_root
    return require_real_root("the tape input study")


def main(argv=None) -> int:
    """``python -m lib.study.tape_input``: per input and seed one row, one JSON object each."""
    ap = argparse.ArgumentParser(prog=COMMAND, description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", nargs="*", default=list(INPUTS),
                    help=f"the model inputs to run (default all: {', '.join(repr(k) for k in INPUTS)}; "
                         "none: only --closed-loop)")
    ap.add_argument("--sets", nargs="+", default=["calibrated"],
                    help=f"the training sets (default calibrated; of {', '.join(repr(k) for k in SETS)})")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds (default 0 1)")
    ap.add_argument("--closed-loop", action="store_true",
                    help=f"also drive {' and '.join(CLOSED_LOOP_INPUTS)} (the calibrated sets' models at the "
                         "profile's seed) on the paper track")
    ap.add_argument("--export", action="store_true",
                    help=f"write {EXPORT_PATH.name} under docs/studies (rows not run kept from it)")
    args = ap.parse_args(argv)
    names, set_names = check_inputs(args.inputs), check_sets(args.sets)
    if any(s < 0 for s in args.seeds):
        raise ConfigError(f"--seeds {args.seeds}: seeds must be >= 0")
    from lib.study.recording import data_version
    profile, root = config.get_profile(), _root()
    old = load_export(EXPORT_PATH) if args.export and EXPORT_PATH.exists() else {"rows": []}
    if old.get("data_version", data_version(profile)) != data_version(profile):
        print(f"{EXPORT_PATH.name}: its rows belong to data version {old['data_version']}; starting afresh")
        old = {"rows": []}
    rows = list(old["rows"])
    key = lambda r: (r["input"], r.get("sets", "calibrated"), r["seed"])
    for sets in set_names:
        for seed in args.seeds:
            for name in names:
                r = run_row(name, seed, profile, root, sets=sets)
                rows = [x for x in rows if key(x) != key(r)] + [r]
                print(json.dumps({k: v for k, v in r.items() if k != "scores"}), flush=True)
    loop = old.get("closed_loop")
    if args.closed_loop:
        loop = closed_loop(profile, root)
        for r in loop["summary"]:
            print(json.dumps(r), flush=True)
    if args.export:
        rows.sort(key=lambda r: (SETS.index(r.get("sets", "calibrated")), list(INPUTS).index(r["input"]), r["seed"]))
        from lib.study.calibration_ablation import study_command, write_study
        doc = {"profile": profile.name, "data_version": data_version(profile),
               "command": study_command(COMMAND, argv, old.get("command", "")), "model": "cnn_lstm_sim",
               "rows": rows, **({"closed_loop": loop} if loop else {})}
        print(write_study(doc, EXPORT_PATH))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())
