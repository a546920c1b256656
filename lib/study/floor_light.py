"""The floor's and the tape's brightness frame by frame, and three ways to perturb it in the
simulator (the primitives of :mod:`lib.study.tape_light`, a side study of issue 12).

- Measurement: :func:`frame_levels` (per 224x224 crop the floor's and the tape's median V),
  :func:`follow_stats` (over a run: spreads, the tape's slope and correlation on the floor, the
  floor's slow share :func:`slow_share` and its correlation 1 s apart :func:`lag_corr`).
- Probes (each a context manager or a training transform; nothing in the simulator changes):
  :func:`mirrored` (the tape shows the floor's grey deviation beneath it), :func:`room_light`
  (a smooth world-fixed light field over floor and tape, :func:`light_field`) and
  :func:`exposure_logs` (a frame-wide brightness drifting in time, tied to no place).
"""
from __future__ import annotations

import contextlib
import math

import numpy as np

from lib import config
from lib.errors import ConfigError, DataError

FLOOR_ROWS = (160, 224)
"""224x224 crop rows whose off-tape pixels give the floor's brightness (the near floor)."""
BANDS = {"near": (160, 224), "mid": (96, 128)}
"""Crop-row bands of the tape whose brightness is compared with the floor's."""
MIN_PX = 20
"""A band's tape brightness counts in a frame with at least this many connected tape pixels."""
GRID_S = 0.1
"""Time grid of the floor's brightness series for its slow share, s."""
SLOW_HZ = 0.2
"""The slow share is the floor brightness's variance below this frequency (periods over 5 s)."""
BETAS = (0.0, 1.0)
"""The mirror probe's shares of the floor's grey deviation added to the tape (0: as rendered)."""

def frame_levels(crops) -> np.ndarray:
    """(n, 1 + len(BANDS)) float: per 224x224 BGR crop the floor's median V (rows
    :data:`FLOOR_ROWS` off the tape) and the tape's median V per band of :data:`BANDS` (NaN with
    fewer than :data:`MIN_PX` tape pixels there; a crop without tape is all NaN)."""
    from lib.study.calibration_features import connected_tape
    out = np.full((len(crops), 1 + len(BANDS)), np.nan)
    a, b = FLOOR_ROWS
    for i, crop in enumerate(crops):
        mask, hsv = connected_tape(crop)
        if mask is None:
            continue
        out[i, 0] = np.median(hsv[a:b, :, 2][mask[a:b] == 0])
        for j, (lo, hi) in enumerate(BANDS.values(), start=1):
            m = mask[lo:hi] > 0
            if m.sum() >= MIN_PX:
                out[i, j] = np.median(hsv[lo:hi, :, 2][m])
    return out


def slow_share(t_s: np.ndarray, v: np.ndarray) -> float | None:
    """Share of the variance of series ``v`` at stamps ``t_s`` (s) below :data:`SLOW_HZ`, on a
    :data:`GRID_S` grid (NaN samples dropped, then interpolated; None for under 10 s of data)."""
    ok = np.isfinite(v)
    t, v = np.asarray(t_s, float)[ok], np.asarray(v, float)[ok]
    if len(t) < 2 or t[-1] - t[0] < 10.0:
        return None
    g = np.arange(t[0], t[-1], GRID_S)
    x = np.interp(g, t, v)
    p = np.abs(np.fft.rfft(x - x.mean())) ** 2
    f = np.fft.rfftfreq(len(x), GRID_S)
    return float(p[(f > 0) & (f < SLOW_HZ)].sum() / max(p[f > 0].sum(), 1e-12))


def lag_corr(t_s: np.ndarray, v: np.ndarray, lag_s: float) -> float | None:
    """Correlation of series ``v`` at stamps ``t_s`` (s) with itself ``lag_s`` later, on a
    :data:`GRID_S` grid (NaN samples dropped, then interpolated; None for under 10 s of data)."""
    ok = np.isfinite(v)
    t, v = np.asarray(t_s, float)[ok], np.asarray(v, float)[ok]
    if len(t) < 2 or t[-1] - t[0] < 10.0:
        return None
    x = np.interp(np.arange(t[0], t[-1], GRID_S), t, v)
    k = int(round(lag_s / GRID_S))
    return float(np.corrcoef(x[:-k], x[k:])[0, 1])


def follow_stats(levels: np.ndarray, t_s: np.ndarray | None = None) -> dict:
    """Over the frames of ``levels`` (:func:`frame_levels`): the floor's V spread (sd) and, with
    stamps ``t_s``, its slow share (:func:`slow_share`) and its correlation 1 s apart
    (:func:`lag_corr`; both None without); per band the tape's V spread and the
    slope and correlation of tape V on floor V (frames with both)."""
    floor = levels[:, 0]
    out = {"frames": int(np.isfinite(floor).sum()), "floor V sd": float(np.nanstd(floor)),
           "floor slow share": slow_share(t_s, floor) if t_s is not None else None,
           "floor ac 1s": lag_corr(t_s, floor, 1.0) if t_s is not None else None}
    for j, name in enumerate(BANDS, start=1):
        ok = np.isfinite(floor) & np.isfinite(levels[:, j])
        if ok.sum() < 10:
            raise DataError(f"follow_stats: {int(ok.sum())} frames with floor and {name} tape, need 10")
        x, y = floor[ok], levels[ok, j]
        out[f"{name} tape V sd"] = float(y.std())
        out[f"{name} slope"] = float(np.polyfit(x, y, 1)[0])
        out[f"{name} r"] = float(np.corrcoef(x, y)[0, 1])
    return out


