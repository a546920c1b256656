"""How the sim-trained models read each lens of the real camera (a side study of issue 12).

Every sim-to-real probe leaves the real test folder's right lens at 1.8-2.7e-2 rad², against
5e-3 to 1.1e-2 on its left lens (docs/DECISIONS.md). Three measurements, no training but one
probe:

- :func:`reading_rows` — per model and per lens, real and simulated: MSE, mean error, the
  correlation of prediction and label, and the prediction's response to the tape's sideways
  position: every frame shifted by ±:data:`SHIFT_PX` 640x360 columns (:func:`shifted`), the
  change of the mean prediction per pixel (a PD reading the tape answers ``config.KP`` = 0.1°/px,
  1.75 mrad/px);
- :func:`right_lens_row` — the calibration ablation's CNN-LSTM trained on the calibrated sets'
  right-lens frames alone: does a model that only ever saw simulated right frames read the real
  ones?
- :func:`detector_rows` — what the authors' detector reads per lens: the label against the
  detector's error e (``label = a + b·e``), real and simulated.

The models are those of notebook 03 and of the scene randomisation study
(:mod:`lib.study.scene_randomisation`, read back: run it first). ``python -m lib.study.lens_reading
[--export]`` prints one JSON object per row (``--export`` writes
``docs/studies/lens_reading.json``).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "lens_reading.json"
"""Where ``--export`` writes the study."""
SHIFT_PX = 20.0
"""Sideways shift of the frames for the position response, 640x360 columns."""
PROBES = {"calibrated": None, "scene randomised": "scenerand", "64 random layouts": "layouts-64random",
          "scene randomised, 64 random layouts": "scenerand-layouts-64random",
          "right lens only": "rightonly"}
"""Sim-trained models at seed 0: their names in the ablation's checkpoints (None: ``cnn_lstm_sim``)."""
ZOO = {"left lens, both ways (notebook 03)": "cnn_lstm_left_both_ways_sim",
       "real, enriched (notebook 03)": "cnn_lstm_real",
       "real, PD folder's left lens (notebook 03)": "cnn_lstm_first_real"}
"""Notebook models read as well."""


