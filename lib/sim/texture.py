"""The floor seen from above: light grey glossy tiles, black border lines and the red centre line.

Rendered once per track (and seed) at ``TEXTURE_RES`` = 5 mm per pixel over the track's lanes
plus ``MARGIN`` m of floor on every side; beyond that stand the walls (``WALL_BGR``, the
camera's warp border colour). The ``paper`` track gives a 2264 x 1462 texture (≈ 10 MB; the
camera keeps a pyramid of it, + 1/3, and one lit copy per lighting).
Textures are cached in memory by (track geometry, seed). The floor's colour and contrast come
from the calibration (lib/sim/calibration.json, :mod:`lib.sim.calib`): the tiles' mean is the
left lens's real floor BGR, the broad sheen's std is set so that the rendered floor band's
within-frame contrast matches the real one. The red centre tape is not painted into ``image``
with one colour: the texture keeps its coverage (``tape_alpha``, drawn at the track's true
``line_width``: the FWHM of the blurred, anti-aliased stroke) and a smooth random field
(``tape_noise``, ≈ 8 cm patches); the camera paints it per lens from that lens's real tape HSV
distribution (:func:`tape_colours`), so the tape is patchy and, like the real one, only partly
inside the authors' HSV window. ``image`` holds the left lens's version.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from lib import config
from lib.sim.calib import load_calibration

TEXTURE_RES = 0.005
"""Texture resolution, m per pixel."""
MARGIN = 1.2
"""Floor beyond the outer lane edges before the walls, m: puts the floor's far edge 10-25 %
down the 224x224 crop, like the real room's walls and furniture."""
TILE_SIZE = 0.6
"""Side of the square floor tiles, m."""
TILE_ANGLE_DEG = 0.0
"""Angle of the tile grid to the world x axis, degrees (a grout line passes through the origin)."""
FLOOR_BGR = tuple(int(round(v)) for v in load_calibration().look["left"].floor_bgr)
"""Mean colour of the tiles: the left lens's real floor band, BGR (calibration.json floor.left)."""
TILE_JITTER = 2.0
"""Std of the per-tile brightness, grey levels."""
MOTTLE = 3.0
"""Std of the marble mottling (10 cm scale), grey levels."""
SHEEN = 9.0
"""Std of the broad (≈ 1 m scale) brightness variation of the glossy floor, grey levels (unchanged)."""
GLOSS = 26.0
"""Std of the glossy floor's soft reflections of the room (≈ 0.15 x 0.45 m patches), grey levels.
SHEEN and GLOSS are set so that the rendered floor band's within-frame V std and the spread of
its per-frame mean come near the real ones (calibration.json floor: 24 / 30 and 13.6 grey levels,
left / right lens); with SHEEN 9 and no GLOSS the sim had 6.8 and 5.5."""
GRAIN = 2.0
"""Std of the per-pixel grain, grey levels."""
GROUT_DARKEN = 30
"""How much darker the grout lines are, grey levels (1 px ≈ 5 mm wide)."""
BLACK_BGR = (50, 50, 52)
"""Black border tape."""
RED_BGR = (76, 66, 124)
"""A nominal red of the centre tape (the per-pixel colours come from :func:`tape_colours`)."""
TAPE_CELL = 16
"""Correlation length of the tape's colour patches, texture px (16 px = 8 cm)."""
TAPE_WHITE = 0.35
"""Share of the tape colour's variance that is per texel (the rest is the smooth patches)."""
WALL_BGR = (80, 82, 82)
"""Plain walls beyond the floor (the real frames' mix of cabinets and chairs averages ≈ 75-80)."""
EDGE_FADE = 0.12
"""Width of the floor's fade into the wall colour at the room's edge, m (a soft skirting)."""
WALL_RES = 0.01
"""Resolution of the wall texture, m per pixel (along the walls and up)."""
WALL_TOP = 0.4
"""Height covered by the wall texture, m: furniture up to ≈ 0.2 m, fading into the plain wall by 0.3 m
above (the 224x224 crop below the horizon sees only what is lower than the camera, 0.22 m)."""
BLUR = 1.0
"""Gaussian blur of the finished texture, px (tape and grout edges are soft in real frames)."""
CACHE_SIZE = 4
"""Textures kept in memory."""
TEXTURE_BYTES_PER_PX = 34
"""Peak memory per texture pixel of a track's camera, bytes: building the texture takes ≈ 16 B/px
(float32 noise fields beside the uint8 image), rendering both lenses under two lightings ≈ 33 B/px
(the lit texture pyramids of the last two lightings, each lens its own with its tape colours and
white balance, the right lens's for the newest lighting only, and a shadow map; tracemalloc on
the paper track: 32.8 B/px, 27.4 before the per-lens textures; first measured on 5 and 10 m
circles). With the tape's coverage as the pyramids' fourth channel (lib.sim.camera), rendering
both lenses under three lightings peaks at 30.2 B/px."""
TEXTURE_BUDGET_BYTES = 512 * 2**20
"""Most memory one track's floor texture and camera may take (:func:`texture_bytes`), bytes:
512 MiB ≈ 17.9 Mpx, e.g. a 21 m square of floor (the paper track's is 3.3 Mpx, ≈ 100 MB)."""


