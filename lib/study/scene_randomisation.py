"""Everything but the tape randomised per frame: does the sim-trained CNN-LSTM then read the real
tape? (a side study of issue 12's sim-to-real figure of merit).

The sim-trained ``cnn_lstm_sim`` reads the real frames 11-22 times worse than the simulated ones
although the simulated tape has the real tape's colours (:mod:`lib.study.tape_salience`): the
tape weighs too little against the rest of the real frame, where the simulated hall, its floor
and its walls are always alike. The textbook remedy is domain randomisation: show the model
frames in which only the tape predicts the label. This probe does it on the recorded frames,
without touching the simulator or the recorded sets:

- :func:`tape_mask` — the red tape of a 224x224 crop (the calibration's loose red window,
  :func:`lib.study.calibration_features.loose_red`, closed and dilated);
- :func:`real_ranges` — the scene statistics the random scenes span, from the two real training
  folders only (per frame, outside the tape: mean V, within-frame V std, mean S; their p1-p99);
- :func:`random_scene` — a random scene: a smooth two-octave noise field at a random scale, a
  tint of a random non-red hue, grey polygons (furniture), dark bands (black tape) and soft
  bright blobs (reflections);
- :func:`randomise_crop` — the crop's tape kept, the rest replaced by a blend of the crop's own
  background and a random scene (the blend weight drawn per frame);
- :func:`run_row` — the calibration ablation's CNN-LSTM trained (or read back) on the calibrated
  sets with every training frame randomised once (:func:`randomised_logs`), scored on the real
  test folder (both lenses and each), the October folder and the two real training folders.

The priors (counts of shapes, the blend's range, the noise's scales) were fixed before any score
was seen, not tuned. ``python -m lib.study.scene_randomisation [--seeds 0 1] [--layouts N]
[--export]`` prints the ranges, the coverage and one JSON object per row (``--export`` merges
them into ``docs/studies/scene_randomisation.json``); each row retrains a CNN-LSTM (about 6 min
on 2 cores). ``--layouts N`` trains on the sets spread over N random layouts
(:mod:`lib.study.track_variety`), randomised the same way."""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.study.calibration_features import S, loose_red

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "scene_randomisation.json"
"""Where ``--export`` writes the study."""
NAME = "scene randomised"
"""The probe's row name (its checkpoint: ``cnn_lstm_sim-scenerand[-seedK].pt`` beside the
ablation's)."""
PCT = (1, 99)
"""Percentiles of the real per-frame statistics that bound the random scenes."""
RED_HUES = (12, 140)
"""OpenCV hues between the loose red window's (:func:`lib.study.calibration_features.loose_red`:
hue <= 12 or >= 140): the only hues a random scene's tint may take."""
STAT_BINS = {"mean_v": np.arange(40, 221, 5.0), "std_v": np.arange(0, 91, 3.0),
             "mean_s": np.arange(0, 61, 2.0)}
"""Histogram bins of the per-frame scene statistics (grey levels)."""


@dataclass(frozen=True)
class SceneRanges:
    """What :func:`random_scene` draws from (uniformly, per frame). The first three come from the
    real training folders (:func:`real_ranges`); the rest are priors fixed before any score."""

    mean_v: tuple = (60.0, 180.0)
    """Mean V of the scene outside the tape, grey levels (real: p1-p99 per frame)."""
    std_v: tuple = (10.0, 50.0)
    """Within-frame V std outside the tape, grey levels (real: p1-p99 per frame)."""
    sat_max: float = 60.0
    """Largest mean saturation of the scene's tint (real: p99 per frame)."""
    blend: tuple = (0.0, 1.0)
    """Weight of the crop's own background against the random scene (0: the scene alone)."""
    cells: tuple = (3, 40)
    """Grid cells across the crop of the coarse noise octave (the fine one has 4x as many)."""
    shapes: int = 4
    """Most grey polygons (furniture, walls) per scene."""
    bands: int = 3
    """Most dark bands (black tape) per scene."""
    blobs: int = 2
    """Most soft bright blobs (reflections) per scene."""
    hue_gap: int = 8
    """The tint's hue keeps this far (OpenCV units) from the loose red window of the tape mask
    (hue <= 12 or >= 140, :data:`RED_HUES`), so that nothing but the tape is red (at least 2:
    the tint's hue is rounded, and its colour's hue moves by a unit on the way back)."""

    def check(self) -> "SceneRanges":
        """Itself, or ConfigError naming the first bad field."""
        for name in ("mean_v", "std_v", "blend", "cells"):
            pair = getattr(self, name)
            if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
                raise ConfigError(f"SceneRanges.{name} {pair!r}: needs a (low, high) pair")
            lo, hi = pair
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
                raise ConfigError(f"SceneRanges.{name} {(lo, hi)!r}: needs 0 <= low <= high")
        if self.mean_v[1] > 255 or self.blend[1] > 1 or self.cells[0] < 1:
            raise ConfigError(f"SceneRanges out of bounds: mean_v {self.mean_v}, blend {self.blend}, "
                              f"cells {self.cells}")
        if not 0 <= self.sat_max <= 255 or not 2 <= self.hue_gap <= (RED_HUES[1] - RED_HUES[0]) // 2:
            raise ConfigError(f"SceneRanges: sat_max {self.sat_max} or hue_gap {self.hue_gap} out of range")
        if min(self.shapes, self.bands, self.blobs) < 0:
            raise ConfigError("SceneRanges: shapes, bands and blobs must be >= 0")
        return self


