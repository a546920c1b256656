"""The ZED-like stereo camera: the floor texture warped into 640x360 views, with lighting.

Geometry (a pinhole per lens, chosen to match the authors' real frames):

- intrinsics ``FX = FY = 350`` px, ``CX = 320``, ``CY = 180`` at 640x360 (the ZED's ≈ 700 px at
  1280x720 halved, ≈ 85° horizontal field of view). Check: on a straight the real right lens
  shows the red line ≈ 95 px left of the left lens at the bottom row, as fx·0.12 m / 0.44 m
  predicts for a lens 0.22 m high;
- ``CAM_HEIGHT = 0.22`` m, ``CAM_PITCH = 0`` (level): the vanishing point of a straight sits at
  row ≈ 184 of the real frames, so the horizon is the crop's top row (180). The real lane
  (≈ 1 m between the border lines) and tape (≈ 5 cm) widths in the image fix the height;
- mounted ``CAM_X = 0.28`` m ahead of the rear axle, the lenses ``ZED_BASELINE / 2`` = 0.06 m
  left and right of the car's centre line (``LENS_Y``);
- the car's black bumper tube shows at the bottom of the left lens's view, right of centre,
  traced from the real left frames (the real right frames do not show it).

The room: the floor texture (lib.sim.texture) ends ≈ 1.2 m beyond the lanes, where walls with
furniture at their foot stand; the floor meets them 10-25 % down the 224x224 crop, as in the
real frames, and the glossy floor mirrors their foot.

``render`` fills the rows above the horizon with the plain upper wall, warps only the rows
below it (``cv2.warpPerspective`` with the inverse homography, ``INTER_LINEAR``, from a texture
pyramid: far rows read coarser levels so they do not shimmer), draws the walls' low band and
its mirror image (``cv2.remap``), darkens the far floor a little, adds ceiling-light
reflections, the bumper and sensor noise. Tone, colour cast and soft shadows of a
:class:`Lighting` are baked into a copy of the textures once per lighting (≈ 0.1-0.2 s), so a
frame costs a few small warps and saturating adds: ≈ 0.8 ms per lens under constant lighting
and ≈ 1.0 ms under varied lighting, on one core (cv2.setNumThreads(1)) of the shared 2-core
machine while other jobs ran.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import cv2
import numpy as np

from lib import config
from lib.sim.lighting import VARIED, Lighting  # noqa: F401 - re-exported (lib.sim.camera.Lighting)
from lib.sim.lighting import GLARE_CLASSES, GLARE_RANGE, glare_sprites, soft_shadows
from lib.sim.texture import FLOOR_BGR, floor_texture
from lib.sim.track import load_track

W, H = config.FRAME_W, config.FRAME_H
FX = 350.0
"""Focal length, px (horizontal)."""
FY = 350.0
"""Focal length, px (vertical)."""
CX = 320.0
"""Principal point column, px."""
CY = 180.0
"""Principal point row, px."""
CAM_HEIGHT = 0.22
"""Height of the lenses above the floor, m."""
CAM_PITCH = 0.0
"""Downward pitch of the optical axis, rad (the walls' drawing assumes a level camera)."""
CAM_X = 0.28
"""Lens position ahead of the rear axle, m."""
LENS_Y = {"left": config.ZED_BASELINE / 2, "right": -config.ZED_BASELINE / 2}
"""Lateral lens positions, m (+ = left of the car's centre line)."""
HORIZON_ROW = CY - FY * math.tan(CAM_PITCH)
"""Image row of the horizon, px."""
FIRST_FLOOR_ROW = int(math.floor(HORIZON_ROW)) + 1
"""First image row warped from the floor; the rows above show the wall."""
MIP_ROWS = (252, 231, 216, 205)
"""First rows drawn from texture levels 0, 1, 2, 3 (5, 10, 20, 40 mm/px); the rows above use
level 4 (80 mm/px): a pixel's floor footprint stays ≲ 3 texels, so the far floor does not
shimmer or break the far tapes into dashes (the price: far tapes fade, as in a real camera)."""
WALL_ROW0 = 165
"""First image row of the walls' textured low band; the rows above show the plain wall."""
REFLECT = 0.45
"""Strength of the glossy floor's mirror image of the walls' foot (fades with the height)."""
REFLECT_FADE = 0.1
"""Height over which that mirror image fades by a factor e, m."""
FAR_DARKEN = 14
"""Darkening of the far floor and walls, grey levels (0 within 0.9 m, all of it beyond 3 m):
the real frames' floor is darker towards the horizon, where it mirrors the room."""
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


_CONSTANT = Lighting.constant()


class StereoCamera:
    """Renders the left and right ZED views of ``track`` from the car's rear-axle pose.

    ``seed`` picks the floor texture's details and the default noise stream; ``bumper=False``
    leaves the car's bumper out. Per-lighting assets (tone, cast and shadows baked into the
    textures, noise bank, glare sprites) are cached for the last two lightings.
    """

    def __init__(self, track="paper", seed: int = 0, bumper: bool = True):
        self.track = load_track(track)
        self.seed = seed
        self.texture = floor_texture(self.track, seed)
        self._rng = config.make_rng(seed, "camera-noise")
        self._baked: OrderedDict = OrderedDict()
        self.r0 = FIRST_FLOOR_ROW
        self._a_cols = (np.arange(W) - CX) / FX
        # far-floor darkening per row (distance of the floor seen by each row)
        b = (np.arange(H) - CY) / FY
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = np.where(np.arange(H) >= self.r0, CAM_HEIGHT * (math.cos(CAM_PITCH) - b * math.sin(CAM_PITCH))
                            / (math.sin(CAM_PITCH) + b * math.cos(CAM_PITCH)), np.inf)
        dark = np.round(FAR_DARKEN * np.clip((dist - 0.9) / 2.1, 0, 1)).astype(np.uint8)
        self._far_stop = int(np.nonzero(dark)[0].max()) + 1  # rows below see the floor within 0.9 m
        self._far = np.ascontiguousarray(np.broadcast_to(dark[self.r0:self._far_stop, None, None],
                                                         (self._far_stop - self.r0, W, 3)))
        self._last = (None, None)  # the last lighting and its assets
        self._bumper = {lens: self._bumper_patch(lens) if bumper else None for lens in LENS_Y}
        # rows of the frame drawn from each pyramid level, with the level's pixel scaling and the
        # shift from the first floor row to the band's first row
        cuts = [self.r0] + [max(self.r0, min(H, r)) for r in MIP_ROWS[::-1]] + [H]
        self._bands = []
        for (a, b_), level in zip(zip(cuts[:-1], cuts[1:]), range(len(MIP_ROWS), -1, -1)):
            if b_ > a:
                k = 0.5 ** level
                S = np.array([[k, 0, 0.5 * k - 0.5], [0, k, 0.5 * k - 0.5], [0, 0, 1]])
                T = np.array([[1, 0, 0], [0, 1, a - self.r0], [0, 0, 1.0]])
                self._bands.append((a, b_, level, S, T))

    # --- geometry -------------------------------------------------------------------------
    @staticmethod
    def lens_pose(x: float, y: float, yaw: float, lens: str = "left") -> tuple[float, float]:
        """World (x, y) m of ``lens`` for the car's rear-axle pose (x, y, yaw)."""
        ly = LENS_Y[lens]
        c, s = math.cos(yaw), math.sin(yaw)
        return x + c * CAM_X - s * ly, y + s * CAM_X + c * ly

    @staticmethod
    def _axes(yaw: float):
        """Camera forward, right and image-down axes in world coordinates, each (3,)."""
        c, s, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(CAM_PITCH), math.sin(CAM_PITCH)
        return (np.array([c * cp, s * cp, -sp]), np.array([s, -c, 0.0]), np.array([-c * sp, -s * sp, -cp]))

    def project(self, X, Y, Z, x: float, y: float, yaw: float, lens: str = "left"):
        """World points (X, Y, Z) m -> pixel (u, v) and depth (m) along the optical axis."""
        cx_, cy_ = self.lens_pose(x, y, yaw, lens)
        f, r, d = self._axes(yaw)
        X, Y, Z = np.broadcast_arrays(np.asarray(X, float), np.asarray(Y, float), np.asarray(Z, float))
        V = np.stack([X - cx_, Y - cy_, Z - CAM_HEIGHT], axis=-1)
        z = V @ f
        return CX + FX * (V @ r) / z, CY + FY * (V @ d) / z, z

    def homography(self, x: float, y: float, yaw: float, lens: str = "left", row0: int | None = None) -> np.ndarray:
        """3x3 map from image pixels (u, v − row0, 1) to floor-texture pixels (col, row, 1)
        (for ``cv2.WARP_INVERSE_MAP``); ``row0`` defaults to the first floor row.

        A pixel's ray is D = f + a r + b d (a = (u − CX)/FX, b = (v − CY)/FY, f, r, d the camera
        axes); it meets the floor at lens + h D / w with w = −D_z = sin(pitch) + b cos(pitch).
        """
        row0 = self.r0 if row0 is None else row0
        px, py = self.lens_pose(x, y, yaw, lens)
        c, s, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(CAM_PITCH), math.sin(CAM_PITCH)
        a = np.array([1 / FX, 0.0, -CX / FX])
        b = np.array([0.0, 1 / FY, (row0 - CY) / FY])
        w = sp * np.array([0.0, 0.0, 1.0]) + cp * b
        dx = c * cp * np.array([0.0, 0.0, 1.0]) + s * a - c * sp * b   # D_x, D_y over (u, v', 1)
        dy = s * cp * np.array([0.0, 0.0, 1.0]) - c * a - s * sp * b
        tex = self.texture
        return np.stack([((px - tex.x0) * w + CAM_HEIGHT * dx) / tex.res,
                         ((tex.y1 - py) * w - CAM_HEIGHT * dy) / tex.res, w])

    def wall_hits(self, x: float, y: float, yaw: float, lens: str = "left"):
        """Per image column, where its ray meets the room's walls -> (forward distance t (W,) m,
        position along the unrolled walls p (W,) m), or None when the lens is outside the room."""
        px, py = self.lens_pose(x, y, yaw, lens)
        xa, ya, xb, yb = self.texture.room
        if not (xa < px < xb and ya < py < yb):
            return None
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = c + self._a_cols * s, s - self._a_cols * c  # horizontal ray per column (forward = 1)
        with np.errstate(divide="ignore"):
            tx = np.abs(np.where(dx > 0, xb, xa) - px) / np.abs(dx)
            ty = np.abs(np.where(dy > 0, yb, ya) - py) / np.abs(dy)
        t = np.minimum(tx, ty)
        hx, hy = px + t * dx, py + t * dy
        wx, wy = xb - xa, yb - ya
        p = np.where(tx < ty, np.where(dx > 0, wx + (hy - ya), 2 * wx + wy + (yb - hy)),
                     np.where(dy > 0, wx + wy + (xb - hx), hx - xa))
        return t, p

    def floor_end(self, x: float, y: float, yaw: float, lens: str = "left") -> np.ndarray:
        """Per image column, the row (float px) where the floor meets the walls, (W,)."""
        hits = self.wall_hits(x, y, yaw, lens)
        return np.full(W, HORIZON_ROW) if hits is None else CY + FY * CAM_HEIGHT / hits[0]

    # --- rendering ------------------------------------------------------------------------
    def render(self, x: float, y: float, yaw: float, lens: str = "left",
               lighting: Lighting | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
        """The ``lens`` view from rear-axle pose (x, y m, yaw rad) -> (360, 640, 3) uint8 BGR.

        ``rng`` drives the sensor noise of this frame (default: the camera's own seeded stream).
        """
        if lens not in LENS_Y:
            raise ValueError(f"lens must be 'left' or 'right', not {lens!r}")
        lighting = lighting or _CONSTANT
        assets = self._lit(lighting)
        frame = np.empty((H, W, 3), np.uint8)
        np.copyto(frame[:self.r0], assets["wall_block"])  # the plain wall, already darkened
        M = self.homography(x, y, yaw, lens)
        for a, b, level, S, T in self._bands:
            cv2.warpPerspective(assets["pyramid"][level], S @ M @ T, (W, b - a), dst=frame[a:b],
                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=assets["wall"])
        hits = self.wall_hits(x, y, yaw, lens)
        if hits is not None:
            self._walls(frame, *hits, assets)
        cv2.subtract(frame[self.r0:self._far_stop], self._far, dst=frame[self.r0:self._far_stop])
        if assets["glare"] is not None:
            self._glare(frame, x, y, yaw, lens, lighting, assets["glare"])
        patch = self._bumper[lens]
        if patch is not None:
            r, c, m = patch
            roi = frame[r, c]
            cv2.blendLinear(roi, assets["bumper"][lens], 1.0 - m, m, dst=roi)
        if assets["noise"] is not None:
            k, bank = assets["noise"]
            dy, dx = (int(v) for v in (rng or self._rng).integers(0, 32, 2))
            cv2.subtract(frame, (k, k, k, 0), dst=frame)
            cv2.add(frame, bank[dy:dy + H, dx:dx + W], dst=frame)
        return frame

    def render_stereo(self, x: float, y: float, yaw: float, lighting: Lighting | None = None,
                      rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both views (left, right) from one pose, each (360, 640, 3) uint8."""
        return (self.render(x, y, yaw, "left", lighting, rng),
                self.render(x, y, yaw, "right", lighting, rng))

    # --- parts ----------------------------------------------------------------------------
    def _walls(self, frame: np.ndarray, t: np.ndarray, p: np.ndarray, assets: dict) -> None:
        """The walls' low band (rows WALL_ROW0 .. where the floor ends) and its mirror image in
        the floor below, from the unrolled wall texture (per column: distance t, position p)."""
        res, top = self.texture.res_walls, self.texture.wall_top
        t_min = float(t.min())
        tr = (t / res).astype(np.float32)[None, :]
        px = (p / res - 0.5).astype(np.float32)[None, :]
        r1 = min(H, max(self.r0, int(math.ceil(CY + FY * CAM_HEIGHT / t_min)) + 2))
        if WALL_ROW0 < self.r0:
            b = (np.arange(WALL_ROW0, r1, dtype=np.float32)[:, None] - CY) / FY
            map_y = ((top - CAM_HEIGHT) / res - 0.5) + b * tr  # the wall at height h - b t
            # nearest texel: the wall texture is smooth, and this is 4x faster than bilinear
            band = cv2.remap(assets["walls"], np.repeat(px, len(b), axis=0), map_y, cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_REPLICATE)
            cv2.subtract(band[:self.r0 - WALL_ROW0], (FAR_DARKEN,) * 3 + (0,), dst=frame[WALL_ROW0:self.r0])
            if r1 > self.r0:  # below it, wall only where the floor has ended
                below = (np.arange(self.r0, r1)[:, None] < (CY + FY * CAM_HEIGHT / t)[None, :]).view(np.uint8)
                cv2.copyTo(band[self.r0 - WALL_ROW0:], below, frame[self.r0:r1])
        # the mirror image: height z below the floor shows at row CY + FY (h + z) / t; it is
        # blurred, so it is drawn at a quarter of the width and half the height, then stretched
        ra = max(self.r0, int(CY + FY * CAM_HEIGHT / float(t.max())))
        rb = min(H, int(math.ceil(CY + FY * (CAM_HEIGHT + 2.5 * REFLECT_FADE) / t_min)))
        if rb > ra + 2:
            b = (np.arange(ra, rb, 2, dtype=np.float32)[:, None] + 0.5 - CY) / FY
            map_y = ((top + CAM_HEIGHT) / res - 0.5) - b * tr[:, ::4]
            map_x = np.repeat(px[:, ::4], len(b), axis=0)
            m = cv2.remap(assets["mirror"], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=(128, 128, 128))
            m = cv2.resize(m, (W, rb - ra), interpolation=cv2.INTER_LINEAR)
            cv2.addWeighted(frame[ra:rb], 1.0, m, 1.0, -128.0, dst=frame[ra:rb])  # m holds 128 + change

    def _glare(self, frame: np.ndarray, x: float, y: float, yaw: float, lens: str, L: Lighting,
               glare) -> None:
        """Add the floor's mirror images of the ceiling lights near the lens (a world-fixed lattice)."""
        sprites, (I, J) = glare
        px, py = self.lens_pose(x, y, yaw, lens)
        sp, (ox, oy) = L.glare_spacing, L.glare_offset
        ca, sa = math.cos(L.glare_angle), math.sin(L.glare_angle)
        i = I + round(((px - ox) * ca + (py - oy) * sa) / sp)  # lattice around the lens
        j = J + round((-(px - ox) * sa + (py - oy) * ca) / sp)
        rx, ry = ox + sp * (i * ca - j * sa) - px, oy + sp * (i * sa + j * ca) - py
        d2 = rx * rx + ry * ry
        keep = (d2 > GLARE_RANGE[0] ** 2) & (d2 < GLARE_RANGE[1] ** 2)
        rx, ry, dz = rx[keep], ry[keep], -L.ceiling - CAM_HEIGHT  # to the light's mirror image
        f, r, d = self._axes(yaw)
        z = rx * f[0] + ry * f[1] + dz * f[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = CX + FX * (rx * r[0] + ry * r[1]) / z
            v = CY + FY * (rx * d[0] + ry * d[1] + dz * d[2]) / z
        vis = (z > 1.0) & (u > -30) & (u < W + 30) & (v > self.r0) & (v < H + 5)
        if not vis.any():
            return
        lo, hi = math.log(GLARE_RANGE[0]), math.log(GLARE_RANGE[1])
        cls = np.clip(((np.log(z[vis]) - lo) * (GLARE_CLASSES / (hi - lo))).astype(int), 0, GLARE_CLASSES - 1)
        for uu, vv, kk in zip(np.round(u[vis]).astype(int).tolist(), np.round(v[vis]).astype(int).tolist(),
                              cls.tolist()):
            spr, (oyy, oxx) = sprites[kk]
            r0, c0 = vv - oyy, uu - oxx
            a0, b0 = max(r0, self.r0), max(c0, 0)
            a1, b1 = min(r0 + spr.shape[0], H), min(c0 + spr.shape[1], W)
            if a0 < a1 and b0 < b1:
                dst = frame[a0:a1, b0:b1]
                cv2.add(dst, spr[a0 - r0:a1 - r0, b0 - c0:b1 - c0], dst=dst)

    @staticmethod
    def _bumper_patch(lens: str):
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

    def _bumper_colour(self, lens: str) -> np.ndarray | None:
        """The bumper's unlit colour image over its patch: dark tube, a dull highlight on top."""
        patch = self._bumper[lens]
        if patch is None:
            return None
        r, c, m = patch
        colour = np.empty(m.shape + (3,), np.uint8)
        colour[:] = BUMPER_BGR
        for top in BUMPER_TOP[lens]:
            pts = np.asarray(top, np.int32) - [c.start, r.start - 2]
            cv2.polylines(colour, [pts], False, tuple(v + 30 for v in BUMPER_BGR), 2, cv2.LINE_AA)
        return colour

    def _lit(self, lighting: Lighting) -> dict:
        """Per-lighting assets: the lit texture pyramid, walls and their mirror image, the wall
        colour, bumper colours, a noise bank and glare sprites (cached, last two lightings)."""
        if lighting is self._last[0]:
            return self._last[1]
        if lighting in self._baked:
            self._baked.move_to_end(lighting)
            self._last = (lighting, self._baked[lighting])
            return self._last[1]
        lut = lighting.lut()
        identity = lighting == _CONSTANT
        img = self.texture.image
        if lighting.shadows > 0:
            shade = soft_shadows(self.texture, lighting.shadows, lighting.shadow_seed)
            img = np.empty_like(img)
            for ch in range(3):
                img[..., ch] = self.texture.image[..., ch] * shade
        if not identity:
            img = cv2.LUT(img, lut)
        pyramid = [img]
        for _ in MIP_ROWS:
            pyramid.append(cv2.resize(pyramid[-1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
        wall = tuple(int(v) for v in cv2.LUT(np.array([[self.texture.wall]], np.uint8), lut)[0, 0])
        block = np.empty((self.r0, W, 3), np.uint8)
        block[:] = tuple(max(0, v - FAR_DARKEN) for v in wall)
        walls = self.texture.walls if identity else cv2.LUT(self.texture.walls, lut)
        # the floor's mirror image of the walls: the signed difference to the lit floor (+128),
        # weighted by a fade with the mirrored height
        res, top = self.texture.res_walls, self.texture.wall_top
        z = top - (np.arange(walls.shape[0]) + 0.5) * res
        alpha = (REFLECT * np.exp(-np.maximum(z, 0) / REFLECT_FADE)).astype(np.float32)[:, None, None]
        floor = cv2.LUT(np.array([[FLOOR_BGR]], np.uint8), lut)[0, 0].astype(np.float32)
        diff = cv2.GaussianBlur((walls.astype(np.float32) - floor) * alpha, (0, 0), 2.0)
        assets = {"pyramid": pyramid, "wall": wall, "wall_block": block, "walls": walls,
                  "mirror": np.clip(np.round(diff) + 128, 0, 255).astype(np.uint8),
                  "bumper": {lens: None if self._bumper[lens] is None else cv2.LUT(self._bumper_colour(lens), lut)
                             for lens in LENS_Y},
                  "noise": None, "glare": None}
        if lighting.glare > 0:
            n = int(math.ceil(GLARE_RANGE[1] / lighting.glare_spacing))
            I, J = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1))
            assets["glare"] = (glare_sprites(lighting, FX, CAM_HEIGHT), (I.ravel(), J.ravel()))
        if lighting.noise > 0:
            k = int(math.ceil(3 * lighting.noise))
            bank = config.make_rng(self.seed, "noise-bank", lighting.shadow_seed).normal(
                k, lighting.noise, (H + 32, W + 32, 1))  # grey (luma) noise: it keeps the hue
            assets["noise"] = (k, np.repeat(np.clip(np.round(bank), 0, 2 * k).astype(np.uint8), 3, axis=2))
        self._baked[lighting] = assets
        while len(self._baked) > 2:
            self._baked.popitem(last=False)
        self._last = (lighting, assets)
        return assets


_CAMERAS: dict = {}


def camera_for(track, texture_seed: int = 0) -> StereoCamera:
    """A StereoCamera for ``track``, built once per track geometry (its floor texture is costly);
    the last four are kept."""
    trk = load_track(track)
    key = (trk.key, texture_seed)
    if key not in _CAMERAS:
        if len(_CAMERAS) >= 4:
            _CAMERAS.pop(next(iter(_CAMERAS)))
        _CAMERAS[key] = StereoCamera(trk, seed=texture_seed)
    return _CAMERAS[key]


def camera_views(track: str = "paper", s_frac: float = 0.0, lighting: str = "constant",
                 seed: int = 0) -> dict:
    """The left and right ZED frames, (360, 640, 3) uint8, of a car sitting on the line at s_frac.

    The frames a fresh ``StereoCamera(track, seed=seed)`` would render (its noise stream starts
    anew on every call), from the cached camera of :func:`camera_for`.
    """
    trk = load_track(track)
    cam = camera_for(trk, texture_seed=seed)
    x, y, yaw = trk.pose(s_frac * trk.length)
    light = Lighting.constant() if lighting == "constant" else Lighting.sample(
        config.make_rng(seed, "lighting"))
    rng = config.make_rng(seed, "camera-noise")   # a fresh camera's own stream
    return {lens: cam.render(x, y, yaw, lens=lens, lighting=light, rng=rng) for lens in ("left", "right")}
