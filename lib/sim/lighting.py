"""The lighting of a run: tone curve, colour cast, ceiling-light glare, soft shadows, noise.

:class:`Lighting` describes one run's lighting (``Lighting.constant()`` or
``Lighting.sample(rng)`` within :data:`VARIED`); :func:`soft_shadows` and :func:`glare_sprites`
build the per-lighting assets the camera (:mod:`lib.sim.camera`) bakes once per lighting.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from lib import config

LIGHT_SIZE = 0.6
"""Side of a ceiling light panel, m (sets the size of its reflection)."""
GLARE_RANGE = (9.0, 20.0)
"""Distances of the ceiling lights whose floor reflections are drawn, m (nearer ones fall below
the frame, farther ones are tiny)."""
GLARE_CLASSES = 16
"""Pre-rendered reflection sprites per lighting (log-spaced distances over GLARE_RANGE)."""
VARIED = {"brightness": (-30.0, 30.0), "contrast": (0.88, 1.15), "gamma": (0.8, 1.25),
          "cast": (-0.02, 0.02), "glare": (90.0, 220.0), "glare_prob": 0.85,
          "glare_spacing": (3.5, 6.0), "ceiling": (2.6, 3.4), "shadows": (0.15, 0.4),
          "noise": (0.8, 2.5)}
"""Ranges of :meth:`Lighting.sample` (uniform; gamma log-uniform; cast per channel, 1 + c).
Chosen so the red tape stays inside the detector's HSV range at every corner of the box."""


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
        """The nominal lighting: identity tone, no glare, shadows or noise."""
        return cls(name="constant")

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
    return 1.0 - strength * big


def glare_sprites(L: Lighting, fx: float, height: float) -> list:
    """Reflection sprites per distance class: [(sprite (h, w, 3) uint8, (row, col) of its centre)]:
    a soft rectangle (a light panel seen at a grazing angle), a halo and a faint streak below,
    for a pinhole of focal length ``fx`` px whose lens is ``height`` m above the floor."""
    lo, hi = math.log(GLARE_RANGE[0]), math.log(GLARE_RANGE[1])
    out = []
    for k in range(GLARE_CLASSES):
        z = math.exp(lo + (k + 0.5) / GLARE_CLASSES * (hi - lo))
        hw = max(1.0, 0.5 * fx * LIGHT_SIZE / z)                                # half width, px
        hh = max(0.7, hw * (L.ceiling + height) / math.hypot(z, L.ceiling + height))
        ry, rx = int(math.ceil(3 * hh)), int(math.ceil(2 * hw))
        yy, xx = np.mgrid[-ry:ry + int(math.ceil(8 * hh)) + 1, -rx:rx + 1].astype(np.float32)
        val = np.exp(-((xx / hw) ** 4 + (yy / hh) ** 4)) + 0.2 * np.exp(-((xx / hw) ** 2 + (yy / hh) ** 2) / 4)
        val += 0.12 * np.exp(-(xx / (0.6 * hw)) ** 2 - ((yy - 4 * hh) / (3.5 * hh)) ** 2) * (yy > 0)
        spr = np.clip(L.glare * val, 0, 255).astype(np.uint8)
        out.append((np.repeat(spr[..., None], 3, axis=2), (ry, rx)))
    return out
