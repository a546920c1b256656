"""What the authors' detector sees: the red contour it steers by, on real and simulated frames.

The timing study (:mod:`lib.study.timing_study`) finds the detector's error e moving 4-5 times
more between consecutive real frames than between simulated ones. The detector
(:func:`lib.control.lane.detect_line`) steers by the centroid of the *largest* red contour in
rows 200:360, so e moves when the tape moves in the image and also when the contour's extent
changes: where the far, thin part of the tape drops out of the HSV window, the largest contour
ends lower, and on a slanted line its centroid jumps sideways. This module measures both on the
same footing for real and simulated frames (every frame as the detector receives it: real
224x224 frames back in place, :func:`lib.control.lane.real_to_frame`; simulated 640x360 frames
through the real crop and squash, :func:`lib.data.dataset.to_real_format`, first):

- per frame (:func:`contour_features`): e, the contour's area, its top row (the farthest tape it
  reaches), and at three image rows the centre and width of the filled contour;
- per run (:func:`view_stats`): the median of each and its frame-to-frame jitter, the robust sd
  of the second difference over consecutive frames at most 60 ms apart (the timing study's
  statistic);
- the tape's drawn width (:func:`record_width_set`): a PD set recorded as ``pd_train`` (real
  timing, both lenses, JPEG) on the paper track with the tape drawn at another width (the track
  draws the width refitted in the renderer's geometry, 0.038 m; the stereo fit's own 0.032 m
  belongs to its horizons: docs/DECISIONS.md, "The tape's sheen and its width").

``python -m lib.study.detector_view [--widths 0.032 0.038 0.048] [--frames 300] [--export]``
prints one JSON row per group and writes ``docs/studies/detector_view.json``. Fitted on the two
training folders only; nothing here changes the recorded sets or the renderer.
"""
from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from lib import cache, config
from lib.config import get_profile
from lib.control.lane import detect_line, real_to_frame
from lib.data.dataset import to_real_format
from lib.data.real import read_real_folder
from lib.data.sources import load_logs
from lib.errors import ConfigError, one_line
from lib.io import atomic_write
from lib.progress import tqdm
from lib.sim.track import MAX_WIDTH, Track, load_track  # noqa: F401 - Track: width_track's type
from lib.study.calibration_ablation import recorded_rows
from lib.study.calibration_features import band_pixels
from lib.study.realstats import in_tape_window, unwrap_hue
from lib.study.recording import RECORDING_CODE, data_version, ensure_datasets, record_set, record_specs

ROWS = (270, 310, 350)
"""Rows of the 640x360 frame (inside the detector's ROI 200:360) where the contour's centre and
width are read: far, middle and near tape."""
MAX_STEP_S = 0.06
"""Consecutive frames at most this far apart count in the jitter (as in the label statistics)."""
EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "detector_view.json"
"""Where ``--export`` writes the rows."""
BANDS = ((40, 80), (80, 120), (120, 160), (160, 200), (200, 224))
"""Bands of rows of the 224x224 crop (far to near; crop row 40 = frame row 212) for
:func:`band_stats`."""
KEYS = ("e_px", "area_px2", "top_row", *(f"{k}{r}_px" for r in ROWS for k in ("centre", "width")))
"""The per-frame features, in table order (centre: 320 minus the mean column, as e)."""


