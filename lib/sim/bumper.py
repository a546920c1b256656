"""The car's black bumper tube at the bottom of the left lens's view (traced from the real left
frames; the real right frames do not show it): its shape, mask and unlit colour."""
from __future__ import annotations

import cv2
import numpy as np

from lib import config

W, H = config.FRAME_W, config.FRAME_H
BUMPER_BGR = (30, 30, 33)
"""Colour of the bumper tube."""
BUMPER_TOP = {"left": [
    [(346, 361), (352, 356), (362, 354), (380, 353), (410, 351), (440, 349), (462, 347),
     (476, 345), (486, 345), (496, 349), (510, 350), (540, 351), (552, 353), (558, 361)],
    [(566, 361), (576, 357), (590, 354), (610, 352), (640, 350)]], "right": []}
"""Top edge of the bumper tube(s) per lens, (col, row) px of the 640x360 frame (traced from the
median of the real left frames)."""
BUMPER_THICK = 10
"""Thickness of the bumper tube, px."""


def bumper_patch(lens: str):
    """(rows, cols, weight (h, w) float32) of the bumper region of ``lens``, or None."""
    tubes = BUMPER_TOP[lens]
    if not tubes:
        return None
    mask = np.zeros((H + 8, W), np.uint8)
    for top in tubes:
        top = np.asarray(top, np.int32)
        cv2.fillPoly(mask, [np.vstack([top, (top + [0, BUMPER_THICK])[::-1]])], 255, cv2.LINE_AA)
    mask = mask[:H]
    ys, xs = np.nonzero(mask)
    r, c = slice(int(ys.min()), H), slice(int(xs.min()), W)
    return r, c, mask[r, c].astype(np.float32) / 255.0


def bumper_colour(patch, lens: str) -> np.ndarray | None:
    """The bumper's unlit colour image over its patch: dark tube, a dull highlight on top."""
    if patch is None:
        return None
    r, c, m = patch
    colour = np.empty(m.shape + (3,), np.uint8)
    colour[:] = BUMPER_BGR
    for top in BUMPER_TOP[lens]:
        pts = np.asarray(top, np.int32) - [c.start, r.start - 2]
        cv2.polylines(colour, [pts], False, tuple(v + 30 for v in BUMPER_BGR), 2, cv2.LINE_AA)
    return colour
