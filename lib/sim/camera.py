"""The ZED-like stereo camera: the floor texture warped into 640x360 views, with lighting.

Geometry (a pinhole per lens, from the calibration ``lib/sim/calibration.json`` fitted on the
authors' two training folders, :mod:`lib.sim.calib`; ``StereoCamera(geometry=...)`` overrides it):

- ``CAM_HEIGHT`` ≈ 0.234 m (the stereo fit of the red tape, the ZED baseline as scale anchor);
- focal length ``FX = FY = 350`` px, ``CX = 320`` at 640x360: a prior (the ZED's ≈ 700 px at
  1280x720 halved, ≈ 85° horizontal field of view); floor lines cannot identify it;
- the left lens level (principal point row ``CY`` = 180: its horizon is the crop's top row,
  as the real border lines' vanishing points say); the right lens's horizon ≈ 20.7 px lower
  (``CY_LENS["right"]``, the difference of the real lenses' border vanishing rows), so the right
  view shows more wall, as the real right frames do. ``CAM_PITCH`` (common) is 0;
- mounted ``CAM_X = 0.28`` m ahead of the rear axle, the lenses ``ZED_BASELINE / 2`` = 0.06 m
  left and right of the car's centre line (``LENS_Y``);
- the car's black bumper tube at the bottom of the left lens's view (lib.sim.bumper).

Appearance per lens from the calibration (:mod:`lib.sim.calib`): the floor texture's red tape
is painted per lens from that lens's real tape HSV distribution (patchy, ≈ 8 cm patches); the
right lens's floor gets its real white balance (gains = right / left real floor BGR: darker,
a faint green cast). Both lenses' textures are baked once per lighting with its tone curve.
The glossy tape mirrors the grey room, the more the flatter it is seen (lib.sim.sheen: Schlick's
Fresnel share, fitted per lens): the far tape pales and brightens as the real one does. The
texture pyramid carries the tape's coverage as a fourth channel, so the warp gives each frame
pixel its tape share, and only those pixels are mixed.

The room: the floor texture (lib.sim.texture) ends ≈ 1.2 m beyond the lanes, where walls with
furniture at their foot stand; the floor meets them 10-25 % down the 224x224 crop, as in the
real frames, and the glossy floor mirrors their foot (the walls' drawing assumes a level camera).

``render`` fills the rows above the horizon with the plain upper wall, warps only the rows
below it (``cv2.warpPerspective`` with the inverse homography, ``INTER_LINEAR``, from a texture
pyramid: far rows read coarser levels so they do not shimmer), draws the walls' low band and
its mirror image (``cv2.remap``), darkens the far floor a little, mixes the tape with the grey
it mirrors (its sheen, after the darkening: the fitted grey is what the real tape shows), adds the floor's reflections
of the room's lights and windows, the bumper, the motion blur of ``speed`` (a vertical box blur
of the lower rows over ``EXPOSURE_S``) and sensor noise. :func:`jpeg_roundtrip` gives the
recorder's JPEG artefacts (quality from the calibration); ``render`` does not apply it, since
the authors' controller saw the live frames and only the recorded files were JPEG.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import cv2
import numpy as np

from lib import config
from lib.sim.lighting import VARIED, Lighting  # noqa: F401 - re-exported (lib.sim.camera.Lighting)
from lib.sim.bumper import BUMPER_BGR, BUMPER_THICK, BUMPER_TOP, bumper_colour, bumper_patch  # noqa: F401
from lib.sim.calib import Calibration, CameraGeometry, lens_gains, load_calibration
from lib.sim.lighting import GLARE_RANGE, draw_glare, glare_sprites, soft_shadows
from lib.sim.sheen import apply_sheen, row_weights
from lib.sim.texture import FLOOR_BGR, floor_texture, paint_tape
from lib.sim.track import load_track

W, H = config.FRAME_W, config.FRAME_H
CALIBRATION = load_calibration()
"""The renderer's calibration (lib/sim/calibration.json)."""
GEOMETRY: CameraGeometry = CALIBRATION.geometry
"""The default camera geometry."""
FX = GEOMETRY.fx
"""Focal length, px (horizontal): a prior, not identifiable from the real frames."""
FY = GEOMETRY.fy
"""Focal length, px (vertical)."""
CX = GEOMETRY.cx
"""Principal point column, px."""
CY = GEOMETRY.cy_left
"""Principal point row of the left lens (level), px."""
CAM_HEIGHT = GEOMETRY.height
"""Height of the lenses above the floor, m (fitted)."""
CAM_PITCH = GEOMETRY.pitch
"""Downward pitch of the optical axes, rad (the walls' drawing assumes a level camera)."""
CAM_X = 0.28
"""Lens position ahead of the rear axle, m."""
LENS_Y = {"left": config.ZED_BASELINE / 2, "right": -config.ZED_BASELINE / 2}
"""Lateral lens positions, m (+ = left of the car's centre line)."""
CY_LENS = {lens: GEOMETRY.cy(lens) for lens in LENS_Y}
"""Principal point row per lens, px."""
HORIZON_ROW = {lens: GEOMETRY.horizon_row(lens) for lens in LENS_Y}
"""Image row of the horizon per lens, px."""
FIRST_FLOOR_ROW = {lens: int(math.floor(v)) + 1 for lens, v in HORIZON_ROW.items()}
"""First image row warped from the floor per lens; the rows above show the wall."""
EXPOSURE_S = 0.008
"""Exposure time of the motion blur, s: a prior (the real blur, a 2.6 px FWHM offset in the fit,
mixes focus, JPEG and motion)."""
NOISE_ROW0 = config.REAL_CROP_ROWS[0]
"""First row with sensor noise (the rows above are not in the real data's crop)."""
BLUR_BANDS = 4
"""Row bands of the motion blur below the horizon (one box length each)."""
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

