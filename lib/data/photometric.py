"""Label-keeping photometric augmentation drawn per sample and epoch (:class:`Photometric`).

Used by :class:`lib.data.dataset.TorchFrames`: each sample's change is a lookup table per BGR
channel, so it costs one table lookup per pixel, the z-score folded in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lib import config


@dataclass(frozen=True)
class Photometric:
    """Label-keeping photometric augmentation, drawn per sample and epoch.

    Sample m of epoch e (1-based) gets, from ``make_rng(seed, "photometric", e)``: a brightness
    shift drawn uniformly from ``shifts`` plus a uniform jitter in +-``brightness`` grey levels,
    a contrast factor in [1 - contrast, 1 + contrast] and a gain per BGR channel in
    [1 - colour, 1 + colour]: v' = clip(rint(gain * contrast * (v - 128) + 128 + shift), 0, 255).
    Photometric changes keep the steering label true (the tape's geometry is untouched); no
    geometric augmentation is applied (a horizontal flip would need the lens and camera offset
    to be symmetric, which the left/right lenses 6 cm off the car's axis are not).
    The paper's x3 brightness is ``Photometric(shifts=(0, d, -d))``.
    """

    shifts: tuple = (0,)
    """Discrete brightness shifts, grey levels, one drawn uniformly per sample and epoch."""
    brightness: float = 0.0
    """Extra uniform brightness jitter, +- grey levels."""
    contrast: float = 0.0
    """Contrast factor range, +- around 1."""
    colour: float = 0.0
    """Per-channel gain range, +- around 1."""

    @property
    def affine(self) -> bool:
        """True when contrast or colour jitter is on (LUTs differ per sample)."""
        return self.contrast > 0 or self.colour > 0 or self.brightness > 0

    def values(self) -> list[int]:
        """The grey-level shifts the statistics cover (the discrete ones)."""
        return sorted({int(v) for v in self.shifts})

    def draw(self, n: int, seed: int, epoch: int) -> dict:
        """The (n,) shift, (n,) contrast and (n, 3) gains of epoch ``epoch``'s samples."""
        rng = config.make_rng(seed, "photometric", int(epoch))
        shifts = np.asarray(self.shifts, np.float64)[rng.integers(0, len(self.shifts), n)]
        if self.brightness > 0:
            shifts = shifts + rng.uniform(-self.brightness, self.brightness, n)
        contrast = (rng.uniform(1 - self.contrast, 1 + self.contrast, n) if self.contrast > 0
                    else np.ones(n))
        gains = (rng.uniform(1 - self.colour, 1 + self.colour, (n, 3)) if self.colour > 0
                 else np.ones((n, 3)))
        return {"shift": shifts, "contrast": contrast, "gain": gains}


def grey_luts(shift, contrast=None, gain=None) -> np.ndarray:
    """(B, 3, 256) float32 grey levels after the per-sample photometric change."""
    v = np.arange(256, dtype=np.float64)
    shift = np.asarray(shift, np.float64).reshape(-1, 1, 1)
    if contrast is None and gain is None:
        return np.clip(v[None, None] + shift, 0, 255).astype(np.float32) + np.zeros((1, 3, 1),
                                                                                    np.float32)
    scale = np.asarray(contrast, np.float64).reshape(-1, 1, 1) * np.asarray(gain).reshape(-1, 3, 1)
    return np.clip(np.rint(scale * (v - 128.0) + 128.0 + shift), 0, 255).astype(np.float32)


def describe_photometric(p: Photometric) -> str:
    """One phrase for descriptions: the paper's x3 brightness, or the jitter ranges."""
    d = config.BRIGHTNESS_DELTA
    text = (f"brightness x3 (0, +{d}, -{d}) per sample and epoch" if tuple(p.shifts) == (0, d, -d)
            else f"brightness shifts {tuple(p.shifts)} per sample and epoch")
    extra = [f"{k} +-{v:g}" for k, v in (("brightness", p.brightness), ("contrast", p.contrast),
                                          ("colour", p.colour)) if v]
    return text + (f", {', '.join(extra)}" if extra else "")
