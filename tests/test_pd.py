"""The PD controller: formula, step response, saturation, lost-line hold, and the real labels."""
from __future__ import annotations

import csv
import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from lib import config
from lib.control.lane import detect_line, real_to_frame
from lib.control.pd import PDController, pd_step
from lib.errors import ConfigError, DataError
from helpers import grey_frame, stripe


def line_at(cx: int) -> np.ndarray:
    """A 640x360 frame with a 24 px red stripe centred near column cx."""
    return stripe(grey_frame(), cx - 12, cx + 12, 0, config.FRAME_H)


def test_pd_step_formula():
    assert pd_step(10, 0) == pytest.approx(math.radians(0.1 * 10 + 0.2 * 10))
    assert pd_step(10, 10) == pytest.approx(math.radians(1.0))
    assert pd_step(-20, -10, kp=0.5, kd=1.0, limit=None) == pytest.approx(math.radians(-10 - 10))
    # the paper's literal /Ts: derivative gain 25x larger
    assert 1 / config.PAPER_TS == pytest.approx(25)
    assert pd_step(10, 9, literal_ts=True, limit=None) == pytest.approx(math.radians(1 + 0.2 * 25))
    u = pd_step(np.array([0.0, 10.0]), np.array([0.0, 0.0]))
    assert u.shape == (2,) and u[1] == pytest.approx(math.radians(3))


def test_saturation():
    assert pd_step(300, 0) == config.STEER_LIMIT
    assert pd_step(-300, 0) == -config.STEER_LIMIT
    assert pd_step(300, 0, limit=None) == pytest.approx(math.radians(90))


def test_step_response_and_sign():
    pd = PDController()
    assert pd.cameras == ("left",)
    frame = line_at(300)                       # line left of centre: e > 0, steer left
    u1 = pd.step(frame)
    e = pd.last_detection.error_px
    assert e > 0
    # e_prev starts at 0, as in the authors' code: the first step adds Kd*e
    assert u1 == pytest.approx(math.radians((config.KP + config.KD) * e))
    u2 = pd.step(frame)
    assert u2 == pytest.approx(math.radians(config.KP * e)) and 0 < u2 < u1
    assert pd.step(line_at(340)) < 0


def test_lost_line_holds_command_and_e_prev():
    pd = PDController()
    pd.step(line_at(250))
    e0 = pd.last_detection.error_px
    u = pd.step(line_at(260))
    e1 = pd.last_detection.error_px
    assert pd.step(grey_frame()) == u and not pd.last_detection.found and pd.e_prev == e1
    u_next = pd.step(line_at(250))
    assert u_next == pytest.approx(pd_step(e0, e1))
    pd.reset()
    assert pd.command == 0.0 and pd.e_prev == 0.0 and pd.last_detection is None
    assert pd.step(grey_frame()) == 0.0


def test_call_uses_the_chosen_lens():
    obs = SimpleNamespace(t=0.0, left=line_at(200), right=line_at(440), state=None)
    assert PDController()(obs) > 0
    right = PDController(lens="right")
    assert right.cameras == ("right",) and right(obs) < 0
    with pytest.raises(DataError, match="left frame"):
        PDController()(SimpleNamespace(t=0.0, left=None, right=None, state=None))
    with pytest.raises(ConfigError, match="lens"):
        PDController(lens="centre")


def test_literal_ts_controller_has_25x_derivative():
    lit = PDController(literal_ts=True, limit=None)
    lit.step(line_at(318))
    e0 = lit.last_detection.error_px
    u = lit.step(line_at(310))
    e1 = lit.last_detection.error_px
    d = (e1 - e0) / config.PAPER_TS
    assert u == pytest.approx(math.radians(config.KP * e1 + config.KD * d))


def real_left_frames(root, n: int = 200):
    """The first n left frames of the PD training folder, in time order: (frames, labels)."""
    folder = root / config.REAL_TRAIN_DIRS[0]
    with open(next(folder.glob("*.csv"))) as fh:
        rows = sorted(r for r in csv.reader(fh) if r and r[0].endswith("_left.jpg"))[:n]
    return [cv2.imread(str(folder / r[0])) for r in rows], np.array([float(r[1]) for r in rows])


def test_real_pd_labels_follow_the_detector(real_root):
    # measured on the first 200 left frames: detection 100 %, slope 0.00157 rad/px
    # (0.90 x Kp*pi/180), intercept +0.014 rad, r = 0.83; on all 786 left frames 0.00173, r = 0.91
    frames, labels = real_left_frames(real_root)
    dets = [detect_line(real_to_frame(f)) for f in frames]
    found = np.array([d.found for d in dets])
    assert found.mean() >= 0.95
    e = np.array([d.error_px for d in dets])[found]
    y = labels[found]
    slope, intercept = np.polyfit(e, y, 1)
    kp_rad = math.radians(config.KP)
    assert 0.75 * kp_rad < slope < 1.25 * kp_rad
    assert abs(intercept) < 0.05
    assert np.corrcoef(e, y)[0, 1] > 0.75
    # the sign convention: frames whose line is clearly left of centre carry left (+) labels
    assert np.mean(y[e > 100] > 0) > 0.95 and np.mean(y[e < -10] < 0) > 0.9


def test_real_right_lens_sees_the_line_further_left(real_root):
    # measured: median e of the right lens minus the left one: 87.5 px on these 400 files, 84 px
    # on the whole folder (89 px paired by time); the right lens finds the line in 90 % of frames
    folder = real_root / config.REAL_TRAIN_DIRS[0]
    with open(next(folder.glob("*.csv"))) as fh:
        rows = sorted(r[0] for r in csv.reader(fh) if r)[:400]
    err = {"left": [], "right": []}
    for name in rows:
        det = detect_line(real_to_frame(cv2.imread(str(folder / name))))
        if det.found:
            err[name[:-4].rsplit("_", 1)[1]].append(det.error_px)
    assert np.median(err["right"]) - np.median(err["left"]) > 40
