"""The stereo pair's floor geometry measured directly: where the right lens sees each floor point
the left lens sees, on real and simulated frames (a side study of issue 12's camera calibration).

The camera fit (:mod:`lib.study.calibration`) reads the tape's centre and width per row and the
black border lines; its two estimates of the left horizon disagree (152 and 178 px) and its tape
width conflicts with the ZED baseline. This study asks the floor itself. Per stereo pair (the two
lenses at most :data:`MAX_PAIR_DT_S` apart) floor corners of the left crop are tracked into the
right crop by pyramidal Lucas-Kanade optical flow, kept where the flow back lands within
:data:`FB_MAX_PX` (:func:`floor_matches`), and mapped to 640x360 pixels through the real crop
(rows 180:360 squashed to 224x224). Over all pairs of a run :func:`fit_stereo` fits, robustly
(iterated 3-sigma trimming):

- the disparity ``uL − uR = a + b·vL + c·uL``. For a flat floor and a rectified pair it is
  ``(B/h)·cos(pitch)·(v − v_horizon)``: ``b`` is the baseline over the camera's height, whatever
  the focal length, and the row where it vanishes is the horizon — unless the right lens is
  also turned (yawed) against the left, which adds a constant (``a``) and moves that row. ``c``
  is the floor's slant across the image: a rectified pair rolled by ``atan(c / b)`` about its
  optical axis (its disparities stay horizontal, so the vertical offset does not change with the
  row; an image turned after rendering would tilt them instead);
- the vertical offset ``vR − vL = e + f·vL + g·uL``: zero for a rectified pair; a constant for a
  right lens pitched against the left (the renderer's right principal point row, 20.7 px lower);
  ``g``, its change across the image, is a roll of the right lens against the left.

Both fits' coefficients are stored in that order: constant, per row, per column.

A second measurement, :func:`tape_disparity`, reads the tape's own centre per row in both lenses
(the camera fit's row features) and fits ``uL − uR = a + b·vL``: the tape is the floor itself,
where the corners also hold the glossy floor's mirror images of the room (points below the
floor, with less disparity than the floor at the same row). :func:`log_data` gathers both from
one pass over a run's pairs, :func:`fit_data` fits them.

:func:`implied_geometry` turns a fit into what a level left lens (the border lines' horizon,
which the renderer keeps) would need: the height ``B·cos(pitch)/b`` and the right lens's
horizontal principal-point shift (its yaw against the left) that give the measured disparity.
On recorded sets the fit recovers the renderer's own geometry (tests/test_stereo_geometry.py).

:func:`right_lens_shift` is a probe: inside it, every :class:`lib.sim.camera.StereoCamera` of this
process renders its right lens with the principal point moved ``px`` columns (a yaw of the right
lens against the left); nothing in the simulator changes. :mod:`lib.study.stereo_study` runs the
study: the fits, the probes that record training sets with the measured geometry and score the
sim-to-real CNN-LSTM on them, the command line and the recorded file.
"""
from __future__ import annotations

import contextlib
import math
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError, DataError
from lib.study.calibration_features import check_fit_folder, col640, nearest_pairs, row640

MAX_PAIR_DT_S = 0.004
"""Left and right frames at most this far apart (s) form a pair (the camera fit's rule)."""
MATCH_ROWS = (40, 220)
"""Crop rows whose corners are tracked (below the real frames' horizon, above the bottom edge)."""
MAX_CORNERS = 200
"""Corners per left crop (``cv2.goodFeaturesToTrack``)."""
FB_MAX_PX = 0.5
"""A match is kept when tracking it back from the right crop lands within this many crop px."""
TRIM_SIGMA = 3.0
"""Robust fits keep points within this many robust sigmas (1.4826 MAD) of the fit, 4 rounds."""
MIN_MATCHES = 10
"""Fewest kept matches for a pair to count."""


def pair_indices(log, max_dt_s: float = MAX_PAIR_DT_S) -> list[tuple[int, int]]:
    """(left index, right index) of every left frame of a DriveLog whose nearest right frame is at
    most ``max_dt_s`` away (:func:`lib.study.calibration_features.nearest_pairs`)."""
    return nearest_pairs(np.asarray(log.stamps_ns, np.int64) / 1e9, log.camera, max_dt_s)


