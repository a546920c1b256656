"""The red tape's sheen: a glossy tape mirrors more of the bright room the flatter it is seen.

Schlick's approximation of the Fresnel reflectance gives the mirrored share at image row v as
``k (1 - sin a)^5`` (a the ray's angle below the horizon); a tape pixel of colour c shows
``(1 - R) c + R g``, g the grey of the mirrored room. ``k`` and ``g`` per lens are fitted on the
authors' training frames (:mod:`lib.study.tape_sheen`; calibration.json ``tape_sheen``), and the
camera (:mod:`lib.sim.camera`) applies :func:`apply_sheen` to the tape's pixels of every frame.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from lib.errors import ConfigError


def fresnel(v, cy: float, fy: float) -> np.ndarray:
    """Schlick's (1 - sin a)^5 at 640x360 image rows ``v`` (array) for a level lens with horizon
    row ``cy`` and focal length ``fy`` px: 1 at and above the horizon, ≈ 0.06 at the bottom row
    of a 0.23 m high ZED."""
    d = np.maximum(np.asarray(v, float) - cy, 0.0)
    return (1.0 - d / np.hypot(d, fy)) ** 5


def check_sheen(k: float, g: float) -> tuple[float, float]:
    """(k, g) if 0 <= k <= 4 and 0 <= g <= 255, both finite (ConfigError otherwise)."""
    k, g = float(k), float(g)
    if not (math.isfinite(k) and math.isfinite(g) and 0.0 <= k <= 4.0 and 0.0 <= g <= 255.0):
        raise ConfigError(f"tape sheen: k {k!r} must be in 0..4 and g {g!r} in 0..255")
    return k, g


def row_weights(rows: int, row0: int, k: float, cy: float, fy: float) -> np.ndarray:
    """(rows,) float32: ``k`` x :func:`fresnel` for image rows row0 .. row0 + rows - 1, capped
    at 1, divided by 255 (to multiply a uint8 coverage)."""
    return (np.minimum(k * fresnel(np.arange(row0, row0 + rows), cy, fy), 1.0) / 255.0).astype(np.float32)


def apply_sheen(frame: np.ndarray, coverage: np.ndarray, row0: int, weights: np.ndarray, g) -> None:
    """Mix the tape's pixels of ``frame`` (H, W, 3) uint8, rows ``row0`` on, in place with the
    grey ``g`` (a BGR triple): by ``coverage`` (rows, W) uint8 0-255 (the tape's share of each
    pixel) times ``weights`` per row (:func:`row_weights`). Only the covered pixels are touched."""
    pts = cv2.findNonZero(coverage)   # (n, 1, 2) int32 (x, y): 10x faster than np.nonzero
    if pts is None:
        return
    pts = pts.reshape(-1, 2)
    xs, ys = pts[:, 0], pts[:, 1]
    flat = ys * coverage.shape[1] + xs
    w = np.minimum(coverage.reshape(-1)[flat].astype(np.float32) * weights[ys], 1.0)[:, None]
    region = frame[row0:].reshape(-1, 3)
    px = np.take(region, flat, axis=0).astype(np.float32)   # take: ≈ 4x faster than region[flat]
    region[flat] = (px + w * (np.asarray(g, np.float32) - px) + 0.5).astype(np.uint8)