def texture_shape(bounds, lane_width: float, border_width: float, res: float = TEXTURE_RES,
                  margin: float = MARGIN) -> tuple[float, float]:
    """(height, width) px of the floor texture of a centreline with ``bounds`` (xmin, ymin, xmax,
    ymax) m, as floats (inf for absurd sizes): computed before anything is allocated."""
    reach = lane_width / 2 + border_width + margin
    xmin, ymin, xmax, ymax = bounds
    return (math.ceil((ymax - ymin + 2 * reach) / res) + 1.0,
            math.ceil((xmax - xmin + 2 * reach) / res) + 1.0)


def texture_bytes(bounds, lane_width: float, border_width: float) -> float:
    """Estimated peak memory of the texture and camera of such a track, bytes (float)."""
    with np.errstate(over="ignore"):
        try:
            h, w = texture_shape(bounds, lane_width, border_width)
        except (OverflowError, ValueError):   # inf / nan extents
            return math.inf
    return float(h) * float(w) * TEXTURE_BYTES_PER_PX


@dataclass
class FloorTexture:
    """A top-down floor image and its placement: pixel (col, row) centre = (x0 + col·res, y1 − row·res)."""

    image: np.ndarray   # (H, W, 3) uint8 BGR
    x0: float           # m, world x of column 0
    y1: float           # m, world y of row 0 (the top edge: north is up)
    res: float          # m per pixel
    wall: tuple         # BGR of the walls beyond the texture (and of the walls' upper part)
    key: str
    walls: np.ndarray | None = None  # (WALL_TOP / WALL_RES, perimeter / WALL_RES, 3) uint8 BGR: the
    # room's walls unrolled counter-clockwise from the corner (xmin, ymin), row 0 = WALL_TOP high
    tape_floor: np.ndarray | None = None  # (n, 3) uint8: the floor under the red tape's texels
    tape_idx: tuple | None = None    # (rows, cols) int32 of the texels the red tape covers
    tape_alpha: np.ndarray | None = None  # (n,) float32 coverage of those texels, 0..1
    tape_noise: np.ndarray | None = None  # (n, 3) float32 standard-normal H, S, V fields there

    res_walls: float = WALL_RES
    wall_top: float = WALL_TOP

    @property
    def room(self) -> tuple:
        """(xmin, ymin, xmax, ymax) of the floor, m: the walls stand on this rectangle."""
        h, w = self.image.shape[:2]
        r = self.res
        return (self.x0 - r / 2, self.y1 - (h - 0.5) * r, self.x0 + (w - 0.5) * r, self.y1 + r / 2)

    @property
    def world_to_px(self) -> np.ndarray:
        """3x3 matrix taking homogeneous world (x, y, 1) m to texture (col, row, 1) px."""
        r = self.res
        return np.array([[1 / r, 0, -self.x0 / r], [0, -1 / r, self.y1 / r], [0, 0, 1]])

    def to_px(self, x, y):
        """World (x, y) m -> texture (col, row) px (floats)."""
        return (np.asarray(x) - self.x0) / self.res, (self.y1 - np.asarray(y)) / self.res


_CACHE: OrderedDict = OrderedDict()


