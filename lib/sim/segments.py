"""Designing track centrelines from straights and arcs (the built-in tracks were made so)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from lib.errors import TrackError


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _wrap(angle):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def centerline_from_segments(segments: Sequence[Sequence], step: float = 0.25, blend: float = 0.0,
                             start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Points every ~``step`` m along straights and arcs -> (n, 2) m (a tool to design tracks).

    ``segments``: ``("S", length)`` or ``("L" | "R", radius, degrees)``, driven from ``start``
    = (x, y, heading rad). ``blend`` > 0 averages the curvature over that many metres (smooth
    transition curves instead of curvature steps); a closed loop's small closing error is then
    spread linearly along it. The built-in tracks were made with it (their files keep the list).
    """
    h_ds = 0.002
    kappa = []
    for seg in segments:
        if any(not _is_number(v) or v < 0 for v in seg[1:]) or (seg[0] != "S" and seg[1] <= 0):
            raise TrackError(f"segment {seg!r}: lengths, radii and angles must be positive")
        if seg[0] == "S":
            kappa.append(np.zeros(int(round(seg[1] / h_ds))))
        elif seg[0] in ("L", "R"):
            turn = math.radians(seg[2]) * (1.0 if seg[0] == "L" else -1.0)
            n = max(1, int(round(abs(turn) * seg[1] / h_ds)))
            kappa.append(np.full(n, turn / (n * h_ds)))  # exact total turn
        else:
            raise TrackError(f"segment {seg!r}: the kind must be 'S', 'L' or 'R'")
    kappa = np.concatenate(kappa)
    heading = float(start[2]) + np.cumsum(kappa) * h_ds
    closed = abs(_wrap(heading[-1] - start[2])) < 1e-6
    if blend > 0:
        w = max(1, int(round(blend / h_ds)))
        kernel = np.ones(w) / w
        if closed:
            kappa = np.convolve(np.concatenate([kappa[-w:], kappa, kappa[:w]]), kernel, "same")[w:-w]
        else:
            kappa = np.convolve(kappa, kernel, "same")
        blended = np.cumsum(kappa) * h_ds
        heading = blended + np.mean(heading - blended)  # = the box-averaged heading
    mid = heading - 0.5 * kappa * h_ds
    xy = np.cumsum(np.stack([np.cos(mid), np.sin(mid)], axis=1) * h_ds, axis=0)
    xy = np.vstack([[0.0, 0.0], xy]) + np.asarray(start[:2], float)
    if closed and np.linalg.norm(xy[-1] - xy[0]) < 0.05 * len(xy) * h_ds:
        xy -= np.linspace(0.0, 1.0, len(xy))[:, None] * (xy[-1] - xy[0])
    n = max(4, int(round((len(xy) - 1) * h_ds / step)))
    pts = xy[np.round(np.linspace(0, len(xy) - 1, n + 1)).astype(int)]
    if np.linalg.norm(pts[-1] - pts[0]) < step / 2:  # the loop closed
        pts = pts[:-1]
    return pts
