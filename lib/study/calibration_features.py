"""Measurable features of the real 224x224 frames, for the camera calibration (issue 12).

The real frames are rows 180:360 of the 640x360 ZED frame squashed to 224x224
(``config.REAL_CROP_ROWS``, ``config.REAL_SIZE``), so every feature is measured in crop pixels and
reported in 640x360 coordinates through the crop mapping (pixel centres at integers)::

    u = (i + 0.5) * 640 / 224 - 0.5        v = 180 + (j + 0.5) * 180 / 224 - 0.5

One crop pixel is 2.86 px wide and 0.80 px high in the 640 frame. Simulated frames go through the
same crop (:func:`to_crop`, ``cv2.INTER_AREA`` plus a JPEG round trip at quality 85, the real
files' quality read from their quantisation tables), so real and simulated frames meet the same
code.

Per frame (:func:`frame_features`):

- the red tape: a loose red window (hue 140-180 or 0-12, S >= 30, V >= 40, R - max(G, B) >= 18;
  looser than the authors' HSV window, which cuts the real tape in half), a 3x3 close and the
  largest 8-connected component reaching the lower 40 % of the crop (:func:`tape_component`);
  for the tape's colour by distance also that component grown through the faintly red pixels
  connected to it, which the loose window censors far away (:func:`connected_tape`);
- per crop row, the tape's FWHM centre and width from the Lab a* profile, with sub-pixel
  half-maximum crossings (:func:`row_features`);
- a robust straight-line fit of centre(v) and a quadratic term, which select straight frames
  (:func:`is_straight`);
- the black border lines left and right of the tape (dark runs per row, robust line fits).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError

S = config.REAL_SIZE
"""Side of the real crop, px."""
CROP_TOP, CROP_BOTTOM = config.REAL_CROP_ROWS
SX = config.FRAME_W / S
"""640-frame columns per crop column (2.857)."""
SY = (CROP_BOTTOM - CROP_TOP) / S
"""640-frame rows per crop row (0.804)."""
JPEG_QUALITY = 85
"""Quality of the real JPEGs (their luminance quantisation table), used for simulated crops."""
STRAIGHT = {"max_rms": 1.5, "max_quad": 1.5e-3, "min_rows": 35}
"""A straight frame: centre line fit rms < 1.5 px, |quadratic term| < 1.5e-3 px/px², >= 35 rows."""
MIN_WIDTH_PX = 11.0
"""Rows whose FWHM is below this (640 px, ~4 crop px) are blur-dominated: not used for widths."""


def col640(i) -> np.ndarray:
    """Crop column(s) (float) -> 640x360 column(s)."""
    return (np.asarray(i, float) + 0.5) * SX - 0.5


def row640(j) -> np.ndarray:
    """Crop row(s) (float) -> 640x360 row(s)."""
    return CROP_TOP + (np.asarray(j, float) + 0.5) * SY - 0.5


def crop_row(v) -> np.ndarray:
    """640x360 row(s) -> crop row(s) (the inverse of :func:`row640`)."""
    return (np.asarray(v, float) - CROP_TOP + 0.5) / SY - 0.5


def to_crop(frame: np.ndarray, jpeg_quality: int | None = JPEG_QUALITY) -> np.ndarray:
    """A (360, 640, 3) frame as the real data stores it: rows 180:360 -> 224x224 (INTER_AREA),
    then a JPEG round trip (None: none). A (224, 224, 3) frame is returned as it is."""
    if frame.shape[:2] == (S, S):
        return frame
    img = cv2.resize(frame[CROP_TOP:CROP_BOTTOM], (S, S), interpolation=cv2.INTER_AREA)
    if jpeg_quality is None:
        return img
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def loose_red(hsv: np.ndarray, bgr: np.ndarray) -> np.ndarray:
    """The loose red window (see the module docstring) -> mask uint8 0/1."""
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    b, g, r = (bgr[..., k].astype(np.int16) for k in range(3))
    hue_ok = (h >= 140) | (h <= 12)
    return (hue_ok & (s >= 30) & (v >= 40) & ((r - np.maximum(g, b)) >= 18)).astype(np.uint8)


def tape_component(img: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """The red centre tape of a 224x224 BGR crop -> (mask uint8 0/1 or None, HSV image).

    Loose red mask, 3x3 close, then the largest 8-connected component of >= 40 px that reaches
    the lower 40 % of the crop (the line runs to the bottom rows whenever it is in view)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    m = cv2.morphologyEx(loose_red(hsv, img), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    best, area = 0, 0
    for k in range(1, n):
        _, y, _, h, a = st[k]
        if a >= 40 and y + h >= int(0.6 * S) and a > area:
            best, area = k, a
    return ((lab == best).astype(np.uint8) if best else None), hsv


def _crossing(prof: np.ndarray, k: int, step: int, half: float) -> float:
    """Sub-pixel position where ``prof`` falls below ``half`` between k and k + step."""
    return k + step * (prof[k] - half) / max(prof[k] - prof[k + step], 1e-6)


def row_features(img: np.ndarray, comp: np.ndarray, min_px: int = 2) -> np.ndarray:
    """Per crop row of the tape component: (v, u_centre, width) in 640 px, (n, 3).

    FWHM of the Lab a* profile: the baseline is the median a* a few pixels outside the component
    on both sides, the half-maximum crossings are interpolated linearly. Rows where the tape is
    thinner than ``min_px``, touches the image edge or is faint (peak - base < 6) are skipped."""
    a = cv2.cvtColor(img, cv2.COLOR_BGR2LAB)[..., 1].astype(np.float32)
    rows = []
    for j in np.nonzero(comp.sum(axis=1) >= min_px)[0]:
        cols = np.nonzero(comp[j])[0]
        lo, hi = cols.min(), cols.max()
        if lo <= 1 or hi >= S - 2:
            continue
        prof = a[j]
        base_l = np.median(prof[max(0, lo - 12):max(1, lo - 3)]) if lo > 4 else prof[0]
        base_r = np.median(prof[min(S - 1, hi + 4):min(S, hi + 13)]) if hi < S - 5 else prof[-1]
        base = 0.5 * (base_l + base_r)
        pk = prof[lo:hi + 1].max()
        if pk - base < 6:
            continue
        half = base + 0.5 * (pk - base)
        left = right = lo + int(np.argmax(prof[lo:hi + 1]))
        while left > 0 and prof[left - 1] >= half:
            left -= 1
        while right < S - 1 and prof[right + 1] >= half:
            right += 1
        if left == 0 or right == S - 1:
            continue
        xl, xr = _crossing(prof, left, -1, half), _crossing(prof, right, 1, half)
        rows.append((float(row640(j)), 0.5 * float(col640(xl) + col640(xr)), (xr - xl) * SX))
    return np.array(rows, float).reshape(-1, 3)


def line_fit(v: np.ndarray, u: np.ndarray, iters: int = 3, k: float = 2.5):
    """Robust (iterated sigma-clip) straight fit u = a + b v -> (a, b, rms, inliers) or None."""
    ok = np.ones(len(v), bool)
    for _ in range(iters):
        if ok.sum() < 6:
            return None
        c, *_ = np.linalg.lstsq(np.c_[np.ones(ok.sum()), v[ok]], u[ok], rcond=None)
        r = u - (c[0] + c[1] * v)
        s = max(1.4826 * float(np.median(np.abs(r[ok]))), 0.5)
        ok = np.abs(r) < k * s
    if ok.sum() < 2:
        return None
    return float(c[0]), float(c[1]), float(np.sqrt(np.mean(r[ok] ** 2))), ok


def dark_lines(img: np.ndarray, comp: np.ndarray | None) -> np.ndarray:
    """Black border-tape pixels: V < 0.55 x the row's median, S < 80, in floor-like rows (median
    V > 110), away from the red tape -> mask uint8 0/1 (the bumper is not removed)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    v = hsv[..., 2].astype(np.float32)
    med = np.median(v, axis=1, keepdims=True)
    m = (v < 0.55 * med) & (hsv[..., 1] < 80) & (med > 110)
    if comp is not None:
        m &= cv2.dilate(comp, np.ones((5, 5), np.uint8)) == 0
    return m.astype(np.uint8)


def border_points(img: np.ndarray, comp: np.ndarray, rows: np.ndarray) -> dict:
    """The nearest dark run left and right of the tape per crop row 40..203 -> {side: (v, u)}."""
    dark = dark_lines(img, comp)
    dark[S - 20:] = 0                      # bumper (left lens) and car body
    tape_col = {int(round(float(crop_row(v)))): (c + 0.5) / SX - 0.5 for v, c, _ in rows}
    out = {"left": ([], []), "right": ([], [])}
    for j in range(40, S - 20):
        if j not in tape_col or not dark[j].any():
            continue
        cols = np.nonzero(dark[j])[0]
        runs = [r for r in np.split(cols, np.nonzero(np.diff(cols) > 1)[0] + 1) if 1 <= len(r) <= 25]
        c = tape_col[j]
        for side, pick in (("left", max), ("right", min)):
            near = [r.mean() for r in runs if (r.mean() < c - 3 if side == "left" else r.mean() > c + 3)]
            if near:
                out[side][0].append(float(row640(j)))
                out[side][1].append(float(col640(pick(near))))
    return {k: (np.array(a), np.array(b)) for k, (a, b) in out.items()}


def frame_features(img: np.ndarray) -> dict | None:
    """The geometry features of one 224x224 crop, or None when no tape is traced (>= 25 rows).

    Keys: ``rows`` (n, 3) v, u centre, width (640 px); ``line`` (a, b, rms) of u = a + b v;
    ``quad`` the quadratic coefficient of u(v - 270); ``borders`` {side: (a, b, rms, n inliers)}."""
    comp, _ = tape_component(img)
    if comp is None:
        return None
    rows = row_features(img, comp)
    if len(rows) < 25:
        return None
    v, u, _ = rows.T
    fit = line_fit(v, u)
    if fit is None:
        return None
    a, b, rms, _ = fit
    quad = float(np.polyfit(v - 270.0, u, 2)[0])
    borders = {}
    for side, (bv, bu) in border_points(img, comp, rows).items():
        if len(bv) >= 10 and np.ptp(bv) > 30:
            g = line_fit(bv, bu)
            if g is not None:
                borders[side] = (g[0], g[1], g[2], int(g[3].sum()))
    return {"rows": rows, "line": (a, b, rms), "quad": quad, "borders": borders}


def is_straight(f: dict | None, max_rms: float = STRAIGHT["max_rms"], max_quad: float = STRAIGHT["max_quad"],
                min_rows: int = STRAIGHT["min_rows"]) -> bool:
    """Whether frame features ``f`` show a straight tape (see :data:`STRAIGHT`)."""
    return (f is not None and f["line"][2] < max_rms and abs(f["quad"]) < max_quad
            and len(f["rows"]) >= min_rows)


def nearest_pairs(stamps_s, cameras, max_dt: float = 0.004) -> list[tuple[int, int]]:
    """(left index, right index) of every left frame, in order, whose nearest right frame is at
    most ``max_dt`` s away."""
    stamps_s, cameras = np.asarray(stamps_s, float), np.asarray(cameras)
    li, ri = np.nonzero(cameras == "left")[0], np.nonzero(cameras == "right")[0]
    if not len(li) or not len(ri):
        return []
    order = ri[np.argsort(stamps_s[ri], kind="stable")]
    tr = stamps_s[order]
    out = []
    for i in li:
        k = int(np.clip(np.searchsorted(tr, stamps_s[i]), 1, len(tr) - 1)) if len(tr) > 1 else 0
        k = k - 1 if k > 0 and abs(tr[k - 1] - stamps_s[i]) < abs(tr[k] - stamps_s[i]) else k
        if abs(tr[k] - stamps_s[i]) <= max_dt:
            out.append((int(i), int(order[k])))
    return out


def stereo_pairs(stamps_s: np.ndarray, cameras: np.ndarray, feats: list, max_dt: float = 0.004) -> list:
    """Left/right frames <= ``max_dt`` s apart whose features are both straight -> [(rows_L, rows_R)]."""
    return [(feats[i]["rows"], feats[j]["rows"]) for i, j in nearest_pairs(stamps_s, cameras, max_dt)
            if is_straight(feats[i]) and is_straight(feats[j])]


def border_vanishing_rows(feats: list, max_rms: float = 2.0, min_inliers: int = 15) -> np.ndarray:
    """Rows (640 px) where the border lines of straight frames meet their tape line, (n,).

    On a flat floor, parallel straight lines meet at the horizon, so each straight frame with a
    clean border line gives one independent horizon estimate, unaffected by the tape's blur."""
    out = []
    for f in feats:
        if not is_straight(f):
            continue
        a, b, _ = f["line"]
        for ba, bb, brms, n in f["borders"].values():
            if brms < max_rms and n >= min_inliers and abs(bb - b) > 0.2:
                out.append((ba - a) / (b - bb))
    return np.array(out, float)


def check_fit_folder(folder: Path) -> None:
    """ConfigError if ``folder`` is the real test folder or the October folder (scoring only)."""
    text = Path(folder).as_posix().rstrip("/")
    for held in (config.REAL_TEST_DIR, config.REAL_CROSSDAY_DIR):
        if text.endswith(held):
            raise ConfigError(f"{folder}: a scoring folder; calibrate on the training folders only "
                              f"({', '.join(config.REAL_TRAIN_DIRS)})")


WEAK_RED = {"min_s": 12, "min_red": 6}
"""The faint red window of :func:`connected_tape`: hue as the loose window's, S >= 12 and
R - max(G, B) >= 6 (the grey floor of the real frames shows S 5-10 and R - max(G, B) <= 2)."""


def connected_tape(img: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """The red tape of a 224x224 BGR crop without the loose window's censoring -> (mask uint8
    0/1 or None, HSV image): the :func:`tape_component` grown through every faintly red pixel
    (:data:`WEAK_RED`) 8-connected to it (a hysteresis threshold, as Canny's). The loose window
    keeps only the tape's redder pixels, which far away are a small part of it; a median of its
    pixels' colour is then biased towards red, more so the wider their spread."""
    comp, hsv = tape_component(img)
    if comp is None:
        return None, hsv
    b, g, r = (img[..., k].astype(np.int16) for k in range(3))
    h, s = hsv[..., 0], hsv[..., 1]
    weak = (((h >= 140) | (h <= 12)) & (s >= WEAK_RED["min_s"])
            & ((r - np.maximum(g, b)) >= WEAK_RED["min_red"])).astype(np.uint8) | comp
    _, lab = cv2.connectedComponents(weak, connectivity=8)
    keep = np.unique(lab[comp > 0])
    return np.isin(lab, keep[keep > 0]).astype(np.uint8), hsv


EXTENTS = {"loose": tape_component, "connected": connected_tape}
"""How a crop's tape pixels are found: the loose window's component, or that component grown
through the faintly red pixels connected to it."""


def band_pixels(crops, bands, extent: str = "loose"):
    """The red tape of each 224x224 crop band by band: for every crop with a tape component
    (:func:`tape_component`; ``extent`` "connected": :func:`connected_tape`), a list of (band,
    mask (rows, 224) bool, HSV rows) per band of ``bands`` ((first, stop) crop rows)."""
    if extent not in EXTENTS:
        raise ConfigError(f"band_pixels: extent must be one of {sorted(EXTENTS)}, not {extent!r}")
    find = EXTENTS[extent]
    for img in crops:
        comp, hsv = find(img)
        if comp is not None:
            yield [(b, comp[b[0]:b[1]] > 0, hsv[b[0]:b[1]]) for b in bands]
