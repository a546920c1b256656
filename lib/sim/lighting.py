"""The lighting of a run: tone curve, colour cast, ceiling-light glare, soft shadows, noise.

:class:`Lighting` describes one run's lighting (``Lighting.constant()`` or
``Lighting.sample(rng)`` within :data:`VARIED`); :func:`soft_shadows` and :func:`glare_sprites`
build the per-lighting assets the camera (:mod:`lib.sim.camera`) bakes once per lighting.
"""
from __future__ import annotations

import json

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from lib import config
from lib.sim.calib import PATH

LIGHT_SIZE = (1.6, 2.0)
"""Width and depth of a window or light panel whose floor reflection is drawn, m: few,
large, elongated reflections (the real glare: 2-3 blobs in a third to a half of the frames, the
largest ≈ 1000 crop px), not many small dots."""
PANES = 3
"""Panes per reflected window / light (their frames split one reflection into a few blobs)."""
GLARE_RANGE = (6.0, 20.0)
"""Distances of the lights whose floor reflections are drawn, m (nearer ones fall below the
frame, farther ones are tiny)."""
GLARE_CLASSES = 16
"""Pre-rendered reflection sprites per lighting (log-spaced distances over GLARE_RANGE)."""


def _ranges(cal) -> dict:
    """Lighting.sample's ranges from the real floor statistics (both lenses averaged):
    brightness ± half the p5-p95 spread of the per-frame mean V; contrast the p25/p50 .. p75/p50
    ratios of the within-frame V std. The rest are priors (see docs/DECISIONS.md)."""
    sec = cal.get("lighting", {})
    if not sec:
        return {"brightness": (-23.0, 23.0), "contrast": (0.85, 1.2)}
    lens = [sec[k] for k in ("left", "right")]
    half = sum(s["per_frame_mean_val"]["p95"] - s["per_frame_mean_val"]["p5"] for s in lens) / 4
    lo = sum(s["within_frame_std_val"]["p25"] / s["within_frame_std_val"]["p50"] for s in lens) / 2
    hi = sum(s["within_frame_std_val"]["p75"] / s["within_frame_std_val"]["p50"] for s in lens) / 2
    return {"brightness": (-round(half, 1), round(half, 1)), "contrast": (round(lo, 3), round(hi, 3))}


def _calibration_doc() -> dict:
    try:
        return json.loads(PATH.read_text())
    except (OSError, ValueError):
        return {}


VARIED = {**_ranges(_calibration_doc()), "gamma": (0.8, 1.25), "cast": (-0.02, 0.02), "glare": (120.0, 240.0),
          "glare_prob": 1.0, "glare_spacing": (18.0, 26.0), "ceiling": (2.6, 3.4), "shadows": (0.1, 0.3),
          "noise": (0.8, 2.5)}
"""Ranges of :meth:`Lighting.sample` (uniform; gamma log-uniform; cast per channel, 1 + c).
Brightness and contrast from the real frames (:func:`_ranges`); ``glare_prob`` 1: every real
run shows the room's reflections, and the share of frames with one (0.34-0.44) comes from the
spacing of the world-fixed lattice; gamma, cast, glare strength, shadows and noise are priors
(the real frames' JPEG hides the sensor noise)."""
MEDIAN = {"glare": 180.0, "glare_spacing": 22.0, "glare_angle": 0.35, "glare_offset": (9.0, 2.0), "ceiling": 3.0,
          "noise": 1.6}
"""The constant lighting: the median real conditions (identity tone; the floor texture carries
the real median floor), the middle of the glare and noise ranges; a lattice of 22 m placed so
that a lap of the paper track shows glare in 41 % / 36 % of the frames (left / right; real 44 % /
34 %: the share swings from 0.1 to 0.9 with the lattice's placement)."""


