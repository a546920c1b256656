"""lib.study.analysis: the detector on synthetic frames, lags within a run, the fit against labels."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lib import config
from lib.study.analysis import (detect_errors, detector_vs_labels, fit_line, previous_in_run,
                          stereo_offset_px, summary_rows)
from lib.control.lane import detect_line
from lib.data import DriveLog

TAPE = (98, 91, 170)  # BGR; OpenCV hue 177, saturation 119: inside the authors' red range
K_RAD = config.KP * math.pi / 180  # rad of steering per px of error (the P term)


def test_tape_colour_is_red_in_hsv():
    h, s, v = cv2.cvtColor(np.uint8([[TAPE]]), cv2.COLOR_BGR2HSV)[0, 0]
    assert 154 <= h <= 180 and s >= 60


def frame_with_line(centre: int | None, h: int = config.FRAME_H, w: int = config.FRAME_W,
                    half: int = 10) -> np.ndarray:
    """A grey (h, w, 3) floor with a vertical tape of 2*half+1 columns centred on ``centre``."""
    img = np.full((h, w, 3), 128, np.uint8)
    if centre is not None:
        img[:, centre - half:centre + half + 1] = TAPE
    return img


def make_log(images, labels, camera=None) -> DriveLog:
    n = len(images)
    camera = np.full(n, "left") if camera is None else np.asarray(camera)
    return DriveLog(images=np.stack(images), steering=np.float32(labels),
                    stamps_ns=np.arange(n, dtype=np.int64) * 40_000_000, camera=camera,
                    source=Path("/fake/run"), run="run")


def test_detect_errors_full_frames():
    centres = [60, 200, 320, 401, 590]
    imgs = np.stack([frame_with_line(c) for c in centres] + [frame_with_line(None)])
    e, found = detect_errors(imgs, progress=False)
    assert e.shape == (6,) and found.dtype == bool
    assert found.tolist() == [True] * 5 + [False]
    assert np.isnan(e[5])
    # e = 320 - cx, positive when the line is left of the centre (within the detector's 1 px)
    assert np.all(np.abs(e[:5] - (320 - np.array(centres))) <= 1.5), e


def test_detect_errors_real_224_crops():
    # a column c of the 224x224 crop sits at (c + 0.5) * 640 / 224 - 0.5 of the 640 frame
    centres = [25, 80, 112, 150, 205]
    imgs = [frame_with_line(c, config.REAL_SIZE, config.REAL_SIZE, half=4) for c in centres]
    imgs.append(frame_with_line(None, config.REAL_SIZE, config.REAL_SIZE))
    e, found = detect_errors(imgs, progress=False)  # a list of frames works too
    want = 320 - ((np.array(centres) + 0.5) * config.FRAME_W / config.REAL_SIZE - 0.5)
    assert found.tolist() == [True] * 5 + [False]
    assert np.all(np.abs(e[:5] - want) <= 1.5), (e, want)


def test_previous_in_run_breaks_at_a_camera_change():
    values = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    log = make_log([frame_with_line(None, 8, 8)] * 6, np.zeros(6),
                   camera=["left", "left", "left", "left", "right", "right"])
    prev = previous_in_run(values, log)
    np.testing.assert_array_equal(prev, [np.nan, 1.0, 2.0, np.nan, np.nan, 5.0])
    assert np.isnan(previous_in_run(np.array([3.0]), make_log([frame_with_line(None, 8, 8)], [0.0]))).all()


def test_fit_line_recovers_slope_and_skips_nan():
    x = np.arange(-50, 50, 3, dtype=float)
    y = -0.0042 * x + 0.013
    x[4], y[9] = np.nan, np.inf  # these pairs are left out
    y[10] = np.nan
    a, b = fit_line(x, y)
    assert a == pytest.approx(-0.0042, rel=1e-9) and b == pytest.approx(0.013, rel=1e-9)
    assert isinstance(a, float) and isinstance(b, float)


def synthetic_log(term: str) -> tuple[DriveLog, np.ndarray]:
    """Frames of a line moving across the view, one lost frame; labels from the detector's e."""
    centres = [150, 180, 230, 300, 320, 350, 420, 470, 390, 260, None, 200, 240]
    imgs = [frame_with_line(c) for c in centres]
    e = np.array([detect_line(im).error_px if c is not None else np.nan
                  for im, c in zip(imgs, centres)])
    e_prev = np.concatenate([[np.nan], e[:-1]])
    p = K_RAD * e
    pd = (config.KP * e + config.KD * (e - e_prev)) * math.pi / 180
    labels = {"p": p, "pd": pd, "p_lag1": np.concatenate([[0.0], p[:-1]])}[term]
    return make_log(imgs, np.nan_to_num(labels, nan=0.0)), e


