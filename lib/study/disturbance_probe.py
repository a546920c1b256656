"""Which image disturbance makes the detector's error jitter as on the real frames?

:mod:`lib.study.detector_noise` finds the real PD's e jitter in the image, not in the car's
motion. This probe asks which kind of per-frame image disturbance could make it, by the
*signature* each leaves on the detector's contour, measured the same way on the real training
runs and on the recorded simulated ``pd_train`` frames with a disturbance applied (each frame,
then the real files' format, :func:`lib.study.format_study.real_format`):

- ``chroma``: sensor noise independent per pixel and channel, std ``level`` grey levels;
- ``tape_saturation``: the red tape's saturation times a smooth random field (a 9x16 grid of
  N(1, ``level``), bicubic), drawn anew each frame: a sheen that flickers;
- ``roll``: the image rotated about the principal point by N(0, ``level``) degrees each frame:
  a camera that shakes.

The signature (:func:`signature`): the e jitter and the jitter of the contour's top row (the
detector view's statistic), the tape's median S jitter, and correlations of the frame-to-frame
second differences — of the tape's centre at rows 310 and 350 (a camera roll moves both
together), of e with the top row (a flickering far end drags the centroid), of e with the centre
at row 350. ``python -m lib.study.disturbance_probe [--frames 600]`` prints one JSON row per
source (docs/DECISIONS.md, "Which image disturbance?"). Nothing here changes the recorded sets
or the renderer.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.control.lane import real_to_frame
from lib.data.real import read_real_folder
from lib.data.sources import load_logs
from lib.errors import ConfigError, one_line
from lib.study.detector_view import MAX_STEP_S, contour_features, robust_sd
from lib.study.format_study import real_format
from lib.study.realstats import frame_flicker
from lib.study.recording import ensure_datasets

KINDS = ("chroma", "tape_saturation", "roll")
"""The disturbances :func:`disturb` knows."""
LEVELS = {"chroma": (3.0, 6.0, 12.0), "tape_saturation": (0.1, 0.2), "roll": (0.3, 0.6, 1.0)}
"""Levels of each kind in :func:`probe_rows` (grey levels; field std; degrees)."""
FIELD_CELLS = (9, 16)
"""Rows and columns of the tape-saturation field's random grid (one cell ≈ 40 px)."""


def disturb(frame: np.ndarray, kind: str, level: float, rng: np.random.Generator) -> np.ndarray:
    """One (360, 640, 3) uint8 BGR frame with the disturbance ``kind`` of ``level`` drawn from
    ``rng`` (a new array; level 0 returns an unchanged copy)."""
    if kind not in KINDS:
        raise ConfigError(f"disturbance {kind!r}: expected one of {', '.join(KINDS)}")
    try:
        level = float(level)
    except (TypeError, ValueError):
        raise ConfigError(f"disturbance {kind}: level {level!r} is not a number") from None
    if not (math.isfinite(level) and level >= 0):
        raise ConfigError(f"disturbance {kind}: level {level!r} must be finite and >= 0")
    if level == 0:
        return frame.copy()
    if kind == "chroma":
        noisy = frame.astype(np.float32) + rng.normal(0.0, level, frame.shape).astype(np.float32)
        return np.clip(np.round(noisy), 0, 255).astype(np.uint8)
    if kind == "roll":
        h, w = frame.shape[:2]
        M = cv2.getRotationMatrix2D((w / 2, h / 2), float(rng.normal(0.0, level)), 1.0)
        return cv2.warpAffine(frame, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV).astype(np.float32)
    red = ((hsv[..., 0] >= 140) | (hsv[..., 0] <= 10)) & (hsv[..., 1] > 25)   # a loose red window
    field = cv2.resize(rng.normal(1.0, level, FIELD_CELLS).astype(np.float32),
                       (frame.shape[1], frame.shape[0]), interpolation=cv2.INTER_CUBIC)
    hsv[..., 1] = np.where(red, np.clip(hsv[..., 1] * field, 0, 255), hsv[..., 1])
    return cv2.cvtColor(np.round(hsv).astype(np.uint8), cv2.COLOR_HSV2BGR)


