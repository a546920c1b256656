"""The authors' red-line detector (``line_follower.py``) and the Fig. 2 overlay.

Pipeline, values from :mod:`lib.config`: resize to 640x360; keep the region of interest rows
200:360 (all columns); BGR->HSV; ``inRange`` (154, 60, 0)-(180, 255, 255); the mask is applied
to the colour image (``bitwise_and``), closed with a 6x6 kernel, blurred 5x5, turned grey and
thresholded at 10; the largest external contour gives the centroid (``int`` of the moments, as
the authors' code truncates it) and the error e = 320 - cx, in pixels (e > 0: the line is left
of the image centre). Where the authors' code would divide by a zero moment, this one reports
the line as lost.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lib import config
from lib.errors import DataError

_CENTRE_X = config.FRAME_W // 2


@dataclass
class LineDetection:
    """The result of :func:`detect_line`; coordinates are of the 640x360 frame."""

    found: bool
    """True when a red contour with a non-zero area moment was found."""
    error_px: float
    """e = 320 - cx, pixels (0.0 when lost); e > 0: the line is left of centre."""
    cx: int
    """Centroid column, pixels (-1 when lost)."""
    cy: int
    """Centroid row of the full frame (the ROI row plus ROI_ROWS[0]), pixels (-1 when lost)."""
    contour: np.ndarray | None
    """(P, 1, 2) int32 points (x, y) of the largest contour, full-frame coordinates."""
    mask: np.ndarray
    """(160, 640) uint8 binary image of the ROI (0 or 255): the thresholded detection."""
    area: float
    """Zeroth moment (area) of the largest contour, pixels^2 (0.0 when lost)."""


def check_bgr(img, what: str = "image") -> np.ndarray:
    """``img`` as a (H, W, 3) uint8 array, else DataError naming ``what`` and the problem."""
    if not isinstance(img, np.ndarray):
        raise DataError(f"{what}: expected a numpy array, got {type(img).__name__}")
    if img.dtype != np.uint8:
        raise DataError(f"{what}: expected uint8 BGR pixels, got dtype {img.dtype}")
    if img.ndim != 3 or img.shape[2] != 3:
        raise DataError(f"{what}: expected a (H, W, 3) BGR image, got shape {img.shape}")
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise DataError(f"{what}: empty image of shape {img.shape}")
    return img


def to_frame(img: np.ndarray) -> np.ndarray:
    """``img`` resized to the (360, 640, 3) uint8 ZED frame, as the authors' ``cv2.resize``."""
    img = check_bgr(img)
    if img.shape[:2] != (config.FRAME_H, config.FRAME_W):
        img = cv2.resize(img, (config.FRAME_W, config.FRAME_H))
    return img


def real_to_frame(img224: np.ndarray) -> np.ndarray:
    """A real (224, 224, 3) frame back in place in a (360, 640, 3) frame.

    The real data kept rows 180:360 of the 640x360 frame, squashed to 224x224; this resizes it to
    640x180 and puts it at rows 180:360, rows 0:180 black. Only rows 200:360 (the detector's ROI)
    matter, and they come back at the authors' geometry (up to the JPEG and resampling blur).
    """
    img224 = check_bgr(img224, "real frame")
    if img224.shape[:2] != (config.REAL_SIZE, config.REAL_SIZE):
        raise DataError(f"real frame: expected {config.REAL_SIZE}x{config.REAL_SIZE}, "
                        f"got shape {img224.shape}")
    top, bottom = config.REAL_CROP_ROWS
    frame = np.zeros((config.FRAME_H, config.FRAME_W, 3), np.uint8)
    frame[top:bottom] = cv2.resize(img224, (config.FRAME_W, bottom - top),
                                   interpolation=cv2.INTER_LINEAR)
    return frame


def line_mask(roi: np.ndarray) -> np.ndarray:
    """(h, w) uint8 0/255 mask of the red tape in a BGR ROI, the authors' filter chain."""
    hsv = cv2.cvtColor(roi, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, np.array(config.HSV_LOWER), np.array(config.HSV_UPPER))
    masked = cv2.bitwise_and(roi, roi, mask=mask)
    kernel = np.ones((config.MORPH_KERNEL, config.MORPH_KERNEL), np.uint8)
    closing = cv2.morphologyEx(masked, cv2.MORPH_CLOSE, kernel)
    blurred = cv2.GaussianBlur(closing, (config.BLUR_KERNEL, config.BLUR_KERNEL), 0)
    gray = cv2.cvtColor(blurred, cv2.COLOR_BGR2GRAY)
    return cv2.threshold(gray, config.BINARY_THRESHOLD, 255, cv2.THRESH_BINARY)[1]


def detect_line(frame_bgr: np.ndarray) -> LineDetection:
    """Find the red line in a BGR frame of any size (resized to 640x360) -> LineDetection."""
    frame = to_frame(frame_bgr)
    top, bottom = config.ROI_ROWS
    mask = line_mask(np.ascontiguousarray(frame[top:bottom]))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if contours:
        largest = max(contours, key=cv2.contourArea)
        m = cv2.moments(largest)
        if m["m00"] > 0:
            cx, cy = int(m["m10"] / m["m00"]), int(m["m01"] / m["m00"])
            return LineDetection(True, float(_CENTRE_X - cx), cx, cy + top,
                                 largest + np.array([0, top], np.int32), mask, float(m["m00"]))
    return LineDetection(False, 0.0, -1, -1, None, mask, 0.0)


def draw_overlay(frame: np.ndarray, det: LineDetection) -> np.ndarray:
    """A copy of ``frame`` (resized to 640x360) with the Fig. 2 drawing of ``det``.

    White vertical line at the frame centre; when found, the contour in green, the centroid as a
    red circle, a purple line from the frame centre (320, 180) to the centroid (the authors' code
    drew it blue), and the error as text.
    """
    out = to_frame(frame).copy()
    h = config.FRAME_H
    cv2.line(out, (_CENTRE_X, 0), (_CENTRE_X, h - 1), (255, 255, 255), 1)
    if det.found:
        cv2.drawContours(out, [det.contour], -1, (0, 255, 0), 2)
        cv2.line(out, (_CENTRE_X, h // 2), (det.cx, det.cy), (200, 0, 160), 2)
        cv2.circle(out, (det.cx, det.cy), 5, (0, 0, 255), -1)
        text = f"e = {det.error_px:+.0f} px"
    else:
        text = "line lost"
    cv2.putText(out, text, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2,
                cv2.LINE_AA)
    return out