def floor_matches(left: np.ndarray, right: np.ndarray, rows: tuple = MATCH_ROWS,
                  cols: tuple = (4, config.REAL_SIZE - 4)) -> np.ndarray | None:
    """Floor corners of a (224, 224, 3) BGR left crop and where they are in the right crop ->
    (K, 4) float ``uL, vL, uR, vR`` in 640x360 pixels, or None when fewer than
    :data:`MIN_MATCHES` survive the forward-backward check. Corners are searched in crop
    ``rows`` and ``cols`` (start, stop); any two crops can be matched (e.g. one lens's
    consecutive frames, :mod:`lib.study.camera_motion`)."""
    for name, img in (("left", left), ("right", right)):
        if img.ndim != 3 or img.shape[:2] != (config.REAL_SIZE, config.REAL_SIZE):
            raise ConfigError(f"floor_matches: the {name} crop has shape {img.shape}, expected "
                              f"({config.REAL_SIZE}, {config.REAL_SIZE}, 3)")
    gl, gr = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY), cv2.cvtColor(right, cv2.COLOR_BGR2GRAY)
    mask = np.zeros_like(gl)
    mask[rows[0]:rows[1], cols[0]:cols[1]] = 255
    p = cv2.goodFeaturesToTrack(gl, MAX_CORNERS, 0.01, 5, mask=mask)
    if p is None or len(p) < MIN_MATCHES:
        return None
    lk = {"winSize": (15, 15), "maxLevel": 3}
    q, st, _ = cv2.calcOpticalFlowPyrLK(gl, gr, p, None, **lk)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(gr, gl, q, None, **lk)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - p, axis=2)[:, 0] < FB_MAX_PX)
    if ok.sum() < MIN_MATCHES:
        return None
    p, q = p[ok, 0], q[ok, 0]
    return np.c_[col640(p[:, 0]), row640(p[:, 1]), col640(q[:, 0]), row640(q[:, 1])]