def contour_features(frame: np.ndarray) -> dict:
    """The detector's view of one (360, 640, 3) BGR frame: ``found``, ``e_px`` (320 - centroid
    column), ``area_px2`` and ``top_row`` of the largest contour, and at each of :data:`ROWS` the
    ``centre<row>_px`` (320 - the mean column) and ``width<row>_px`` of that contour filled (nan
    where the contour does not reach the row or nothing is found). Widths are the detector's
    mask's: its blur and threshold widen a sharp tape by about 1 px a side."""
    det = detect_line(frame)
    out = {k: float("nan") for k in KEYS}
    out["found"] = bool(det.found)
    if not det.found:
        return out
    top = config.ROI_ROWS[0]
    filled = np.zeros_like(det.mask)
    cv2.drawContours(filled, [det.contour - np.array([0, top], np.int32)], -1, 255, -1)
    out.update(e_px=det.error_px, area_px2=det.area, top_row=float(det.contour[:, 0, 1].min()))
    for r in ROWS:
        cols = np.flatnonzero(filled[r - top])
        if cols.size:
            out[f"centre{r}_px"] = float(config.FRAME_W // 2 - cols.mean())
            out[f"width{r}_px"] = float(cols.size)
    return out


def robust_sd(x: np.ndarray) -> float:
    """1.4826 x the median absolute deviation of the finite values of ``x`` (nan for none): the
    jitter statistic of this module and of :func:`lib.study.timing_study.detector_jitter`."""
    x = x[np.isfinite(x)]
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else float("nan")


def view_stats(frames, stamps_s) -> dict:
    """:func:`contour_features` of one run's frames ((N, 360, 640, 3) in time order, stamps in s)
    -> ``frames``, ``found_%``, ``reach<row>_%`` (share of frames whose contour reaches each row)
    and per feature ``<key>`` (median) and ``<key>_jitter`` (1.4826 x the median absolute
    deviation of x_k - (x_(k-1) + x_(k+1)) / 2 over consecutive frames at most
    :data:`MAX_STEP_S` apart)."""
    stamps_s = np.asarray(stamps_s, float)
    if len(frames) < 3 or len(stamps_s) != len(frames):
        raise ConfigError(f"view_stats: {len(frames)} frames and {len(stamps_s)} stamps: need at "
                          "least 3 frames, one stamp each")
    feats = [contour_features(f) for f in frames]
    dt = np.diff(stamps_s)
    ok = (dt[:-1] <= MAX_STEP_S) & (dt[1:] <= MAX_STEP_S)
    out = {"frames": len(feats), "found_%": 100.0 * float(np.mean([f["found"] for f in feats]))}
    for r in ROWS:
        out[f"reach{r}_%"] = 100.0 * float(np.mean([np.isfinite(f[f"width{r}_px"]) for f in feats]))
    for k in KEYS:
        x = np.array([f[k] for f in feats], float)
        d2 = (x[1:-1] - (x[:-2] + x[2:]) / 2)[ok]
        out[k] = float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan")
        out[k + "_jitter"] = robust_sd(d2)
    return out


def pooled(per_run: list[dict]) -> dict:
    """Frame-weighted mean of :func:`crop_view` rows (one per run), the bands' values too."""
    n = np.array([r["frames"] for r in per_run], float)

    def mean(values):
        v = np.array(values, float)
        good = np.isfinite(v)
        return float(np.average(v[good], weights=n[good])) if good.any() else float("nan")
    out = {"frames": int(n.sum())}
    for k in per_run[0]:
        if k not in ("frames", "bands"):
            out[k] = mean([r[k] for r in per_run])
    if "bands" in per_run[0]:
        out["bands"] = [{"band": b["band"], **{k: mean([r["bands"][i][k] for r in per_run])
                                               for k in b if k != "band"}}
                        for i, b in enumerate(per_run[0]["bands"])]
    return out


def crop_view(crops, stamps_s) -> dict:
    """One run's 224x224 crops (time order, stamps in s) -> :func:`view_stats` of the frames the
    detector receives (:func:`lib.control.lane.real_to_frame`) with ``bands``: :func:`band_stats`."""
    return {**view_stats([real_to_frame(c) for c in crops], stamps_s), "bands": band_stats(crops)}


def real_view(root: Path, lens: str = "left") -> list[dict]:
    """One row per real training folder (``lens``): :func:`crop_view` of its frames."""
    rows = []
    for name, folder in zip(("real PD run", "real person run"), config.REAL_TRAIN_DIRS):
        log = read_real_folder(Path(root) / folder, lens)
        rows.append({"frames_of": name, "kind": "real", "lens": lens, "tape_width_m": None,
                     **crop_view(log.images, log.stamps_ns / 1e9)})
    return rows


def sim_view(bags, lens: str = "left") -> dict:
    """:func:`crop_view` of recorded simulated bags (``lens``; each 640x360 image through the
    real crop and squash, :func:`lib.data.dataset.to_real_format`), pooled frame-weighted."""
    per = [crop_view([to_real_format(im) for im in lg.images], lg.stamps_ns / 1e9)
           for lg in load_logs(bags, lens)]
    return pooled(per)


def band_stats(crops) -> list[dict]:
    """The red tape by distance in 224x224 crops (the real data's format; simulated frames through
    :func:`lib.study.calibration_features.to_crop` first): per band of :data:`BANDS` the tape
    component's pixels (:func:`lib.study.calibration_features.tape_component`, a loose red window)
    per frame, the share of them inside the authors' HSV window, their median hue (unwrapped),
    S and V, and the component's median width per row, crop px."""
    acc = {b: {"px": 0, "inside": 0, "hsv": [], "width": []} for b in BANDS}
    for bands in band_pixels(crops, BANDS):
        for b, m, hsv in bands:
            px = hsv[m]
            a = acc[b]
            a["px"] += len(px)
            a["inside"] += int(in_tape_window(px).sum())
            if len(px):
                a["hsv"].append([np.median(unwrap_hue(px[:, 0])), *np.median(px[:, 1:], axis=0)])
                per_row = m.sum(axis=1)
                a["width"].append(float(np.median(per_row[per_row > 0])))
    n = max(len(crops), 1)
    out = []
    for b in BANDS:
        a = acc[b]
        hue, sat, val = (np.median(a["hsv"], axis=0) if a["hsv"] else [float("nan")] * 3)
        out.append({"band": f"{b[0]}-{b[1]}", "tape_px_per_frame": a["px"] / n,
                    "in_window": a["inside"] / a["px"] if a["px"] else float("nan"),
                    "hue": float(hue), "S": float(sat), "V": float(val),
                    "width_px": float(np.median(a["width"])) if a["width"] else float("nan")})
    return out


def check_width(width_m: float) -> float:
    """``width_m`` if it is a tape width the track accepts (0 < w <= MAX_WIDTH m), else ConfigError."""
    if not 0.0 < float(width_m) <= MAX_WIDTH:
        raise ConfigError(f"tape width {width_m!r} m: expected 0-{MAX_WIDTH:g} m")
    return float(width_m)


def width_track(width_m: float, track: str = "paper") -> Track:
    """``track`` with its red centre tape drawn ``width_m`` wide (lane and borders unchanged)."""
    return load_track(track).with_line_width(check_width(width_m))


def record_width_set(width_m: float, folder: Path, frames: int = 300, profile=None) -> list[Path]:
    """The profile's ``pd_train`` spec, ``frames`` long, recorded as the calibrated sets are
    (:func:`lib.study.recording.record_set`) on the paper track with the tape ``width_m`` wide."""
    spec = next(s for s in record_specs(profile or get_profile()) if s.name == "pd_train")
    return record_set(replace(spec, frames=int(frames)), Path(folder), track=width_track(width_m))


def width_rows(widths, frames: int = 300, lens: str = "left", profile=None,
               progress: bool = True) -> list[dict]:
    """One row per tape width: a short ``pd_train``-like set recorded in a temporary folder
    (:func:`record_width_set`) and its :func:`sim_view`."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="detector-view-") as tmp:
        for w in tqdm(list(widths), desc="tape widths", disable=not progress):
            folder = Path(tmp) / f"w{w:g}"
            bags = record_width_set(w, folder, frames, profile)
            rows.append({"frames_of": f"sim pd_train, tape {w:g} m", "kind": "width", "lens": lens,
                         "tape_width_m": float(w), **sim_view(bags, lens)})
            shutil.rmtree(folder)
    return rows


def sim_set_rows(profile=None, lens: str = "left") -> list[dict]:
    """The calibrated recorded sets' rows (``pd_train``, ``human_ccw``; the track's tape width)."""
    profile = profile or get_profile()
    sets = ensure_datasets(profile)
    width = load_track("paper").line_width
    return [{"frames_of": f"sim {name} (recorded set)", "kind": "set", "lens": lens,
             "tape_width_m": width,
             **sim_view(sets[name], lens)} for name in ("pd_train", "human_ccw")]


def band_table(rows: list[dict]) -> list[dict]:
    """The tape by distance: one line per row and band (in-window share, S, V, width)."""
    return [{"frames": r["frames_of"], "crop rows": b["band"],
             "tape px / frame": round(b["tape_px_per_frame"], 1),
             "in the authors' window": round(b["in_window"], 2), "S": round(b["S"], 1),
             "V": round(b["V"], 1), "width (crop px)": round(b["width_px"], 1)}
            for r in rows for b in r["bands"]]


def band_figure(rows: list[dict], kinds=("real", "set")):
    """The tape by distance, real against simulated: per crop-row band (far left, near right)
    the tape pixels per frame, the share inside the authors' HSV window, and the tape's S and V;
    one line per row of ``rows`` whose ``kind`` is in ``kinds`` ("real": the real training runs,
    "set": the recorded sets, "width": the tape-width sets). Returns the figure."""
    import matplotlib.pyplot as plt
    rows = [r for r in rows if r.get("kind") in kinds]
    if not rows:
        raise ConfigError(f"band_figure: no rows of kinds {tuple(kinds)}")
    labels = [r["frames_of"] for r in rows]
    bands = [b["band"] for b in rows[0]["bands"]]
    x = np.arange(len(bands))
    fig, axes = plt.subplots(1, 4, figsize=(13.5, 3.4))
    panels = (("tape_px_per_frame", "tape pixels per frame", "crop px per frame"),
              ("in_window", "inside the authors' HSV window", "share of tape pixels"),
              ("S", "tape saturation (median)", "S, grey levels (0-255)"),
              ("V", "tape value (median)", "V, grey levels (0-255)"))
    for ax, (key, title, unit) in zip(axes, panels):
        for r, label in zip(rows, labels):
            style = "-o" if r["kind"] == "real" else "--s"
            ax.plot(x, [b[key] for b in r["bands"]], style, ms=4, label=label)
        ax.set_xticks(x, bands, fontsize=8)
        ax.set_xlabel("crop rows (far → near)")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
    axes[0].legend(fontsize=7)
    fig.suptitle("The red tape by distance: real frames against simulated ones (left lens)", fontsize=10)
    fig.tight_layout()
    return fig


def table(rows: list[dict]) -> list[dict]:
    """The rows as a short table: medians / jitters of e, area, top row and the middle row's
    width, and how often the contour reaches the far row."""
    r0, r1 = ROWS[0], ROWS[1]
    return [{"frames": r["frames_of"], "lens": r["lens"], "n": r["frames"],
             "e px (median / jitter)": f"{r['e_px']:.1f} / {r['e_px_jitter']:.2f}",
             "area px² (median / jitter)": f"{r['area_px2']:.0f} / {r['area_px2_jitter']:.0f}",
             "top row (median / jitter)": f"{r['top_row']:.0f} / {r['top_row_jitter']:.2f}",
             f"reaches row {r0} (%)": round(r[f"reach{r0}_%"], 1),
             f"width at row {r1} px (median / jitter)":
                 f"{r[f'width{r1}_px']:.1f} / {r[f'width{r1}_px_jitter']:.2f}",
             f"centre at row {r1} px jitter": round(r[f"centre{r1}_px_jitter"], 2)} for r in rows]


def export(rows: list[dict], profile, path: Path = EXPORT_PATH, command: str = "") -> Path:
    """Write ``rows`` with how they were made to ``path`` (JSON, atomically)."""
    doc = {"study": "what the authors' detector sees (lib.study.detector_view)",
           "command": command or "python -m lib.study.detector_view --export",
           "profile": profile.name, "data_version": data_version(profile),
           "code_version": cache.code_version((*RECORDING_CODE, "study/detector_view.py")),
           "python": platform.python_version(), "rows_on": list(ROWS), "rows": rows}
    atomic_write(Path(path), json.dumps(doc, indent=1) + "\n")
    return Path(path)


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path``; DataError naming the file when it is missing or malformed
    (:func:`lib.study.calibration_ablation.recorded_rows`)."""
    return recorded_rows(path, "python -m lib.study.detector_view --export", ("frames_of", "bands"))