def tape_mask(crop: np.ndarray, grow_px: int = 1) -> np.ndarray:
    """(224, 224) uint8 0/1: the red tape of a BGR crop (loose red window, 3x3 close), grown by
    ``grow_px`` so that its blurred edge stays with it."""
    if crop.shape != (S, S, 3) or crop.dtype != np.uint8:
        raise DataError(f"tape_mask: a ({S}, {S}, 3) uint8 crop is needed, not {crop.shape} {crop.dtype}")
    m = cv2.morphologyEx(loose_red(cv2.cvtColor(crop, cv2.COLOR_BGR2HSV), crop), cv2.MORPH_CLOSE,
                         np.ones((3, 3), np.uint8))
    return cv2.dilate(m, np.ones((2 * grow_px + 1,) * 2, np.uint8)) if grow_px > 0 else m


def scene_stats(crop: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """Per-frame statistics of a crop outside its tape (``mask``, default :func:`tape_mask`):
    mean V, within-frame V std and mean S, grey levels."""
    mask = tape_mask(crop) if mask is None else mask
    hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)[mask == 0]
    if not len(hsv):
        return {"mean_v": float("nan"), "std_v": float("nan"), "mean_s": float("nan")}
    return {"mean_v": float(hsv[:, 2].mean()), "std_v": float(hsv[:, 2].std()),
            "mean_s": float(hsv[:, 1].mean())}


def real_ranges(root: Path, stride: int = 2) -> tuple[SceneRanges, list[dict]]:
    """:class:`SceneRanges` whose data-driven fields are the p1-p99 (:data:`PCT`) of the two real
    training folders' per-frame :func:`scene_stats` (both lenses, every ``stride``-th frame), and
    those per-frame rows."""
    from lib.data.sources import load_logs
    from lib.study.protocol import real_paths
    rows = []
    for path in real_paths(root)["train"]:
        for lens in ("left", "right"):
            for img in load_logs([path], lens)[0].images[::stride]:
                rows.append({"data": "real train", "lens": lens, **scene_stats(img)})
    if not rows:
        raise DataError(f"{root}: the real training folders hold no frames")
    col = {k: np.array([r[k] for r in rows], float) for k in STAT_BINS}
    lo, hi = PCT
    ranges = SceneRanges(mean_v=tuple(float(np.nanpercentile(col["mean_v"], p)) for p in PCT),
                         std_v=tuple(float(np.nanpercentile(col["std_v"], p)) for p in PCT),
                         sat_max=float(np.nanpercentile(col["mean_s"], hi)))
    return ranges.check(), rows


def _noise(rng: np.random.Generator, cells: int) -> np.ndarray:
    """(224, 224) float32 smooth noise: a cells x cells Gaussian grid, bicubic up-sampled."""
    g = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
    return cv2.resize(g, (S, S), interpolation=cv2.INTER_CUBIC)


