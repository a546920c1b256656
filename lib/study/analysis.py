"""Offline checks of the PD story: our detector on recorded frames against the recorded labels.

Notebook 01 asks whether our re-implementation of the authors' detector explains the labels
their PD wrote on the real car; notebook 03 reuses the error signals e(k) and e(k) - e(k-1) as
the analogy for temporal context.
"""
from __future__ import annotations

import math

import numpy as np

from lib import config
from lib.control.lane import detect_line, real_to_frame
from lib.progress import tqdm


def detect_errors(images, progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Run the authors' detector on every frame; return e (N,) px (NaN when lost) and found (N,).

    Frames may be 640x360 ZED frames or the real data's 224x224 crops, which are put back at
    rows 180:360 of a 640x360 frame first (:func:`lib.control.lane.real_to_frame`).
    """
    errors = np.full(len(images), np.nan)
    for i, img in enumerate(tqdm(images, desc="detecting the line", disable=not progress)):
        if img.shape[:2] == (config.REAL_SIZE, config.REAL_SIZE):
            img = real_to_frame(img)
        det = detect_line(img)
        if det.found:
            errors[i] = det.error_px
    return errors, ~np.isnan(errors)


def previous_in_run(values: np.ndarray, log) -> np.ndarray:
    """values[k-1] of the same camera and run as frame k (NaN for the first frame of each)."""
    prev = np.full(len(values), np.nan)
    same = (log.camera[1:] == log.camera[:-1])
    prev[1:] = np.where(same, values[:-1], np.nan)
    return prev


def fit_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares y = a x + b over the finite pairs; returns (a, b)."""
    ok = np.isfinite(x) & np.isfinite(y)
    a, b = np.polyfit(x[ok], y[ok], 1)
    return float(a), float(b)


def _score(pred: np.ndarray, y: np.ndarray) -> dict:
    ok = np.isfinite(pred) & np.isfinite(y)
    return {"mse": float(np.mean((pred[ok] - y[ok]) ** 2)),
            "corr": float(np.corrcoef(pred[ok], y[ok])[0, 1]), "n": int(ok.sum())}


def detector_vs_labels(log, kp: float = config.KP, kd: float = config.KD,
                       progress: bool = True) -> dict:
    """How well our detector's error explains the labels of ``log`` (one camera, time order).

    Returns e, labels, found, the fit label ~ a e + b (and a against Kp pi/180), and the MSE and
    correlation of the P and PD terms computed from our e, at lag 0 (e(k) vs label(k)) and lag 1
    (e(k-1) vs label(k): the car's recorder pairs each image with the latest command received
    before it, i.e. the one computed from an earlier frame).
    """
    e, found = detect_errors(log.images, progress)
    y = log.steering.astype(np.float64)
    e_prev = previous_in_run(e, log)
    to_rad = math.pi / 180.0
    p_term = kp * e * to_rad
    pd_term = (kp * e + kd * (e - e_prev)) * to_rad
    a, b = fit_line(e, y)
    lag1_p, lag1_pd = previous_in_run(p_term, log), previous_in_run(pd_term, log)
    return {"e": e, "labels": y, "found": found, "detection_rate": float(found.mean()),
            "a": a, "b": b, "kp_rad_per_px": kp * to_rad, "a_over_kp": a / (kp * to_rad),
            "p_lag0": _score(p_term, y), "pd_lag0": _score(pd_term, y),
            "p_lag1": _score(lag1_p, y), "pd_lag1": _score(lag1_pd, y),
            "fit": _score(a * e + b, y)}


def summary_rows(results: dict[str, dict]) -> list[dict]:
    """One table row per {name: detector_vs_labels result}."""
    rows = []
    for name, r in results.items():
        rows.append({"frames": name, "n": len(r["e"]), "detected_%": 100 * r["detection_rate"],
                     "a_rad_per_px": r["a"], "a / (Kp*pi/180)": r["a_over_kp"],
                     "b_rad": r["b"], "mean_e_px": float(np.nanmean(r["e"])),
                     "MSE P lag0": r["p_lag0"]["mse"], "MSE PD lag0": r["pd_lag0"]["mse"],
                     "MSE P lag1": r["p_lag1"]["mse"], "MSE PD lag1": r["pd_lag1"]["mse"],
                     "corr P lag0": r["p_lag0"]["corr"], "corr PD lag1": r["pd_lag1"]["corr"]})
    return rows


def stereo_offset_px(depth_m: float, fx: float, baseline: float = config.ZED_BASELINE) -> float:
    """Disparity of a floor point at ``depth_m``: how far left the line sits in the right lens, px."""
    return fx * baseline / depth_m