def floor_texture(track, seed: int = 0) -> FloorTexture:
    """The floor texture of ``track`` (a :class:`~lib.sim.track.Track`), cached per geometry and seed."""
    key = f"{track.key}-{seed}"
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    tex = render_floor(track, seed)
    _CACHE[key] = tex
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return tex


def _smooth_noise(rng, shape, cell: int, std: float) -> np.ndarray:
    """Smooth random field of ``shape`` (h, w) float32 with features ≈ ``cell`` px and std ≈ ``std``."""
    h, w = shape
    coarse = rng.standard_normal((h // cell + 3, w // cell + 3), dtype=np.float32)
    coarse = cv2.GaussianBlur(coarse, (0, 0), 1.0)
    coarse *= std / max(float(coarse.std()), 1e-6)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)


def render_floor(track, seed: int = 0, res: float = TEXTURE_RES, margin: float = MARGIN) -> FloorTexture:
    """Draw the tiles, grout, border lines and centre line of ``track`` (uncached)."""
    rng = config.make_rng(seed, "floor", track.key)
    reach = track.lane_width / 2 + track.border_width + margin
    xmin, ymin, xmax, ymax = track.bounds
    x0, y1 = xmin - reach, ymax + reach
    h, w = (int(v) for v in texture_shape(track.bounds, track.lane_width, track.border_width,
                                          res, margin))
    tex = FloorTexture(np.empty((h, w, 3), np.uint8), x0, y1, res, tuple(WALL_BGR), key=f"{track.key}-{seed}")
    A = tex.world_to_px

    # tiles: a grid fixed in world coordinates; one brightness per tile, spread over the texture
    # by an affine warp of a tiny image (1 px per tile)
    ang = math.radians(TILE_ANGLE_DEG)
    c, s = math.cos(ang), math.sin(ang)
    corners = np.array([[x0, y1], [x0 + w * res, y1], [x0, y1 - h * res], [x0 + w * res, y1 - h * res]])
    uv = corners @ np.array([[c, -s], [s, c]]) / TILE_SIZE  # tile coordinates of the corners
    lo, hi = np.floor(uv.min(axis=0)).astype(int) - 1, np.ceil(uv.max(axis=0)).astype(int) + 1
    tiles = rng.normal(0, TILE_JITTER, (hi[1] - lo[1] + 1, hi[0] - lo[0] + 1)).astype(np.float32)
    k = res / TILE_SIZE  # texture px -> tile coords, minus the grid's first index, minus half a px
    M = np.array([[c * k, -s * k, (c * x0 + s * y1) / TILE_SIZE - lo[0] - 0.5],
                  [-s * k, -c * k, (-s * x0 + c * y1) / TILE_SIZE - lo[1] - 0.5]])
    shade = cv2.warpAffine(tiles, M, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_REPLICATE)
    shade += _smooth_noise(rng, (h, w), 20, MOTTLE)    # marble mottling, 10 cm
    shade += _smooth_noise(rng, (h, w), 200, SHEEN)    # broad gloss variation, 1 m
    gloss = _smooth_noise(rng, (h // 3 + 1, w), 30, GLOSS)    # elongated soft reflections
    shade += cv2.resize(gloss, (w, h), interpolation=cv2.INTER_LINEAR)
    del gloss
    shade += rng.standard_normal((h, w), dtype=np.float32) * GRAIN
    for ch in range(3):
        tex.image[..., ch] = np.clip(shade + FLOOR_BGR[ch], 0, 255).astype(np.uint8)
    del shade

    # grout lines along both grid directions, 1 px (≈ 5 mm) darker lines
    grout = tuple(int(v) - GROUT_DARKEN for v in FLOOR_BGR)
    span = 2 * (w + h) * res
    for axis, (normal, along) in enumerate((((c, s), (-s, c)), ((-s, c), (c, s)))):
        for kk in range(lo[axis], hi[axis] + 1):
            p = kk * TILE_SIZE * np.asarray(normal)
            ends = [A @ [*(p + sign * span * np.asarray(along)), 1.0] for sign in (-1, 1)]
            pa, pb = (tuple(np.round(e[:2] * 16).astype(int)) for e in ends)
            cv2.line(tex.image, pa, pb, grout, 1, cv2.LINE_AA, 4)

    # tapes: two black border lines and the red centre line
    def poly(offset):
        col, row = tex.to_px(*track.offset_curve(offset).T)
        return np.round(np.stack([col, row], axis=1) * 16).astype(np.int32)

    bw = max(1, int(round(track.border_width / res)))
    for side in (-1, 1):
        cv2.polylines(tex.image, [poly(side * track.lane_width / 2)], True, BLACK_BGR, bw, cv2.LINE_AA, 4)
    # the red tape's coverage: an anti-aliased stroke of ``line_width`` minus the ≈ 1 px the
    # anti-aliasing adds to its FWHM (at 5 mm/px: 9 px for 0.048 m, which images 0.048 m wide)
    mask = np.zeros((h, w), np.uint8)
    cv2.polylines(mask, [poly(0.0)], True, 255, max(1, int(round(track.line_width / res - 0.6))), cv2.LINE_AA, 4)

    # soft edges (blur), and the floor fading into the wall colour at the room's edge
    cv2.GaussianBlur(tex.image, (0, 0), BLUR, dst=tex.image)
    cv2.GaussianBlur(mask, (0, 0), BLUR, dst=mask)
    rows, cols = np.nonzero(mask)
    tex.tape_idx = (rows.astype(np.int32), cols.astype(np.int32))
    tex.tape_alpha = mask[rows, cols].astype(np.float32) / 255.0
    del mask
    tex.tape_noise = _tape_noise(rng, (h, w), rows, cols)
    n = max(1, int(round(EDGE_FADE / res)))
    for axis, size in ((0, h), (1, w)):
        ramp = np.minimum(np.minimum(np.arange(size), np.arange(size)[::-1]), n) / n
        for i in np.nonzero(ramp < 1)[0]:
            sl = (i, slice(None)) if axis == 0 else (slice(None), i)
            f = ramp[i]
            tex.image[sl] = (tex.image[sl] * f + np.asarray(WALL_BGR) * (1 - f)).astype(np.uint8)
    xa, ya, xb, yb = tex.room
    tex.walls = render_walls(2 * ((xb - xa) + (yb - ya)), rng)
    tex.tape_floor = tex.image[tex.tape_idx]
    paint_tape(tex, load_calibration().look["left"], inplace=True)
    return tex


def _tape_noise(rng, shape, rows, cols) -> np.ndarray:
    """(n, 3) float32 standard-normal fields at the tape texels: smooth TAPE_CELL patches plus
    a per-texel part (TAPE_WHITE of the variance), one field per H, S, V."""
    h, w = shape
    out = np.empty((len(rows), 3), np.float32)
    r, c = rows / TAPE_CELL, cols / TAPE_CELL
    r0, c0 = np.floor(r).astype(int), np.floor(c).astype(int)
    fr, fc = (r - r0).astype(np.float32), (c - c0).astype(np.float32)
    for k in range(3):
        g = rng.standard_normal((h // TAPE_CELL + 2, w // TAPE_CELL + 2), dtype=np.float32)
        g = cv2.GaussianBlur(g, (0, 0), 0.7)
        g /= max(float(g.std()), 1e-6)
        smooth = ((1 - fr) * (1 - fc) * g[r0, c0] + (1 - fr) * fc * g[r0, c0 + 1]
                  + fr * (1 - fc) * g[r0 + 1, c0] + fr * fc * g[r0 + 1, c0 + 1])
        smooth /= max(float(smooth.std()), 1e-6)
        out[:, k] = (math.sqrt(1 - TAPE_WHITE) * smooth
                     + math.sqrt(TAPE_WHITE) * rng.standard_normal(len(rows), dtype=np.float32))
    return out


def tape_colours(noise: np.ndarray, look) -> np.ndarray:
    """BGR uint8 (n, 3) of the tape texels from their standard-normal fields ``noise`` (n, 3) and a
    lens's real tape HSV distribution ``look`` (:class:`lib.sim.calib.LensLook`): hue (unwrapped,
    wrapped back at 180), S and V each normal with the real mean and sd."""
    hue = np.mod(look.tape_hue + look.tape_hue_sd * noise[:, 0], 180.0)
    sat = np.clip(look.tape_sat + look.tape_sat_sd * noise[:, 1], 0, 255)
    val = np.clip(look.tape_val + look.tape_val_sd * noise[:, 2], 0, 255)
    hsv = np.round(np.stack([hue, sat, val], axis=1)).astype(np.uint8)
    hsv[:, 0] = np.where(hsv[:, 0] >= 180, 0, hsv[:, 0])
    return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2BGR)[0]


def paint_tape(tex: FloorTexture, look, gains=(1.0, 1.0, 1.0), inplace: bool = False) -> np.ndarray:
    """A copy of ``tex.image`` (``inplace``: ``tex.image`` itself) whose floor is scaled by the BGR
    ``gains`` (a lens's white balance) and whose red tape is painted in ``look``'s colours (see
    :func:`tape_colours`)."""
    plain = tuple(gains) == (1.0, 1.0, 1.0)
    img = (tex.image if inplace else tex.image.copy()) if plain else cv2.LUT(tex.image, _gain_lut(gains))
    a = tex.tape_alpha[:, None]
    under = tex.tape_floor * np.asarray(gains, np.float32)
    img[tex.tape_idx] = np.clip(np.round(under * (1 - a) + tape_colours(tex.tape_noise, look) * a), 0, 255)
    return img


def _gain_lut(gains) -> np.ndarray:
    x = np.arange(256, dtype=np.float64)
    return np.clip(np.round(np.stack([x * g for g in gains], axis=1)), 0, 255).astype(np.uint8)[None]


def render_walls(perimeter: float, rng: np.random.Generator) -> np.ndarray:
    """The low band of the room's walls, unrolled: plain wall with a skirting, white cabinets,
    dark chair bases and dark gaps under desks -> (rows, cols, 3) uint8 (see ``FloorTexture.walls``)."""
    rows, cols = int(round(WALL_TOP / WALL_RES)), int(math.ceil(perimeter / WALL_RES))
    z = (WALL_TOP - (np.arange(rows) + 0.5) * WALL_RES)[:, None]  # height of each row, m
    img = np.empty((rows, cols, 3), np.float32)
    img[:] = WALL_BGR
    c = 0
    while c < cols:
        n = int(rng.uniform(0.3, 1.6) / WALL_RES)
        seg = img[:, c:c + n]
        kind = rng.choice(4, p=[0.35, 0.25, 0.25, 0.15])
        if kind == 0:    # plain wall, a darker skirting board
            seg[:] = np.asarray(WALL_BGR) + rng.uniform(0, 35)
            seg[(z < rng.uniform(0.05, 0.1))[:, 0]] = rng.uniform(45, 70)
        elif kind == 1:  # a white cabinet on a dark plinth, door seams
            seg[:] = np.array([8.0, 4.0, 0.0]) + rng.uniform(150, 205)
            seg[(z < rng.uniform(0.03, 0.07))[:, 0]] = rng.uniform(25, 45)
            for k in range(int(rng.uniform(0.4, 0.6) / WALL_RES), n, int(0.5 / WALL_RES)):
                seg[:, k:k + 1] *= 0.7
        elif kind == 2:  # office chairs: dark star bases with wheels, before a plain wall
            seg[:] = np.asarray(WALL_BGR) + rng.uniform(0, 30)
            for k in range(0, n, max(1, int(rng.uniform(0.5, 0.8) / WALL_RES))):
                leg = slice(k, k + int(0.45 / WALL_RES))
                seg[(z < 0.09)[:, 0] & (z > 0.03)[:, 0], leg] = rng.uniform(20, 40)  # legs
                seg[(z < 0.05)[:, 0], k:k + 5] = 25                                    # wheels
                mid = k + int(0.2 / WALL_RES)
                seg[:, mid:mid + 6] = rng.uniform(25, 45)                              # column
        else:            # the dark space under a desk
            seg[:] = rng.uniform(25, 55)
        c += n
    fade = np.clip((z - 0.2) / 0.1, 0, 1)[..., None]  # -> the plain wall above 0.3 m
    img = img * (1 - fade) + np.asarray(WALL_BGR, np.float32) * fade
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    return np.clip(img, 0, 255).astype(np.uint8)