@dataclass(frozen=True)
class Lighting:
    """The lighting of a run: a global tone curve, a colour cast, glare, shadows and noise.

    Tone: ``out = (255·(in/255)^gamma − 128)·contrast + 128 + brightness``, then × ``cast``
    (B, G, R gains). ``glare``: peak brightness (grey levels) added by the floor's mirror images
    of a square lattice of ceiling lights (spacing, angle, offset, height in m); 0 = none.
    ``shadows``: the darkest fraction removed by a few soft world-fixed shadows
    (``shadow_seed`` places them). ``noise``: std of the grey sensor noise, grey levels.
    """

    brightness: float = 0.0
    contrast: float = 1.0
    gamma: float = 1.0
    cast: tuple = (1.0, 1.0, 1.0)
    glare: float = 0.0
    glare_spacing: float = 4.5
    glare_angle: float = 0.0
    glare_offset: tuple = (0.0, 0.0)
    ceiling: float = 2.8
    shadows: float = 0.0
    shadow_seed: int = 0
    noise: float = 0.0
    name: str = field(default="custom", compare=False)

    @classmethod
    def constant(cls) -> "Lighting":
        """The median real lighting: identity tone, no shadows, the median glare and noise
        (:data:`MEDIAN`)."""
        return cls(**MEDIAN, name="constant")

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "Lighting":
        """A random 'varied' lighting drawn from ``rng`` within :data:`VARIED`."""
        u, v = rng.uniform, VARIED
        sp = float(u(*v["glare_spacing"]))
        return cls(brightness=float(u(*v["brightness"])), contrast=float(u(*v["contrast"])),
                   gamma=float(math.exp(u(*np.log(v["gamma"])))),
                   cast=tuple(float(1 + c) for c in u(*v["cast"], 3)),
                   glare=float(u(*v["glare"])) if rng.random() < v["glare_prob"] else 0.0,
                   glare_spacing=sp, glare_angle=float(u(0, math.pi / 2)),
                   glare_offset=(float(u(0, sp)), float(u(0, sp))), ceiling=float(u(*v["ceiling"])),
                   shadows=float(u(*v["shadows"])), shadow_seed=int(rng.integers(2**31)),
                   noise=float(u(*v["noise"])), name="varied")

    def lut(self) -> np.ndarray:
        """The tone curve and cast as an OpenCV LUT, (1, 256, 3) uint8."""
        x = np.arange(256, dtype=np.float64) / 255.0
        y = (255.0 * x ** self.gamma - 128.0) * self.contrast + 128.0 + self.brightness
        out = np.stack([y * c for c in self.cast], axis=1)
        return np.clip(np.round(out), 0, 255).astype(np.uint8)[None]

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The tone curve and cast applied to a BGR uint8 image (no glare, shadows or noise)."""
        return cv2.LUT(image, self.lut())


def soft_shadows(tex, strength: float, seed: int) -> np.ndarray:
    """Multiplicative shadow map (H, W) float32 in [1 − strength, 1] for ``tex`` (world-fixed)."""
    rng = config.make_rng(seed, "shadows")
    small = np.zeros((tex.image.shape[0] // 10 + 1, tex.image.shape[1] // 10 + 1), np.float32)
    res = tex.res * 10
    for _ in range(int(rng.integers(3, 7))):
        centre = (float(rng.uniform(0, small.shape[1])), float(rng.uniform(0, small.shape[0])))
        size = (2 * float(rng.uniform(0.4, 1.6)) / res, 2 * float(rng.uniform(0.2, 0.8)) / res)
        cv2.ellipse(small, (centre, size, float(rng.uniform(0, 180))), float(rng.uniform(0.5, 1.0)), -1)
    small = np.clip(cv2.GaussianBlur(small, (0, 0), 0.25 / res), 0, 1)
    big = cv2.resize(small, (tex.image.shape[1], tex.image.shape[0]), interpolation=cv2.INTER_LINEAR)
    big *= -strength   # in place: 1 - strength * big without a second full-size array
    big += 1.0
    return big


def glare_sprites(L: Lighting, fx: float, height: float) -> list:
    """Reflection sprites per distance class: [(sprite (h, w, 3) uint8, (row, col) of its centre)]:
    a soft rectangle (a light panel seen at a grazing angle), a halo and a faint streak below,
    for a pinhole of focal length ``fx`` px whose lens is ``height`` m above the floor."""
    lo, hi = math.log(GLARE_RANGE[0]), math.log(GLARE_RANGE[1])
    out = []
    for k in range(GLARE_CLASSES):
        z = math.exp(lo + (k + 0.5) / GLARE_CLASSES * (hi - lo))
        hw = max(1.0, 0.5 * fx * LIGHT_SIZE[0] / z)                             # half width, px
        hh = max(0.7, 0.5 * fx * LIGHT_SIZE[1] / z * (L.ceiling + height) / math.hypot(z, L.ceiling + height))
        ry, rx = int(math.ceil(3 * hh)), int(math.ceil(2 * hw))
        yy, xx = np.mgrid[-ry:ry + int(math.ceil(8 * hh)) + 1, -rx:rx + 1].astype(np.float32)
        panes = 1.0 - 0.7 * (np.abs(np.cos(np.pi * PANES * (xx / (2 * hw) + 0.5))) > 0.93)
        val = np.exp(-((xx / hw) ** 4 + (yy / hh) ** 4)) * panes + 0.2 * np.exp(-((xx / hw) ** 2 + (yy / hh) ** 2) / 4)
        val += 0.12 * np.exp(-(xx / (0.6 * hw)) ** 2 - ((yy - 4 * hh) / (3.5 * hh)) ** 2) * (yy > 0)
        spr = np.clip(L.glare * val, 0, 255).astype(np.uint8)
        out.append((np.repeat(spr[..., None], 3, axis=2), (ry, rx)))
    return out


def draw_glare(frame: np.ndarray, cam, x: float, y: float, yaw: float, lens: str, L: "Lighting",
               glare) -> None:
    """Add to ``frame`` (H, W, 3) the floor's mirror images of the room's lights and windows near
    ``lens`` of ``cam`` (a lib.sim.camera.StereoCamera) at rear-axle pose (x, y, yaw): a
    world-fixed lattice of ``L``'s spacing; ``glare`` = (sprites, lattice indices) of the
    camera's per-lighting assets."""
    sprites, (I, J) = glare
    px, py = cam.lens_pose(x, y, yaw, lens)
    sp, (ox, oy) = L.glare_spacing, L.glare_offset
    ca, sa = math.cos(L.glare_angle), math.sin(L.glare_angle)
    i = I + round(((px - ox) * ca + (py - oy) * sa) / sp)  # lattice around the lens
    j = J + round((-(px - ox) * sa + (py - oy) * ca) / sp)
    rx, ry = ox + sp * (i * ca - j * sa) - px, oy + sp * (i * sa + j * ca) - py
    d2 = rx * rx + ry * ry
    keep = (d2 > GLARE_RANGE[0] ** 2) & (d2 < GLARE_RANGE[1] ** 2)
    rx, ry, dz = rx[keep], ry[keep], -L.ceiling - cam.height  # to the light's mirror image
    f, r, d = cam._axes(yaw)
    z = rx * f[0] + ry * f[1] + dz * f[2]
    view = cam._view[lens]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.cx + cam.fx * (rx * r[0] + ry * r[1]) / z
        v = view["cy"] + cam.fy * (rx * d[0] + ry * d[1] + dz * d[2]) / z
    r0 = view["r0"]
    vis = (z > 1.0) & (u > -60) & (u < frame.shape[1] + 60) & (v > r0) & (v < frame.shape[0] + 10)
    if not vis.any():
        return
    lo, hi = math.log(GLARE_RANGE[0]), math.log(GLARE_RANGE[1])
    cls = np.clip(((np.log(z[vis]) - lo) * (GLARE_CLASSES / (hi - lo))).astype(int), 0, GLARE_CLASSES - 1)
    for uu, vv, kk in zip(np.round(u[vis]).astype(int).tolist(), np.round(v[vis]).astype(int).tolist(),
                          cls.tolist()):
        spr, (oyy, oxx) = sprites[kk]
        rr, c0 = vv - oyy, uu - oxx
        a0, b0 = max(rr, r0), max(c0, 0)
        a1, b1 = min(rr + spr.shape[0], frame.shape[0]), min(c0 + spr.shape[1], frame.shape[1])
        if a0 < a1 and b0 < b1:
            dst = frame[a0:a1, b0:b1]
            cv2.add(dst, spr[a0 - rr:a1 - rr, b0 - c0:b1 - c0], dst=dst)