def shifted(crop: np.ndarray, px640: float) -> np.ndarray:
    """A 224x224 crop moved sideways by ``px640`` columns of the 640x360 frame (positive: to the
    right), its edge columns replicated."""
    if crop.shape[:2] != (config.REAL_SIZE, config.REAL_SIZE):
        raise DataError(f"shifted: a {config.REAL_SIZE}x{config.REAL_SIZE} crop is needed, not {crop.shape}")
    m = np.float32([[1, 0, px640 * config.REAL_SIZE / config.FRAME_W], [0, 1, 0]])
    return cv2.warpAffine(crop, m, (config.REAL_SIZE,) * 2, flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def scored_data(profile, root: Path) -> dict:
    """{name: (DriveLog of 224x224 crops, lens)}: the real test folder and the recorded
    ``pd_test`` (its first bag), each lens."""
    from lib.data.dataset import to_real_format
    from lib.data.sources import load_logs
    from lib.study.protocol import real_paths
    from lib.study.recording import ensure_datasets
    sim = ensure_datasets(profile)["pd_test"][:1]
    out = {}
    for lens in ("left", "right"):
        g = load_logs(sim, lens)[0]
        out[f"sim pd_test, {lens}"] = (replace(g, images=np.stack([to_real_format(i) for i in g.images])), lens)
        out[f"real test, {lens}"] = (load_logs([real_paths(root)["test"]], lens)[0], lens)
    return out


def reading_row(name: str, ckpt: Path, data: dict, px: float = SHIFT_PX) -> dict:
    """One model's row: per data set of ``data`` (:func:`scored_data`) its MSE (rad²), mean
    error (rad), correlation with the labels and position response (mrad per 640 px column)."""
    from lib.study.protocol import predict_checkpoint
    row = {"model": name, "checkpoint": Path(ckpt).name}
    for key, (log, lens) in data.items():
        r = predict_checkpoint(ckpt, [log], lens)
        e = r["pred"] - r["true"]
        moved = [predict_checkpoint(ckpt, [replace(log, images=np.stack([shifted(i, s) for i in log.images]))],
                                    lens)["pred"] for s in (-px, px)]
        row[key] = {"mse_rad2": float(r["mse"]), "bias_rad": float(e.mean()),
                    "corr": float(np.corrcoef(r["pred"], r["true"])[0, 1]),
                    "shift_response_mrad_per_px": float(np.mean(moved[1] - moved[0]) / (2 * px) * 1e3)}
    return row


def right_lens_row(seed: int = 0, profile=None, root: Path | None = None, progress: bool = True) -> dict:
    """The calibration ablation's CNN-LSTM trained (or read back) at ``seed`` on the calibrated
    sets' right-lens frames alone -> the ablation's columns."""
    from lib.study import calibration_ablation as ab
    from lib.study.recording import ensure_datasets
    from lib.study.timing_study import row_checkpoint
    profile = profile or config.get_profile()
    ckpt = row_checkpoint(profile, PROBES["right lens only"], seed)
    row = ab.train_and_score(ensure_datasets(profile), ckpt, Path(root or _root()), profile, progress, seed,
                             transform=lambda logs: [g.select(g.camera == "right") for g in logs])
    return {"probe": "right lens only", "seed": seed, **row}


def detector_rows(data: dict) -> list[dict]:
    """Per data set of ``data``: the authors' detector's error e on every frame against the
    frame's label (saturated): share found, ``label = a + b·e`` (a rad, b mrad/px), r, median e."""
    from lib.study.analysis import detect_errors
    rows = []
    for key, (log, _) in data.items():
        e, found = detect_errors(log.images, progress=False)
        y = np.clip(log.steering, -config.STEER_LIMIT, config.STEER_LIMIT)
        ok = found & np.isfinite(e)
        if ok.sum() < 3:
            raise DataError(f"{log.source}: the detector finds the line in {int(ok.sum())} frames")
        b, a = np.polyfit(e[ok], y[ok], 1)
        rows.append({"data": key, "found": float(ok.mean()), "a_rad": float(a), "b_mrad_per_px": float(b * 1e3),
                     "r": float(np.corrcoef(e[ok], y[ok])[0, 1]), "median_e_px": float(np.median(e[ok]))})
    return rows


def checkpoints(profile) -> dict:
    """{model name: checkpoint} of :data:`PROBES` (seed 0) and :data:`ZOO`; DataError naming
    the command when a probe's checkpoint is missing."""
    from lib.study import zoo
    from lib.study.timing_study import row_checkpoint
    out = {name: row_checkpoint(profile, tag, profile.seed) for name, tag in PROBES.items()}
    for name, path in out.items():
        if not path.exists() and name != "right lens only":
            raise DataError(f"{path}: missing; run python -m lib.study.scene_randomisation --seeds 0 1 "
                            f"(and --layouts 64) first")
    return {**out, **{name: zoo.checkpoint_path(key, profile) for name, key in ZOO.items()}}


def _root() -> Path:
    from lib.study.protocol import require_real_root
    return require_real_root("the lens reading study")


def main(argv=None) -> int:
    """``python -m lib.study.lens_reading``: the right-lens probe, then a reading row per model
    and the detector's rows, one JSON object each."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.lens_reading", description=__doc__.split("\n")[0])
    ap.add_argument("--shift-px", type=float, default=SHIFT_PX,
                    help=f"sideways shift of the position response, 640x360 columns (default {SHIFT_PX:g})")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.name} under docs/studies")
    args = ap.parse_args(argv)
    if not (np.isfinite(args.shift_px) and 1 <= args.shift_px <= 100):
        raise ConfigError(f"--shift-px {args.shift_px!r}: needs 1..100 columns")
    from lib.study import zoo
    from lib.study.recording import data_version
    profile, root = config.get_profile(), _root()
    probe = right_lens_row(profile.seed, profile, root)
    print(json.dumps(probe), flush=True)
    for key in ZOO.values():
        zoo.ensure(key, profile, progress=False)
    data = scored_data(profile, root)
    rows = []
    for name, ckpt in checkpoints(profile).items():
        rows.append(reading_row(name, ckpt, data, args.shift_px))
        print(json.dumps(rows[-1]), flush=True)
    det = detector_rows(data)
    for r in det:
        print(json.dumps(r), flush=True)
    if args.export:
        from lib.study.calibration_ablation import study_command, write_study
        doc = {"profile": profile.name, "data_version": data_version(profile),
               "command": study_command("python -m lib.study.lens_reading", argv),
               "shift_px": args.shift_px, "right_lens_probe": probe, "rows": rows, "detector": det}
        print(write_study(doc, EXPORT_PATH))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())