_CONSTANT = Lighting.constant()


def jpeg_roundtrip(frame: np.ndarray, quality: int | None = None) -> np.ndarray:
    """``frame`` through a JPEG encode/decode at ``quality`` (default: the recorder's, from the
    calibration: the real files' quantisation tables say ≈ 85)."""
    q = CALIBRATION.jpeg_quality if quality is None else int(quality)
    ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, q])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


class StereoCamera:
    """Renders the left and right ZED views of ``track`` from the car's rear-axle pose.

    ``seed`` picks the floor texture's details and the default noise stream; ``bumper=False``
    leaves the car's bumper out; ``geometry`` (a :class:`~lib.sim.calib.CameraGeometry`,
    default the calibration's) sets height, focal length, principal point rows and pitch;
    ``calibration`` (a :class:`~lib.sim.calib.Calibration`, default the file's) the lenses' tape
    colours, white balance and sheen.
    Per-lighting assets (tone, cast and shadows baked into the textures, noise bank, glare
    sprites) are cached for the last two lightings.
    """

    def __init__(self, track="paper", seed: int = 0, bumper: bool = True, geometry: CameraGeometry | None = None,
                 calibration: Calibration | None = None):
        self.track = load_track(track)
        self.calibration = calibration or CALIBRATION
        self.seed = seed
        self.geometry = g = geometry or self.calibration.geometry
        self.height, self.fx, self.fy, self.cx, self.pitch = g.height, g.fx, g.fy, g.cx, g.pitch
        self.texture = floor_texture(self.track, seed)
        self._rng = config.make_rng(seed, "camera-noise")
        self._baked: OrderedDict = OrderedDict()
        self._a_cols = (np.arange(W) - self.cx) / self.fx
        self._view = {lens: self._lens_view(lens) for lens in LENS_Y}
        self.r0 = self._view["left"]["r0"]
        self._last = (None, None)  # the last lighting and its assets
        self._bumper = {lens: bumper_patch(lens) if bumper else None for lens in LENS_Y}
        # the texture's image holds the left lens's tape in the file's colours
        self._lens_tex = {"left": self.texture.image} if calibration is None else {}
        tex = self.texture
        self._coverage = np.zeros(tex.image.shape[:2], np.uint8)   # the red tape's share per texel
        self._coverage[tex.tape_idx] = np.round(tex.tape_alpha * 255).astype(np.uint8)
        self._buf = np.empty((H, W, 4), np.uint8)   # the warped floor: BGR + tape coverage

    def _lens_view(self, lens: str) -> dict:
        """Per-lens rendering constants: first floor row, far darkening, pyramid bands, blur bands."""
        g, cy = self.geometry, self.geometry.cy(lens)
        r0 = int(math.floor(g.horizon_row(lens))) + 1
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        b = (np.arange(H) - cy) / self.fy
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = np.where(np.arange(H) >= r0, self.height * (cp - b * sp) / (sp + b * cp), np.inf)
        dark = np.round(FAR_DARKEN * np.clip((dist - 0.9) / 2.1, 0, 1)).astype(np.uint8)
        far_stop = int(np.nonzero(dark)[0].max()) + 1 if dark.any() else r0  # rows below: within 0.9 m
        far = np.ascontiguousarray(np.broadcast_to(dark[r0:far_stop, None, None], (max(0, far_stop - r0), W, 3)))
        # rows of the frame drawn from each pyramid level (the level cuts move with the horizon),
        # with the level's pixel scaling and the shift from the first floor row to the band's row
        shift = g.horizon_row(lens) - CY
        cuts = [r0] + [max(r0, min(H, int(round(r + shift)))) for r in MIP_ROWS[::-1]] + [H]
        bands = []
        for (a, b_), level in zip(zip(cuts[:-1], cuts[1:]), range(len(MIP_ROWS), -1, -1)):
            if b_ > a:
                k = 0.5 ** level
                S = np.array([[k, 0, 0.5 * k - 0.5], [0, k, 0.5 * k - 0.5], [0, 0, 1]])
                T = np.array([[1, 0, 0], [0, 1, a - r0], [0, 0, 1.0]])
                bands.append((a, b_, level, S, T))
        # motion blur bands: image speed of a floor row at 1 m/s, v' = (v - cy)^2 / (fy h) px/s
        edges = np.linspace(max(r0, int(cy + 0.35 * (H - cy))), H, BLUR_BANDS + 1).astype(int)
        mid = 0.5 * (edges[:-1] + edges[1:]) - cy
        blur = [(int(a), int(b_), float(m * m / (self.fy * self.height))) for a, b_, m in zip(edges[:-1], edges[1:], mid)]
        look = self.calibration.look[lens]
        sheen = (row_weights(H - r0, r0, look.sheen_k, g.horizon_row(lens), self.fy)
                 if look.sheen_k > 0 else None)
        return {"cy": cy, "r0": r0, "far": far, "far_stop": far_stop, "bands": bands, "blur": blur,
                "wall_row0": int(round(WALL_ROW0 + cy - CY)), "sheen": sheen}

    # --- geometry -------------------------------------------------------------------------
    @staticmethod
    def lens_pose(x: float, y: float, yaw: float, lens: str = "left") -> tuple[float, float]:
        """World (x, y) m of ``lens`` for the car's rear-axle pose (x, y, yaw)."""
        ly = LENS_Y[lens]
        c, s = math.cos(yaw), math.sin(yaw)
        return x + c * CAM_X - s * ly, y + s * CAM_X + c * ly

    def _axes(self, yaw: float):
        """Camera forward, right and image-down axes in world coordinates, each (3,)."""
        c, s, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(self.pitch), math.sin(self.pitch)
        return (np.array([c * cp, s * cp, -sp]), np.array([s, -c, 0.0]), np.array([-c * sp, -s * sp, -cp]))

    def project(self, X, Y, Z, x: float, y: float, yaw: float, lens: str = "left"):
        """World points (X, Y, Z) m -> pixel (u, v) and depth (m) along the optical axis."""
        cx_, cy_ = self.lens_pose(x, y, yaw, lens)
        f, r, d = self._axes(yaw)
        X, Y, Z = np.broadcast_arrays(np.asarray(X, float), np.asarray(Y, float), np.asarray(Z, float))
        V = np.stack([X - cx_, Y - cy_, Z - self.height], axis=-1)
        z = V @ f
        return self.cx + self.fx * (V @ r) / z, self._view[lens]["cy"] + self.fy * (V @ d) / z, z

    def homography(self, x: float, y: float, yaw: float, lens: str = "left", row0: int | None = None) -> np.ndarray:
        """3x3 map from image pixels (u, v − row0, 1) to floor-texture pixels (col, row, 1)
        (for ``cv2.WARP_INVERSE_MAP``); ``row0`` defaults to the lens's first floor row.

        A pixel's ray is D = f + a r + b d (a = (u − cx)/fx, b = (v − cy)/fy, f, r, d the camera
        axes); it meets the floor at lens + h D / w with w = −D_z = sin(pitch) + b cos(pitch).
        """
        view = self._view[lens]
        row0 = view["r0"] if row0 is None else row0
        px, py = self.lens_pose(x, y, yaw, lens)
        c, s, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(self.pitch), math.sin(self.pitch)
        a = np.array([1 / self.fx, 0.0, -self.cx / self.fx])
        b = np.array([0.0, 1 / self.fy, (row0 - view["cy"]) / self.fy])
        w = sp * np.array([0.0, 0.0, 1.0]) + cp * b
        dx = c * cp * np.array([0.0, 0.0, 1.0]) + s * a - c * sp * b   # D_x, D_y over (u, v', 1)
        dy = s * cp * np.array([0.0, 0.0, 1.0]) - c * a - s * sp * b
        tex, h = self.texture, self.height
        return np.stack([((px - tex.x0) * w + h * dx) / tex.res, ((tex.y1 - py) * w - h * dy) / tex.res, w])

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
        cy = self._view[lens]["cy"]
        return np.full(W, self.geometry.horizon_row(lens)) if hits is None else cy + self.fy * self.height / hits[0]

    # --- rendering ------------------------------------------------------------------------
    def render(self, x: float, y: float, yaw: float, lens: str = "left", lighting: Lighting | None = None,
               rng: np.random.Generator | None = None, speed: float = 0.0) -> np.ndarray:
        """The ``lens`` view from rear-axle pose (x, y m, yaw rad) -> (360, 640, 3) uint8 BGR.

        ``rng`` drives the sensor noise of this frame (default: the camera's own seeded stream);
        ``speed`` (m/s) the motion blur of the lower rows (0: none).
        """
        if lens not in LENS_Y:
            raise ValueError(f"lens must be 'left' or 'right', not {lens!r}")
        lighting = lighting or _CONSTANT
        assets = self._lit(lighting)
        view = self._view[lens]
        r0, fs = view["r0"], view["far_stop"]
        frame = np.empty((H, W, 3), np.uint8)
        np.copyto(frame[:r0], assets["wall_block"][:r0])  # the plain wall, already darkened
        M = self.homography(x, y, yaw, lens)
        pyramid = self._pyramid(assets, lens)
        buf = self._buf   # BGR + the tape's coverage (4 channels warp faster than 3)
        for a, b, level, S, T in view["bands"]:
            cv2.warpPerspective(pyramid[level], S @ M @ T, (W, b - a), dst=buf[a:b],
                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(*assets["wall"], 0))
        cv2.cvtColor(buf[r0:], cv2.COLOR_BGRA2BGR, dst=frame[r0:])
        hits = self.wall_hits(x, y, yaw, lens)
        if hits is not None:
            self._walls(frame, *hits, assets, view)
        if fs > r0:
            cv2.subtract(frame[r0:fs], view["far"], dst=frame[r0:fs])
        if view["sheen"] is not None:   # the glossy tape mirrors the room, more the farther it is
            apply_sheen(frame, cv2.extractChannel(buf[r0:], 3), r0, view["sheen"], assets["sheen_g"][lens])
        if assets["glare"] is not None:
            draw_glare(frame, self, x, y, yaw, lens, lighting, assets["glare"])
        patch = self._bumper[lens]
        if patch is not None:
            r, c, m = patch
            roi = frame[r, c]
            cv2.blendLinear(roi, assets["bumper"][lens], 1.0 - m, m, dst=roi)
        if speed > 0:
            for a, b, rate in view["blur"]:
                ky = int(round(rate * speed * EXPOSURE_S))
                kx = int(round(rate * speed * EXPOSURE_S * 0.25 * W / max(b - view["cy"], 1.0)))
                if ky >= 2 or kx >= 2:
                    cv2.blur(frame[a:b], (max(1, kx), max(1, ky)), dst=frame[a:b])
        if assets["noise"] is not None:   # on the rows the real data kept (180:360): half the cost
            k, bank = assets["noise"]
            dy, dx = (int(v) for v in (rng or self._rng).integers(0, 32, 2))
            low = frame[NOISE_ROW0:]
            cv2.subtract(low, (k, k, k, 0), dst=low)
            cv2.add(low, bank[dy:dy + H - NOISE_ROW0, dx:dx + W], dst=low)
        return frame

    def render_stereo(self, x: float, y: float, yaw: float, lighting: Lighting | None = None,
                      rng: np.random.Generator | None = None, speed: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Both views (left, right) from one pose, each (360, 640, 3) uint8."""
        return (self.render(x, y, yaw, "left", lighting, rng, speed),
                self.render(x, y, yaw, "right", lighting, rng, speed))

    # --- parts ----------------------------------------------------------------------------
    def _walls(self, frame: np.ndarray, t: np.ndarray, p: np.ndarray, assets: dict, view: dict) -> None:
        """The walls' low band (rows from the lens's wall_row0 to where the floor ends) and its
        mirror image in the floor below, from the unrolled wall texture (per column: distance
        t, position p)."""
        res, top = self.texture.res_walls, self.texture.wall_top
        cy, r0, row0, h, fy = view["cy"], view["r0"], view["wall_row0"], self.height, self.fy
        t_min = float(t.min())
        tr = (t / res).astype(np.float32)[None, :]
        px = (p / res - 0.5).astype(np.float32)[None, :]
        r1 = min(H, max(r0, int(math.ceil(cy + fy * h / t_min)) + 2))
        if row0 < r0:
            b = (np.arange(row0, r1, dtype=np.float32)[:, None] - cy) / fy
            map_y = ((top - h) / res - 0.5) + b * tr  # the wall at height h - b t
            # nearest texel: the wall texture is smooth, and this is 4x faster than bilinear
            band = cv2.remap(assets["walls"], np.repeat(px, len(b), axis=0), map_y, cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_REPLICATE)
            cv2.subtract(band[:r0 - row0], (FAR_DARKEN,) * 3 + (0,), dst=frame[row0:r0])
            if r1 > r0:  # below it, wall only where the floor has ended
                below = (np.arange(r0, r1)[:, None] < (cy + fy * h / t)[None, :]).view(np.uint8)
                cv2.copyTo(band[r0 - row0:], below, frame[r0:r1])
        # the mirror image: height z below the floor shows at row cy + fy (h + z) / t; it is
        # blurred, so it is drawn at a quarter of the width and half the height, then stretched
        ra = max(r0, int(cy + fy * h / float(t.max())))
        rb = min(H, int(math.ceil(cy + fy * (h + 2.5 * REFLECT_FADE) / t_min)))
        if rb > ra + 2:
            b = (np.arange(ra, rb, 2, dtype=np.float32)[:, None] + 0.5 - cy) / fy
            map_y = ((top + h) / res - 0.5) - b * tr[:, ::4]
            map_x = np.repeat(px[:, ::4], len(b), axis=0)
            m = cv2.remap(assets["mirror"], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=(128, 128, 128))
            m = cv2.resize(m, (W, rb - ra), interpolation=cv2.INTER_LINEAR)
            cv2.addWeighted(frame[ra:rb], 1.0, m, 1.0, -128.0, dst=frame[ra:rb])  # m holds 128 + change

    def _pyramid(self, assets: dict, lens: str) -> list:
        """The lit texture pyramid of ``lens`` under ``assets``'s lighting (built on first use)."""
        pyr, L = assets["pyramid"], assets["lighting"]
        if lens not in pyr:
            # the lens's tape colours and white balance (the right lens's copy is not kept: memory)
            img, own = self._lens_tex.get(lens), False
            if img is None:
                img, own = paint_tape(self.texture, self.calibration.look[lens], lens_gains(lens, self.calibration)), True
            if L.shadows > 0:
                shade = soft_shadows(self.texture, L.shadows, L.shadow_seed)
                img, own = (img if own else img.copy()), True
                for ch in range(3):
                    img[..., ch] = img[..., ch] * shade
            if L != _CONSTANT:
                img = cv2.LUT(img, assets["lut"], dst=img if own else None)
            levels = [np.dstack([img, self._coverage])]   # BGR + the tape's coverage
            for _ in MIP_ROWS:
                levels.append(cv2.resize(levels[-1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
            pyr[lens] = levels
        return pyr[lens]

    def _lit(self, lighting: Lighting) -> dict:
        """Per-lighting assets: the lit texture pyramids (per lens, on first use), walls and their
        mirror image, the wall colour, bumper colours, a noise bank and glare sprites (cached,
        last two lightings)."""
        if lighting is self._last[0]:
            return self._last[1]
        if lighting in self._baked:
            self._baked.move_to_end(lighting)
            self._last = (lighting, self._baked[lighting])
            return self._last[1]
        for old in self._baked.values():   # memory: only the newest lighting keeps a right-lens pyramid
            old["pyramid"].pop("right", None)
        lut = lighting.lut()
        identity = (lut[0] == np.arange(256)[:, None]).all()
        wall = tuple(int(v) for v in cv2.LUT(np.array([[self.texture.wall]], np.uint8), lut)[0, 0])
        block = np.empty((max(v["r0"] for v in self._view.values()), W, 3), np.uint8)
        block[:] = tuple(max(0, v - FAR_DARKEN) for v in wall)
        walls = self.texture.walls if identity else cv2.LUT(self.texture.walls, lut)
        # the floor's mirror image of the walls: the signed difference to the lit floor (+128),
        # weighted by a fade with the mirrored height
        res, top = self.texture.res_walls, self.texture.wall_top
        z = top - (np.arange(walls.shape[0]) + 0.5) * res
        alpha = (REFLECT * np.exp(-np.maximum(z, 0) / REFLECT_FADE)).astype(np.float32)[:, None, None]
        floor = cv2.LUT(np.array([[FLOOR_BGR]], np.uint8), lut)[0, 0].astype(np.float32)
        diff = cv2.GaussianBlur((walls.astype(np.float32) - floor) * alpha, (0, 0), 2.0)
        assets = {"lighting": lighting, "lut": lut, "pyramid": {}, "wall": wall, "wall_block": block,
                  "walls": walls, "mirror": np.clip(np.round(diff) + 128, 0, 255).astype(np.uint8),
                  "bumper": {lens: None if self._bumper[lens] is None else cv2.LUT(bumper_colour(self._bumper[lens], lens), lut)
                             for lens in LENS_Y},
                  "noise": None, "glare": None,
                  "sheen_g": {lens: tuple(int(v) for v in cv2.LUT(np.full((1, 1, 3), round(self.calibration.look[lens].sheen_g),
                                                                          np.uint8), lut)[0, 0])
                              for lens in LENS_Y}}
        if lighting.glare > 0:
            n = int(math.ceil(GLARE_RANGE[1] / lighting.glare_spacing))
            I, J = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1))
            assets["glare"] = (glare_sprites(lighting, self.fx, self.height), (I.ravel(), J.ravel()))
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