def random_scene(rng: np.random.Generator, ranges: SceneRanges = SceneRanges()) -> np.ndarray:
    """One random scene, (224, 224, 3) uint8 BGR, drawn from ``rng`` within ``ranges``: noise of
    two octaves at a random scale with a random mean and contrast, a non-red tint, grey polygons,
    dark bands and soft bright blobs."""
    ranges.check()
    u = rng.uniform
    cells = int(rng.integers(ranges.cells[0], ranges.cells[1] + 1))
    field = _noise(rng, cells) + 0.5 * _noise(rng, 4 * cells)
    field = (field - field.mean()) / max(float(field.std()), 1e-6)
    grey = u(*ranges.mean_v) + u(*ranges.std_v) * field
    for _ in range(int(rng.integers(0, ranges.shapes + 1))):   # furniture: flat grey polygons
        pts = (rng.uniform(-0.2, 1.2, (int(rng.integers(3, 6)), 2)) * S).astype(np.int32)
        cv2.fillPoly(grey, [pts], float(u(0, 255)))
    for _ in range(int(rng.integers(0, ranges.bands + 1))):    # black tape: dark bands
        pts = (rng.uniform(0, 1, (3, 2)) * S).astype(np.int32)
        cv2.polylines(grey, [pts], False, float(u(0, 60)), int(rng.integers(2, 9)))
    yy, xx = np.mgrid[0:S, 0:S].astype(np.float32)
    for _ in range(int(rng.integers(0, ranges.blobs + 1))):    # reflections: soft bright blobs
        cx, cy, sx, sy = u(0, S), u(0, S), u(5, 40), u(5, 60)
        grey += u(40, 160) * np.exp(-0.5 * (((xx - cx) / sx) ** 2 + ((yy - cy) / sy) ** 2))
    hue = float(u(RED_HUES[0] + ranges.hue_gap, RED_HUES[1] - ranges.hue_gap))
    tint = np.uint8([[[hue, u(0, ranges.sat_max), 255]]])
    gains = cv2.cvtColor(tint, cv2.COLOR_HSV2BGR)[0, 0].astype(np.float32) / 255.0
    img = grey[..., None] * (gains / max(float(gains.max()), 1e-6))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def randomise_crop(crop: np.ndarray, rng: np.random.Generator,
                   ranges: SceneRanges = SceneRanges()) -> np.ndarray:
    """``crop`` (224x224 BGR) with its tape (:func:`tape_mask`) kept and the rest replaced by
    ``w * crop + (1 - w) * random_scene`` (w drawn from ``ranges.blend``) -> a new uint8 crop."""
    mask = tape_mask(crop)
    w = float(rng.uniform(*ranges.blend))
    back = cv2.addWeighted(crop, w, random_scene(rng, ranges), 1.0 - w, 0.0)
    out = back.copy()
    np.copyto(out, crop, where=mask[..., None].astype(bool))
    return out


def randomised_logs(logs: list, seed: int, ranges: SceneRanges = SceneRanges()) -> list:
    """The probe's training transform: every image of ``logs`` in the real crop format
    (:func:`lib.data.dataset.to_real_format`) through :func:`randomise_crop`, one stream per log
    (``make_rng(seed, "scene-randomisation", log index)``)."""
    from lib.data.dataset import to_real_format
    ranges.check()
    out = []
    for i, log in enumerate(logs):
        rng = config.make_rng(seed, "scene-randomisation", i)
        out.append(replace(log, images=np.stack([randomise_crop(to_real_format(im), rng, ranges)
                                                 for im in log.images])))
    return out


def probe_checkpoint(profile, seed: int) -> Path:
    """Where the probe's CNN-LSTM at training ``seed`` is kept (beside the ablation's)."""
    from lib.study.timing_study import row_checkpoint
    return row_checkpoint(profile, "scenerand", seed)


def probe_name(n_layouts: int = 0) -> str:
    """A row's name: :data:`NAME`, with the number of random layouts its sets are spread over."""
    return NAME if not n_layouts else f"{NAME}, {n_layouts} random layouts"


def run_row(seed: int, ranges: SceneRanges, profile=None, root: Path | None = None,
            progress: bool = True, n_layouts: int = 0) -> dict:
    """The calibration ablation's CNN-LSTM trained (or read back) through :func:`randomised_logs`
    at training ``seed`` on the calibrated sets, or (``n_layouts`` > 0) on the same sets spread
    over that many random layouts (:func:`lib.study.track_variety.variety_sets`, the sets of its
    probe, reused) -> one row, scored as :func:`lib.study.tape_salience.run_probe` scores."""
    from lib.study import calibration_ablation as ab
    from lib.study.recording import ensure_datasets
    from lib.study.stereo_study import lens_scores
    from lib.study.tape_salience import train_scores
    from lib.study.timing_study import row_checkpoint
    profile = profile or config.get_profile()
    root = Path(root or _root())
    if n_layouts:
        from lib.study import track_variety as tv
        tracks, tag = tv.layouts(n_layouts), f"layouts-{n_layouts}random"
        sets = tv.variety_sets(profile, tracks, config.data_dir() / profile.name / "track_probe" / tag)
        ckpt = row_checkpoint(profile, f"scenerand-{tag}", seed)
    else:
        sets, ckpt = ensure_datasets(profile), probe_checkpoint(profile, seed)
    row = ab.train_and_score(sets, ckpt, root, profile, progress, seed,
                             transform=lambda logs: randomised_logs(logs, seed, ranges))
    return {"probe": probe_name(n_layouts), "seed": seed, "n_layouts": n_layouts, **row,
            **lens_scores(ckpt, root, profile), **train_scores(ckpt, root), **sim_test(ckpt, profile)}


