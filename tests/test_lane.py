"""The authors' red-line detector on synthetic frames, its input checks and the overlay."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from helpers import TAPE, grey_frame, stripe
from lib import config
from lib.control.lane import detect_line, draw_overlay, real_to_frame
from lib.errors import DataError

def test_tape_colour_is_in_the_hsv_range():
    hsv = cv2.cvtColor(np.array([[TAPE]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0]
    assert all(lo <= v <= hi for lo, v, hi in zip(config.HSV_LOWER, hsv, config.HSV_UPPER))


@pytest.mark.parametrize("centre", [100, 320, 451, 600])
def test_known_line_position(centre):
    det = detect_line(stripe(grey_frame(), centre - 12, centre + 12, 0, config.FRAME_H))
    assert det.found
    assert abs(det.cx - centre) <= 1.5
    assert abs(det.error_px - (320 - centre)) <= 1.5
    assert det.error_px == 320 - det.cx
    # only the ROI counts: the centroid row is the middle of rows 200:360, in frame coordinates
    assert abs(det.cy - sum(config.ROI_ROWS) / 2) <= 1.5
    assert det.mask.shape == (config.ROI_ROWS[1] - config.ROI_ROWS[0], config.FRAME_W)
    assert det.contour[:, 0, 1].min() >= config.ROI_ROWS[0]


def test_line_left_of_centre_gives_positive_error():
    assert detect_line(stripe(grey_frame(), 150, 180, 200, 360)).error_px > 0
    assert detect_line(stripe(grey_frame(), 460, 490, 200, 360)).error_px < 0


def test_cy_is_in_full_frame_rows():
    det = detect_line(stripe(grey_frame(), 300, 340, 260, 300))
    assert det.found and abs(det.cy - 280) <= 1.5


def test_no_line_is_lost():
    det = detect_line(grey_frame())
    assert not det.found and det.error_px == 0.0 and det.contour is None and det.area == 0.0
    assert not det.mask.any()


def test_line_above_the_roi_is_lost():
    assert not detect_line(stripe(grey_frame(), 300, 340, 0, config.ROI_ROWS[0] - 8)).found


def test_pure_red_is_outside_the_authors_hue_range():
    # (30, 30, 200) has hue 0; the authors' range 154-180 only sees red leaning to magenta
    assert not detect_line(stripe(grey_frame(), 300, 340, 200, 360, (30, 30, 200))).found


def test_larger_blob_wins():
    img = stripe(grey_frame(), 80, 100, 250, 300)          # small
    img = stripe(img, 480, 540, 210, 350)                  # large
    det = detect_line(img)
    assert det.found and abs(det.cx - 510) <= 1.5 and det.area > 60 * 130


def test_other_sizes_are_resized_first():
    small = stripe(grey_frame(180, 320), 40, 50, 0, 180)   # half-size frame, line at x = 45
    det = detect_line(small)
    assert det.found and abs(det.cx - 90) <= 2


@pytest.mark.parametrize("bad", [
    np.zeros((360, 640), np.uint8),                  # grey
    np.zeros((360, 640, 1), np.uint8),               # one channel
    np.zeros((360, 640, 4), np.uint8),               # BGRA
    np.zeros((360, 640, 3), np.float32),             # not uint8
    np.zeros((0, 640, 3), np.uint8),                 # empty
    [[[0, 0, 0]]],                                   # not an array
])
def test_non_bgr_input_raises(bad):
    with pytest.raises(DataError, match="image"):
        detect_line(bad)


def test_real_to_frame_places_the_crop():
    img = stripe(grey_frame(config.REAL_SIZE, config.REAL_SIZE), 100, 124, 0, config.REAL_SIZE)
    frame = real_to_frame(img)
    top = config.REAL_CROP_ROWS[0]
    assert frame.shape == (config.FRAME_H, config.FRAME_W, 3) and frame.dtype == np.uint8
    assert not frame[:top].any() and frame[top:].any()
    det = detect_line(frame)
    assert det.found and abs(det.cx - 320) <= 2
    with pytest.raises(DataError, match="224"):
        real_to_frame(grey_frame())


def test_overlay_is_a_new_image():
    img = stripe(grey_frame(), 150, 180, 200, 360)
    before = img.copy()
    det = detect_line(img)
    out = draw_overlay(img, det)
    assert np.array_equal(img, before) and out is not img and out.shape == img.shape
    px = out.reshape(-1, 3)
    assert ((px == (0, 255, 0)).all(1)).any()                      # contour
    assert ((px == (0, 0, 255)).all(1)).any()                      # centroid
    assert (out[:, 320] == 255).all(1).sum() > config.FRAME_H // 2  # centre line
    lost = draw_overlay(grey_frame(), detect_line(grey_frame()))
    assert (lost[:, 320] == 255).all(1).sum() > config.FRAME_H // 2