def main(argv=None) -> int:
    """The study's command line: one JSON line per row."""
    p = argparse.ArgumentParser(prog="python -m lib.study.detector_view", description=__doc__.split("\n")[0])
    p.add_argument("--widths", type=float, nargs="*", default=[0.032, 0.038, 0.048], metavar="M",
                   help="tape widths of the recorded PD sets, m (default 0.032 0.038 0.048; none: no such row)")
    p.add_argument("--frames", type=int, default=300, help="frames per tape-width set (default 300)")
    p.add_argument("--lens", choices=("left", "right"), default="left", help="lens (default left)")
    p.add_argument("--profile", default=None, help="profile (default: RACECAR_PROFILE)")
    p.add_argument("--export", nargs="?", const=str(EXPORT_PATH), default=None, metavar="FILE",
                   help="write the rows to FILE (default docs/studies/detector_view.json)")
    args = p.parse_args(argv)
    for w in args.widths:
        check_width(w)
    if not 3 <= args.frames <= 100_000:
        raise ConfigError(f"--frames {args.frames}: expected 3-100000")
    root = config.real_data_root()
    if root is None:
        raise ConfigError("the detector view compares with the real frames: set RACECAR_REAL_DATA")
    profile = get_profile(args.profile)
    rows = real_view(root, args.lens) + sim_set_rows(profile, args.lens) + width_rows(
        args.widths, args.frames, args.lens, profile)
    for row in rows:
        print(json.dumps(row), flush=True)
    if args.export is not None:
        cmd = "python -m lib.study.detector_view " + " ".join(sys.argv[1:] if argv is None else argv)
        print(export(rows, profile, Path(args.export), cmd.strip()))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())


__all__ = ["ROWS", "MAX_STEP_S", "robust_sd", "contour_features", "view_stats", "pooled", "real_view", "sim_view", "check_width",
           "width_track", "record_width_set", "width_rows", "sim_set_rows", "table", "export", "main", "load_export",
           "BANDS", "band_stats", "crop_view", "band_table", "band_figure"]