def sim_test(ckpt: Path, profile=None) -> dict:
    """MSE (rad²) of ``ckpt`` on the recorded ``pd_test`` of the paper track, both lenses, its
    frames as recorded (not randomised): what randomising costs on the simulator's own frames."""
    from lib.study.protocol import evaluate_cached
    from lib.study.recording import ensure_datasets
    r = evaluate_cached(ckpt, ensure_datasets(profile)["pd_test"], "sim-pd_test", "both")
    return {"sim_pd_test_mse_rad2": float(r["mse"])}


def layouts_row(seed: int, n_layouts: int, profile=None, root: Path | None = None) -> dict:
    """The row to compare :func:`run_row` at ``n_layouts`` with: the track variety probe on the
    same sets, not randomised (trained or read back), with the real training folders' scores."""
    from lib.study import track_variety as tv
    from lib.study.tape_salience import train_scores
    from lib.study.timing_study import row_checkpoint
    profile = profile or config.get_profile()
    root = Path(root or _root())
    row = tv.run_probe(n_layouts, (), profile, root, seed=seed)
    ckpt = row_checkpoint(profile, f"layouts-{n_layouts}random", seed)
    return {**row, "probe": f"{n_layouts} random layouts", "seed": seed, "n_layouts": n_layouts,
            **train_scores(ckpt, root), **sim_test(ckpt, profile)}


def coverage(real_rows: list[dict], ranges: SceneRanges, profile=None, frames: int = 300,
             seed: int = 0) -> dict:
    """Histograms (:data:`STAT_BINS`) and percentiles of the per-frame :func:`scene_stats` of the
    real training folders (``real_rows``), of ``frames`` recorded training frames per lens as
    they are, and of the same frames randomised: whether the random scenes span the real ones."""
    from lib.data.dataset import to_real_format
    from lib.data.sources import load_logs
    from lib.study.calibration_ablation import TRAIN_SETS
    from lib.study.recording import ensure_datasets
    sets = ensure_datasets(profile)
    rng, sim, rand = config.make_rng(seed, "scene-coverage"), [], []
    for lens in ("left", "right"):
        logs = [g for n in TRAIN_SETS for g in load_logs(sets[n], lens)]
        starts = np.cumsum([0] + [len(g) for g in logs])     # frame k of the pooled logs, not copied
        for k in rng.choice(starts[-1], min(frames, starts[-1]), replace=False):
            j = int(np.searchsorted(starts, k, side="right")) - 1
            crop = to_real_format(logs[j].images[k - starts[j]])
            sim.append({"lens": lens, **scene_stats(crop)})
            rand.append({"lens": lens, **scene_stats(randomise_crop(crop, rng, ranges))})
    out = {}
    for name, rows in (("real training folders", real_rows), ("sim as recorded", sim),
                       ("sim randomised", rand)):
        out[name] = {}
        for key, bins in STAT_BINS.items():
            x = np.array([r[key] for r in rows], float)
            x = x[np.isfinite(x)]
            out[name][key] = {"n": int(len(x)), **{f"p{p}": float(np.percentile(x, p)) for p in (1, 5, 50, 95, 99)},
                              "hist": np.histogram(x, bins)[0].tolist(), "edges": bins.tolist()}
    return out


def coverage_figure(cov: dict):
    """Three panels (mean V, V std, mean S outside the tape): the per-frame histograms (density)
    of the real training folders, the recorded sim frames and the randomised ones."""
    import matplotlib.pyplot as plt
    labels = {"mean_v": "mean V outside the tape, grey levels",
              "std_v": "within-frame V std outside the tape, grey levels",
              "mean_s": "mean S outside the tape, grey levels"}
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, key in zip(axes, STAT_BINS):
        for (name, doc), colour in zip(cov.items(), ("C3", "0.45", "C0")):
            h, e = np.array(doc[key]["hist"], float), np.array(doc[key]["edges"])
            ax.stairs(h / max(h.sum() * np.diff(e)[0], 1e-12), e, color=colour, label=name)
        ax.set_xlabel(labels[key])
        ax.set_ylabel("share of frames per grey level")
    axes[0].legend(fontsize=8)
    fig.suptitle("Per-frame scene statistics: real training folders, simulated frames, randomised")
    fig.tight_layout()
    return fig


