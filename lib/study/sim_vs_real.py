"""The sim-vs-real figure: the authors' real frames beside simulated ones, in the real data's format.

Both sides go through the same crop and resize (rows 180:360 of the 640x360 frame -> 224x224,
``cv2.INTER_AREA``), so the figure compares what a model would see.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.data.dataset import to_real_format
from lib.errors import DataError
from lib.sim.camera import CAM_X, StereoCamera
from lib.sim.lighting import Lighting

REAL_FOLDER = config.REAL_TRAIN_DIRS[0]
"""The real folder shown (PD-driven, both lenses), relative to the real data root."""


def _to_real_format(frame: np.ndarray) -> np.ndarray:
    """640x360 -> 224x224 exactly as the authors did (lib.data.dataset.to_real_format)."""
    return to_real_format(frame)


def real_frames(real_root, n: int = 4, lens: str = "left") -> list[tuple[str, np.ndarray]]:
    """``n`` real frames of ``lens`` spread evenly over the PD folder -> [(file name, 224x224 BGR)]."""
    folder = Path(real_root) / REAL_FOLDER
    files = sorted(folder.glob(f"*_{lens}.jpg"))
    if not files:
        raise DataError(f"{folder}: no *_{lens}.jpg frames (is RACECAR_REAL_DATA the authors' data root?)")
    picks = [files[int(i)] for i in np.linspace(0, len(files) - 1, n + 2)[1:-1]]
    out = []
    for f in picks:
        img = cv2.imread(str(f))
        if img is None:
            raise DataError(f"{f}: not a readable image")
        out.append((f.name, img))
    return out


def sim_frames(track="paper", n: int = 4, lens: str = "left", lighting: str = "constant", seed: int = 0,
               offsets=(0.08, -0.05, 0.12, -0.1, 0.0, 0.06)):
    """``n`` simulated frames along ``track`` (left of centre by ``offsets`` m, a small heading
    error) -> [(caption, 224x224 BGR)]. ``lighting``: "constant" or "varied" (one draw per frame)."""
    cam = StereoCamera(track, seed=seed)
    t = cam.track
    rng = config.make_rng(seed, "compare")
    out = []
    for i in range(n):
        s = (i + 0.5) / n * t.length
        off = offsets[i % len(offsets)]
        x, y, h = t.pose(s, off)
        h += float(rng.uniform(-0.06, 0.06))
        light = Lighting.sample(rng) if lighting == "varied" else Lighting.constant()
        frame = cam.render(x - CAM_X * np.cos(h), y - CAM_X * np.sin(h), h, lens, light, rng)
        out.append((f"s={s:.1f} m, {off:+.2f} m, {lighting}", _to_real_format(frame)))
    return out


def sim_vs_real_figure(real_root=None, track="paper", n: int = 4, lens: str = "left", seed: int = 0,
                       lightings=("constant", "varied")):
    """A matplotlib Figure: a row of real frames (when ``real_root`` is given) over rows of
    simulated frames, one row per lighting, all 224x224 as in the real data set."""
    import matplotlib.pyplot as plt

    rows = []
    if real_root is not None:
        rows.append(("real", real_frames(real_root, n, lens)))
    for light in lightings:
        rows.append((f"sim {light}", sim_frames(track, n, lens, light, seed)))
    fig, axes = plt.subplots(len(rows), n, figsize=(2.6 * n, 2.75 * len(rows)), squeeze=False)
    for r, (label, frames) in enumerate(rows):
        for c, (caption, img) in enumerate(frames):
            ax = axes[r, c]
            ax.imshow(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            ax.set_title(caption, fontsize=7)
            ax.set_xticks([]); ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(label, fontsize=10)
    note = "" if real_root is not None else " (no real data: set RACECAR_REAL_DATA to compare)"
    fig.suptitle(f"Real vs simulated {lens}-lens frames, 224x224 crops of rows 180:360, track '{track}'{note}",
                 fontsize=10)
    fig.tight_layout()
    return fig