def _robust_lstsq(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least squares y ≈ A c with iterated :data:`TRIM_SIGMA` trimming (4 rounds) -> (c, robust
    sigma, kept share)."""
    keep = np.ones(len(y), bool)
    sigma = 0.0
    for _ in range(4):
        c, *_ = np.linalg.lstsq(A[keep], y[keep], rcond=None)
        r = y - A @ c
        sigma = float(1.4826 * np.median(np.abs(r[keep])))
        keep = np.abs(r) < TRIM_SIGMA * max(sigma, 0.3)
    return c, sigma, float(keep.mean())


def _robust_plane(u, v, y) -> tuple[np.ndarray, float, float]:
    """y ≈ c0 + c1·v + c2·u by :func:`_robust_lstsq`."""
    return _robust_lstsq(np.c_[np.ones_like(v), v, u], y)


def _derived(du, dv, cx: float = 320.0, row: float = 270.0) -> dict:
    """The fit's readable quantities (see the module docstring); the vertical offset at column
    ``cx`` and row ``row`` (the detector's rows)."""
    b = float(du[1])
    return {"disparity_per_row": b,
            "disparity_zero_row": float(-(du[0] + du[2] * cx) / b) if b else float("nan"),
            "disparity_at_row_300_px": float(du[0] + du[1] * 300.0 + du[2] * cx),
            "roll_deg": float(math.degrees(math.atan2(du[2], b))),
            "vertical_offset_px": float(dv[0] + dv[1] * row + dv[2] * cx),
            "vertical_offset_per_col": float(dv[2])}


PROFILE_ROWS = tuple(range(190, 361, 10))
"""Edges of the 640x360 row bands of :func:`fit_stereo`'s ``profile``."""
PROFILE_COLS = (220.0, 420.0)
"""Columns of the profile's points (the middle of the image, where the tape runs)."""


def _profile(matches: list[np.ndarray]) -> dict:
    """Median disparity and vertical offset per row band of :data:`PROFILE_ROWS`, middle columns
    (the figure's points; bands with fewer than 20 points are left out)."""
    M = np.concatenate(matches)
    M = M[(M[:, 0] >= PROFILE_COLS[0]) & (M[:, 0] <= PROFILE_COLS[1])]
    rows, d, e = [], [], []
    for a, b in zip(PROFILE_ROWS[:-1], PROFILE_ROWS[1:]):
        m = M[(M[:, 1] >= a) & (M[:, 1] < b)]
        if len(m) >= 20:
            rows.append(0.5 * (a + b))
            d.append(float(np.median(m[:, 0] - m[:, 2])))
            e.append(float(np.median(m[:, 3] - m[:, 1])))
    return {"row": rows, "disparity_px": d, "vertical_offset_px": e}


def fit_stereo(matches: list[np.ndarray], boot: int = 0, seed: int = 0) -> dict:
    """Robust fits of the disparity and the vertical offset over the pairs' ``matches`` (a list of
    :func:`floor_matches` arrays, one per pair) -> the coefficients, residuals, the derived
    quantities and, with ``boot`` > 0, their standard deviations over a bootstrap of the pairs."""
    matches = [m for m in matches if m is not None]
    if len(matches) < 3:
        raise DataError(f"fit_stereo: {len(matches)} stereo pairs with floor matches; need at least 3")

    def one(ms):
        M = np.concatenate(ms)
        uL, vL, uR, vR = M.T
        du, s_du, k_du = _robust_plane(uL, vL, uL - uR)
        dv, s_dv, k_dv = _robust_plane(uL, vL, vR - vL)
        return du, dv, {"disparity_rms_px": s_du, "disparity_kept": k_du,
                        "vertical_rms_px": s_dv, "vertical_kept": k_dv, "points": int(len(M))}
    du, dv, extra = one(matches)
    out = {"pairs": len(matches), **extra, "disparity_coef": [float(x) for x in du],
           "vertical_coef": [float(x) for x in dv], **_derived(du, dv), "profile": _profile(matches)}
    if boot > 0:
        rng = config.make_rng(seed, "stereo-boot")
        reps = [_derived(*one([matches[i] for i in rng.integers(0, len(matches), len(matches))])[:2])
                for _ in range(boot)]
        out["sd"] = {k: float(np.std([r[k] for r in reps], ddof=1)) for k in reps[0]}
    return out


def tape_disparity(pairs: list[tuple[np.ndarray, np.ndarray]], vertical_offset_px: float) -> dict:
    """The tape's own disparity, a second measurement: per pair of :func:`lib.study.calibration_features.row_features`
    arrays (left rows, right rows; v, u centre, width in 640 px) the right centre is read at the
    left row plus ``vertical_offset_px`` (the floor fit's), and ``uL − uR = a + b·vL`` is fitted
    robustly over every pair -> slope, zero row, value at row 300, points. The tape runs near the
    middle columns, so this fit has no column term."""
    pts = []
    for L, R in pairs:
        if len(L) < 2 or len(R) < 2:
            continue
        vr = L[:, 0] + vertical_offset_px
        ok = (vr >= R[:, 0].min()) & (vr <= R[:, 0].max())
        if ok.any():
            pts.append(np.c_[L[ok, 0], L[ok, 1] - np.interp(vr[ok], R[:, 0], R[:, 1])])
    if len(pts) < 3:
        raise DataError(f"tape_disparity: {len(pts)} stereo pairs with the tape in both lenses; need at least 3")
    P = np.concatenate(pts)
    c, sigma, _ = _robust_lstsq(np.c_[np.ones(len(P)), P[:, 0]], P[:, 1])
    return {"pairs": len(pts), "points": int(len(P)), "disparity_per_row": float(c[1]),
            "disparity_zero_row": float(-c[0] / c[1]) if c[1] else float("nan"),
            "disparity_at_row_300_px": float(c[0] + 300.0 * c[1]), "disparity_rms_px": sigma}


def crop_pairs(log, frames: int = 400, to_crops=None):
    """The (left, right) 224x224 crops of up to ``frames`` stereo pairs of a DriveLog, evenly
    spaced, one pair at a time (``to_crops``: turns its images into crops; None: they are)."""
    pairs = pair_indices(log)
    if frames and len(pairs) > frames:
        pairs = [pairs[int(k)] for k in np.linspace(0, len(pairs) - 1, frames).round().astype(int)]
    for i, j in pairs:
        left, right = log.images[i], log.images[j]
        if to_crops is not None:
            left, right = to_crops(left[None])[0], to_crops(right[None])[0]
        yield left, right


def log_data(log, frames: int = 400, to_crops=None) -> tuple[list, list]:
    """Both measurements' raw material from the pairs of :func:`crop_pairs`: the
    :func:`floor_matches` per pair, and the tape's rows
    (:func:`lib.study.calibration_features.row_features`) of the pairs where both lenses trace it."""
    from lib.study.calibration_features import frame_features
    matches, tapes = [], []
    for left, right in crop_pairs(log, frames, to_crops):
        matches.append(floor_matches(left, right))
        fl, fr = frame_features(left), frame_features(right)
        if fl is not None and fr is not None:
            tapes.append((fl["rows"], fr["rows"]))
    return matches, tapes


def fit_data(source: str, matches: list, tapes: list, boot: int = 12, seed: int = 0) -> dict:
    """:func:`fit_stereo` of ``matches`` and :func:`tape_disparity` of ``tapes`` -> one fit."""
    fit = fit_stereo(matches, boot, seed)
    return {"source": source, **fit, "tape": tape_disparity(tapes, fit["vertical_offset_px"])}


def folder_data(folder, frames: int = 400) -> tuple[list, list]:
    """:func:`log_data` of a real training folder, both lenses (ConfigError for a scoring folder)."""
    from lib.data.real import read_real_folder
    check_fit_folder(Path(folder))
    return log_data(read_real_folder(folder, "both"), frames)


def folder_stereo(folder, frames: int = 400, boot: int = 12, seed: int = 0) -> dict:
    """The fit of a real training folder (ConfigError for a scoring folder)."""
    return fit_data(Path(folder).name, *folder_data(folder, frames), boot, seed)


def set_stereo(name: str = "pd_train", profile=None, frames: int = 400, boot: int = 12,
               seed: int = 0) -> dict:
    """:func:`fit_stereo` of the profile's recorded set ``name`` (its first bag, both lenses, in
    the real files' format), with the renderer's own values beside it."""
    from lib.data.sources import load_logs
    from lib.sim.camera import GEOMETRY
    from lib.study.format_study import real_format
    from lib.study.recording import ensure_datasets
    sets = ensure_datasets(profile or config.get_profile())
    log = load_logs(sets[name][:1], camera="both")[0]
    truth = {"disparity_per_row": config.ZED_BASELINE / GEOMETRY.height,
             "disparity_zero_row": GEOMETRY.horizon_row("left"),
             "vertical_offset_px": GEOMETRY.cy("right") - GEOMETRY.cy("left")}
    return {**fit_data(f"sim {name} (recorded set)", *log_data(log, frames, real_format), boot, seed),
            "renderer": truth}


def implied_geometry(fit: dict, cy_left: float | None = None) -> dict:
    """What a renderer with a level left lens (principal point row ``cy_left``, default the
    renderer's) needs to show ``fit``'s disparity: ``height_m`` = baseline / slope, and
    ``right_shift_px``, the right lens's principal point column minus the left's (negative: the
    right lens turned towards the left, every disparity larger)."""
    from lib.sim.camera import GEOMETRY
    cy_left = GEOMETRY.cy("left") if cy_left is None else float(cy_left)
    b = fit["disparity_per_row"]
    if not (math.isfinite(b) and b > 0):
        raise DataError(f"implied_geometry: disparity slope {b!r} is not positive")
    return {"height_m": config.ZED_BASELINE / b,
            "right_shift_px": -b * (cy_left - fit["disparity_zero_row"]),
            "vertical_offset_px": fit["vertical_offset_px"]}


@contextlib.contextmanager
def right_lens_shift(px: float):
    """Inside the block every :class:`lib.sim.camera.StereoCamera` of this process renders its
    right lens with the principal point ``px`` columns from the left lens's (a yaw of the right
    lens against the left, to first order; negative: the right image's content moves left, every
    floor disparity grows by ``-px``). Restored on exit."""
    from lib.sim import camera as cam
    if not (isinstance(px, (int, float)) and math.isfinite(px) and abs(px) <= 60):
        raise ConfigError(f"right_lens_shift: {px!r} px outside -60..60")
    original = cam.StereoCamera.render

    def render(self, x, y, yaw, lens="left", *args, **kwargs):
        if lens != "right" or px == 0:
            return original(self, x, y, yaw, lens, *args, **kwargs)
        cx, cols = self.cx, self._a_cols
        self.cx = cx + px
        self._a_cols = (np.arange(cam.W) - self.cx) / self.fx
        try:
            return original(self, x, y, yaw, lens, *args, **kwargs)
        finally:
            self.cx, self._a_cols = cx, cols

    cam.StereoCamera.render = render
    try:
        yield
    finally:
        cam.StereoCamera.render = original


WALL_PROBE_FADE_M = (0.6, 0.7)
"""Heights (m) between which :func:`walls_above_crops`'s walls fade into the plain wall."""


@contextlib.contextmanager
def walls_above_crops(top_m: float | None, row0: int = 140):
    """A probe: inside the block every new :class:`lib.sim.camera.StereoCamera` of this process
    draws the room's walls up to ``top_m`` m (``lib.sim.texture.WALL_TOP``: 0.4 m) and from frame
    row ``row0`` of the left lens down (``lib.sim.camera.WALL_ROW0``: 165; the right lens's moves
    with its principal point), and its furniture reaches higher: every column of the walls'
    texture above 0.2 m repeats its colour at 0.2 m (the renderer fades it into the plain wall
    above 0.3 m) and fades between :data:`WALL_PROBE_FADE_M`. Neither lens's crop (rows 180:360)
    then shows the plain band the renderer paints above its walls (docs/DECISIONS.md, "A plain
    band atop the right lens's crops"). The floor's texture is the same (the walls are the
    texture's last random draw); its mirror images of the walls change with them. The texture and camera caches are emptied on entry and on exit. None:
    unchanged. Restored on exit."""
    from lib.sim import camera as cam
    from lib.sim import texture as tx
    if top_m is None:
        yield
        return
    if not (isinstance(top_m, (int, float)) and math.isfinite(top_m) and WALL_PROBE_FADE_M[1] <= top_m <= 3.0):
        raise ConfigError(f"walls_above_crops: top {top_m!r} m outside {WALL_PROBE_FADE_M[1]:g}..3")
    if not (isinstance(row0, int) and 0 <= row0 <= cam.WALL_ROW0):
        raise ConfigError(f"walls_above_crops: row {row0!r} outside 0..{cam.WALL_ROW0}")
    saved = (tx.WALL_TOP, cam.WALL_ROW0, tx.render_floor, tx.render_walls)
    render_floor, render_walls = saved[2], saved[3]

    def taller_floor(*args, **kwargs):
        tex = render_floor(*args, **kwargs)
        tex.wall_top = float(top_m)
        return tex

    def taller_walls(perimeter, rng):
        img = render_walls(perimeter, rng).astype(np.float32)     # rows: top_m high, 1 row per WALL_RES
        z = top_m - (np.arange(img.shape[0]) + 0.5) * tx.WALL_RES
        k = int(np.argmin(np.abs(z - 0.2)))                          # the row at 0.2 m, not yet faded
        img[z > 0.2] = img[k]
        lo, hi = WALL_PROBE_FADE_M
        fade = np.clip((z - lo) / (hi - lo), 0, 1)[:, None, None]
        img = img * (1 - fade) + np.asarray(tx.WALL_BGR, np.float32) * fade
        return np.clip(np.round(img), 0, 255).astype(np.uint8)

    def empty():
        tx._CACHE.clear()
        cam._CAMERAS.clear()

    tx.WALL_TOP, cam.WALL_ROW0, tx.render_floor, tx.render_walls = float(top_m), row0, taller_floor, taller_walls
    empty()
    try:
        yield
    finally:
        tx.WALL_TOP, cam.WALL_ROW0, tx.render_floor, tx.render_walls = saved
        empty()


def real_fit(real_root=None, frames: int = 400, boot: int = 12, data: dict | None = None) -> dict:
    """The fit of both real training folders' pairs together (the probes' values). ``data``:
    {folder: :func:`folder_data`} already measured (None: measured here under ``real_root``)."""
    if data is None:
        data = {f: folder_data(Path(real_root) / f, frames) for f in config.REAL_TRAIN_DIRS}
    matches = [m for f in config.REAL_TRAIN_DIRS for m in data[f][0]]
    tapes = [t for f in config.REAL_TRAIN_DIRS for t in data[f][1]]
    return fit_data("real training folders (pooled)", matches, tapes, boot)


def corrected(fit: dict, sim_fit: dict | None) -> dict:
    """``fit`` with its disparity slope scaled by the renderer's true slope over the slope
    :func:`set_stereo` measured on its recorded set (None: unchanged): the pipeline's own bias,
    measured where the truth is known."""
    if sim_fit is None:
        return fit
    scale = sim_fit["renderer"]["disparity_per_row"] / sim_fit["disparity_per_row"]
    return {**fit, "disparity_per_row": fit["disparity_per_row"] * scale, "slope_correction": scale}