def examples_figure(crops: list, seed: int = 0, ranges: SceneRanges = SceneRanges(), k: int = 3):
    """Each crop of ``crops`` (224x224 BGR) as recorded and ``k`` randomised draws of it."""
    import matplotlib.pyplot as plt
    rng = config.make_rng(seed, "scene-examples")
    fig, axes = plt.subplots(len(crops), k + 1, figsize=(2.2 * (k + 1), 2.2 * len(crops)), squeeze=False)
    for row, crop in zip(axes, crops):
        for j, ax in enumerate(row):
            img = crop if j == 0 else randomise_crop(crop, rng, ranges)
            ax.imshow(img[..., ::-1])
            ax.set_title("as recorded" if j == 0 else f"randomised, draw {j}", fontsize=8)
            ax.axis("off")
    fig.tight_layout()
    return fig


def rows_table(rows: list[dict]) -> list[dict]:
    """The study's rows, the columns worth a table (MSE rad²)."""
    keys = ("probe", "seed", "test_mse_rad2", "test_left_mse_rad2", "test_right_mse_rad2",
            "october_mse_rad2", "real_train_mean_mse_rad2", "sim_pd_test_mse_rad2")
    return [{k: r.get(k, "") for k in keys} for r in rows]


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path`` (DataError naming the file when missing or malformed)."""
    from lib.study.calibration_ablation import recorded_rows
    doc = recorded_rows(path, "python -m lib.study.scene_randomisation --export", keys=("probe", "test_mse_rad2"))
    if not isinstance(doc.get("ranges"), dict) or not isinstance(doc.get("coverage"), dict):
        raise DataError(f"{path}: no ranges or coverage")
    return doc


def _root() -> Path:
    from lib.study.protocol import require_real_root
    return require_real_root("the scene randomisation study")


def main(argv=None) -> int:
    """``python -m lib.study.scene_randomisation``: the ranges, the coverage, then per seed the
    calibrated row and the probe's row, one JSON object each."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.scene_randomisation",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                    help="training seeds of the probe and of the calibrated rows (default 0 1)")
    ap.add_argument("--layouts", type=int, default=0,
                    help="spread the sets over this many random layouts (track_variety's, with its "
                         "rows not randomised beside them; default 0: the paper track, with the "
                         "calibrated rows)")
    ap.add_argument("--export", action="store_true",
                    help=f"write {EXPORT_PATH.name} under docs/studies (rows not run kept from it)")
    args = ap.parse_args(argv)
    if any(s < 0 for s in args.seeds):
        raise ConfigError(f"--seeds {args.seeds}: seeds must be >= 0")
    from lib.study.track_variety import MAX_LAYOUTS
    if not 0 <= args.layouts <= MAX_LAYOUTS:
        raise ConfigError(f"--layouts {args.layouts}: needs 0..{MAX_LAYOUTS}")
    from lib.study.recording import data_version
    from lib.study.tape_salience import calibrated_row
    from lib.study.timing_study import row_checkpoint
    profile, root = config.get_profile(), _root()
    ranges, real_rows = real_ranges(root)
    print(json.dumps({"ranges": asdict(ranges)}), flush=True)
    cov = coverage(real_rows, ranges, profile)
    print(json.dumps({k: {s: {p: v[p] for p in ("p1", "p50", "p99")} for s, v in d.items()}
                      for k, d in cov.items()}), flush=True)
    old = load_export(EXPORT_PATH) if args.export and EXPORT_PATH.exists() else {"rows": []}
    if old.get("data_version", data_version(profile)) != data_version(profile):
        print(f"{EXPORT_PATH.name}: its rows belong to data version {old['data_version']}; starting afresh")
        old = {"rows": []}
    rows = list(old["rows"])
    for seed in args.seeds:
        new = [layouts_row(seed, args.layouts, profile, root) if args.layouts
               else {**calibrated_row(seed, profile, root),
                     **sim_test(row_checkpoint(profile, None, seed), profile)}]
        for r in new + [run_row(seed, ranges, profile, root, n_layouts=args.layouts)]:
            rows = [x for x in rows if (x["probe"], x["seed"]) != (r["probe"], r["seed"])] + [r]
            print(json.dumps(r), flush=True)
    if args.export:
        from lib.study.calibration_ablation import study_command, write_study
        rows.sort(key=lambda r: (r.get("n_layouts", 0), r["probe"].startswith(NAME), r["seed"]))
        doc = {"profile": profile.name, "data_version": data_version(profile),
               "command": study_command("python -m lib.study.scene_randomisation", argv, old.get("command", "")),
               "model": "cnn_lstm_sim", "ranges": asdict(ranges), "coverage": cov, "rows": rows}
        print(write_study(doc, EXPORT_PATH))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())