def _second_differences(values, stamps_s) -> np.ndarray:
    """x_k - (x_(k-1) + x_(k+1)) / 2 over consecutive frames at most MAX_STEP_S apart."""
    x, dt = np.asarray(values, float), np.diff(np.asarray(stamps_s, float))
    ok = (dt[:-1] <= MAX_STEP_S) & (dt[1:] <= MAX_STEP_S)
    return (x[1:-1] - (x[:-2] + x[2:]) / 2)[ok]


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation over the entries where both are finite (nan with fewer than 10)."""
    m = np.isfinite(a) & np.isfinite(b)
    if m.sum() < 10 or np.std(a[m]) == 0 or np.std(b[m]) == 0:
        return float("nan")
    return float(np.corrcoef(a[m], b[m])[0, 1])


def signature(crops, stamps_s) -> dict:
    """The detector's signature on 224x224 crops in time order (stamps in s): ``e_jitter_px``,
    ``top_row``, ``top_row_jitter_px``, ``tape_s_jitter``, and the correlations ``r_centre310_350``,
    ``r_e_top``, ``r_e_centre350`` of the second differences (module docstring). The jitters and
    the median top row are :func:`lib.study.detector_view.view_stats`'s, from the same features."""
    if len(crops) < 3 or len(stamps_s) != len(crops):
        raise ConfigError(f"signature: {len(crops)} frames and {len(stamps_s)} stamps: need at "
                          "least 3 frames, one stamp each")
    feats = [contour_features(real_to_frame(c)) for c in crops]   # once per frame: the costly part
    d = {k: _second_differences([f[k] for f in feats], stamps_s)
         for k in ("e_px", "top_row", "centre310_px", "centre350_px")}
    top = np.array([f["top_row"] for f in feats], float)
    return {"frames": len(crops), "e_jitter_px": robust_sd(d["e_px"]),
            "top_row": float(np.nanmedian(top)) if np.isfinite(top).any() else float("nan"),
            "top_row_jitter_px": robust_sd(d["top_row"]),
            "tape_s_jitter": frame_flicker(crops, stamps_s)["tape_s_jitter"],
            "r_centre310_350": _corr(d["centre310_px"], d["centre350_px"]),
            "r_e_top": _corr(d["e_px"], d["top_row"]), "r_e_centre350": _corr(d["e_px"], d["centre350_px"])}


def disturbed_crops(images, kind: str | None, level: float = 0.0, seed: int = 0) -> np.ndarray:
    """(N, 360, 640, 3) simulated frames, each disturbed (``kind`` None: as they are), in the real
    files' format: (N, 224, 224, 3). The draws come from ``make_rng(seed, "disturbance", kind)``."""
    if kind is None:
        return real_format(images)
    rng = config.make_rng(seed, "disturbance", kind)
    return real_format(np.stack([disturb(im, kind, level, rng) for im in images]))


def probe_rows(real_root=None, frames: int = 600, levels=None, seed: int = 0) -> list[dict]:
    """One :func:`signature` row per source: the real training runs' left lens (with
    ``real_root``), then the first ``frames`` left frames of the recorded default ``pd_train``
    run as they are and with each kind at each of ``levels`` (default :data:`LEVELS`)."""
    rows = []
    if real_root:
        for name, folder in zip(("real PD run", "real person run"), config.REAL_TRAIN_DIRS):
            log = read_real_folder(Path(real_root) / folder, "left")
            rows.append({"source": name, "kind": None, "level": None,
                         **signature(log.images, log.stamps_ns / 1e9)})
    log = load_logs(ensure_datasets(config.get_profile())["pd_train"], "left")[0]
    images, stamps = log.images[:frames], log.stamps_ns[:frames] / 1e9
    for kind, lv in [(None, 0.0)] + [(k, v) for k, vs in (levels or LEVELS).items() for v in vs]:
        rows.append({"source": "sim pd_train" if kind is None else f"sim pd_train + {kind}",
                     "kind": kind, "level": lv if kind else None,
                     **signature(disturbed_crops(images, kind, lv, seed), stamps)})
    return rows


def main(argv=None) -> int:
    """``python -m lib.study.disturbance_probe [--frames N]``: one JSON row per source."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.disturbance_probe", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600, help="simulated frames per source (default 600)")
    args = ap.parse_args(argv)
    if args.frames < 3:
        raise ConfigError(f"--frames {args.frames}: need at least 3")
    for row in probe_rows(config.real_data_root(), args.frames):
        print(json.dumps(row))
    return 0


def _cli(argv=None) -> int:
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())