@contextlib.contextmanager
def _painted_then(post):
    """Inside the block :func:`lib.sim.camera.paint_tape` returns its image passed through
    ``post(tex, img)`` (in place), for every camera that paints its own tape; restored on exit."""
    from lib.sim import camera
    saved = camera.paint_tape

    def paint(tex, look, gains=(1.0, 1.0, 1.0), inplace: bool = False):
        img = saved(tex, look, gains, inplace)
        post(tex, img)
        return img
    camera.paint_tape = paint
    try:
        yield
    finally:
        camera.paint_tape = saved


@contextlib.contextmanager
def mirrored(beta: float):
    """Inside the block every camera that paints its tape (one built with a calibration) adds
    ``beta`` times the floor's grey deviation under each tape texel (from the tape texels' mean,
    times the texel's coverage) to the tape's colour: a glossy tape showing the floor's own
    reflections. Restored on exit, also after an error; this process only."""
    if not (np.isfinite(beta) and 0.0 <= beta <= 2.0):
        raise ConfigError(f"mirrored: beta {beta!r} must be in 0..2")

    def post(tex, img):
        if beta:
            grey = tex.tape_floor.astype(np.float32).mean(axis=1)
            d = (grey - grey.mean()) * float(beta) * tex.tape_alpha
            img[tex.tape_idx] = np.clip(np.round(img[tex.tape_idx] + d[:, None]), 0, 255).astype(np.uint8)
    with _painted_then(post):
        yield


LIGHT_SCALE_M = 3.0
"""Feature size of the room-light probe's field, m: about the real loop's diameter (the real
floor's brightness is anti-correlated half a lap apart), a prior, not fitted."""


def light_field(tex, amplitude: float, scale_m: float = LIGHT_SCALE_M, seed: int = 0) -> np.ndarray:
    """(H, W) float32 multiplicative light over floor texture ``tex``: 1 + ``amplitude`` x a
    smooth world-fixed field of unit sd and feature size ``scale_m`` (``make_rng(seed,
    "room-light", tex.key)``), floored at 0.2."""
    import cv2
    h, w = tex.image.shape[:2]
    cell = max(2.0, scale_m / tex.res)
    rng = config.make_rng(seed, "room-light", tex.key)
    coarse = rng.standard_normal((int(h / cell) + 3, int(w / cell) + 3)).astype(np.float32)
    field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    field *= float(amplitude) / max(float(field.std()), 1e-6)
    return np.maximum(1.0 + field, 0.2)


@contextlib.contextmanager
def room_light(amplitude: float, gloss_factor: float = 1.0, scale_m: float = LIGHT_SCALE_M, seed: int = 0):
    """A probe of a frame-wide light: inside the block every camera of this process is built
    with the calibration (so that it paints its own tape, both lenses alike), the floor's soft
    reflections are scaled by ``gloss_factor`` and the painted floor and tape are multiplied by
    :func:`light_field` together, as the room's uneven light would. Restored on exit (the texture
    cache emptied both ways); this process only."""
    for name, v, hi in (("amplitude", amplitude, 0.5), ("gloss_factor", gloss_factor, 2.0), ("scale_m", scale_m, 50.0)):
        if not (np.isfinite(v) and 0.0 <= v <= hi):
            raise ConfigError(f"room_light: {name} {v!r} must be in 0..{hi:g}")
    from lib.sim import texture
    from lib.sim.calib import load_calibration
    from lib.study.tape_fade import rendered_with
    saved_gloss, fields = texture.GLOSS, {}

    def post(tex, img):
        if amplitude > 0:
            f = fields.get(tex.key)
            if f is None:
                f = fields[tex.key] = light_field(tex, amplitude, scale_m, seed)
            img[:] = np.clip(img * f[..., None] + 0.5, 0, 255).astype(np.uint8)
    texture.GLOSS = saved_gloss * float(gloss_factor)
    texture._CACHE.clear()
    try:
        with _painted_then(post), rendered_with(load_calibration()):
            yield
    finally:
        texture.GLOSS = saved_gloss
        texture._CACHE.clear()


def exposure_logs(logs: list, seed: int, sd: float, tau_s: float) -> list:
    """The exposure probe's training transform: each log's images multiplied by exp(``sd`` x(t)),
    x a unit Ornstein-Uhlenbeck process of time constant ``tau_s`` over the log's stamps (in time
    order; ``make_rng(seed, "exposure", log index)``): a frame-wide brightness that drifts as the
    real floor's and tape's do together, the same for every pixel, tied to no place."""
    from dataclasses import replace
    out = []
    for i, log in enumerate(logs):
        rng = config.make_rng(seed, "exposure", i)
        order = np.argsort(log.stamps_ns, kind="stable")
        dt = np.diff(log.stamps_ns[order] / 1e9, prepend=log.stamps_ns[order][0] / 1e9)
        x, gains = float(rng.standard_normal()), np.empty(len(log), np.float32)
        for k, j in enumerate(order):
            a = math.exp(-max(dt[k], 0.0) / tau_s)
            x = a * x + math.sqrt(1 - a * a) * float(rng.standard_normal())
            gains[j] = math.exp(sd * x)
        imgs = np.empty_like(log.images)   # frame by frame: a float copy of a whole set would take GBs
        for j, (im, g) in enumerate(zip(log.images, gains)):
            imgs[j] = np.clip(im.astype(np.float32) * g + np.float32(0.5), 0, 255).astype(np.uint8)
        out.append(replace(log, images=imgs))
    return out