def test_detector_vs_labels_p_controller():
    log, e = synthetic_log("p")
    r = detector_vs_labels(log, progress=False)
    np.testing.assert_array_equal(r["e"], e)
    assert r["detection_rate"] == pytest.approx(12 / 13)
    assert r["kp_rad_per_px"] == pytest.approx(K_RAD)
    assert r["a"] == pytest.approx(K_RAD, rel=1e-4) and r["a_over_kp"] == pytest.approx(1, rel=1e-4)
    assert abs(r["b"]) < 1e-6
    assert r["p_lag0"]["n"] == 12 and r["p_lag0"]["mse"] < 1e-12
    assert r["p_lag0"]["corr"] == pytest.approx(1.0, abs=1e-6)
    assert r["fit"]["mse"] < 1e-12
    # the PD term adds Kd (e - e_prev): worse than P here; it needs a predecessor (n smaller)
    assert r["pd_lag0"]["mse"] > 1e-4 and r["pd_lag0"]["n"] == 10
    assert r["p_lag1"]["n"] == 11 and r["p_lag1"]["mse"] > 1e-4  # no P term before a lost frame
    # the detector's error is the line's offset from the centre column
    assert np.nanmax(np.abs(e - (320 - np.array([150, 180, 230, 300, 320, 350, 420, 470, 390, 260,
                                                 np.nan, 200, 240])))) <= 1.5


def test_detector_vs_labels_with_labels_from_the_known_columns():
    # labels exactly Kp (320 - c) pi/180 from the drawn columns, not from the detector
    centres = np.array([120, 170, 240, 300, 330, 380, 450, 510])
    log = make_log([frame_with_line(int(c)) for c in centres], K_RAD * (320 - centres))
    r = detector_vs_labels(log, progress=False)
    assert r["detection_rate"] == 1.0
    # the detector is within 1.5 px of the drawn centre, so over +-190 px the slope is within 1 %
    assert r["a"] == pytest.approx(K_RAD, rel=0.01) and r["a_over_kp"] == pytest.approx(1, rel=0.01)
    assert abs(r["b"]) <= 1.5 * K_RAD
    assert r["p_lag0"]["mse"] <= (1.5 * K_RAD) ** 2 and r["p_lag0"]["corr"] > 0.9999


def test_detector_vs_labels_pd_and_lag():
    r = detector_vs_labels(synthetic_log("pd")[0], progress=False)
    assert r["pd_lag0"]["mse"] < 1e-12 and r["pd_lag0"]["n"] == 10
    assert r["p_lag0"]["mse"] > 1e-4
    r = detector_vs_labels(synthetic_log("p_lag1")[0], progress=False)
    assert r["p_lag1"]["mse"] < 1e-12 and r["p_lag1"]["corr"] == pytest.approx(1.0, abs=1e-6)
    assert r["p_lag0"]["mse"] > 1e-4
    rows = summary_rows({"synthetic": r})
    assert len(rows) == 1 and rows[0]["frames"] == "synthetic" and rows[0]["n"] == 13
    assert rows[0]["MSE P lag1"] == r["p_lag1"]["mse"]
    assert rows[0]["detected_%"] == pytest.approx(100 * 12 / 13)
    assert rows[0]["mean_e_px"] == pytest.approx(np.nanmean(r["e"]))


def test_stereo_offset_px():
    # disparity = fx * baseline / depth; the ZED baseline is 0.12 m
    assert stereo_offset_px(1.2, 500.0) == pytest.approx(500 * 0.12 / 1.2)
    assert stereo_offset_px(2.0, 350.0, baseline=0.2) == pytest.approx(35.0)
    assert stereo_offset_px(0.5, 500.0) == pytest.approx(4 * stereo_offset_px(2.0, 500.0))
