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
from lib.study.realstats import image_stats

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


# --------------------------------------------------------------------------------------------
# Appearance statistics, real vs simulated (issue 12)
# --------------------------------------------------------------------------------------------
HIST_PANELS = (("tape", "hist_hue_unwrapped", "tape hue (unwrapped, 180+ = 0+)"),
               ("tape", "hist_sat", "tape saturation S"), ("tape", "hist_val", "tape value V"),
               ("floor", "hist_val", "floor pixel V"), ("floor", "hist_per_frame_mean_val", "per-frame mean floor V"),
               ("floor", "hist_within_frame_std_val", "within-frame floor V std"),
               ("glare", "hist_blob_area_crop_px", "glare blob area (crop px)"))
"""The histogram panels: (section, histogram key of lib.study.realstats.ImageStats.summary, x label)."""


def _lenses(stats: dict) -> dict:
    """{lens: summary} from a realstats folder_stats/sim result or {lens: summary} as it is."""
    return {lens: stats[lens] for lens in ("left", "right") if lens in stats and "glare" in stats[lens]}


def appearance_histograms(real_stats: dict, sim_stats: dict):
    """A matplotlib Figure of real against simulated appearance histograms, both lenses.

    ``real_stats`` and ``sim_stats``: {"left": summary, "right": summary} with the
    :class:`lib.study.realstats.ImageStats` summaries (``folder_stats`` results have that shape;
    for simulated frames use ``image_stats`` per lens). Rows: lenses; columns: tape hue, S, V,
    floor V, per-frame mean V, within-frame std, glare blob areas (log x). Densities, so folders
    of different lengths compare."""
    import matplotlib.pyplot as plt

    real, sim = _lenses(real_stats), _lenses(sim_stats)
    lenses = [lens for lens in ("left", "right") if lens in real or lens in sim]
    fig, axes = plt.subplots(len(lenses), len(HIST_PANELS), figsize=(2.6 * len(HIST_PANELS), 2.5 * len(lenses)),
                             squeeze=False)
    for r, lens in enumerate(lenses):
        for c, (section, key, label) in enumerate(HIST_PANELS):
            ax = axes[r, c]
            for name, src, style in (("real", real, dict(color="k")), ("sim", sim, dict(color="tab:red"))):
                h = src.get(lens, {}).get(section, {}).get(key)
                if not h:
                    continue
                edges, counts = np.asarray(h["edges"], float), np.asarray(h["counts"], float)
                dens = counts / max(counts.sum(), 1) / np.diff(edges)
                ax.stairs(dens, edges, label=name, **style)
            if section == "glare":
                ax.set_xscale("log")
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel(f"{lens} lens: density" if c == 0 else "density", fontsize=8)
            ax.tick_params(labelsize=7)
            if r == 0 and c == 0:
                ax.legend(fontsize=7)
    fig.suptitle("Appearance of the real training frames (black) and simulated frames (red), 224x224 crops",
                 fontsize=10)
    fig.tight_layout()
    return fig


HEADLINE = (("tape share in the authors' HSV window", ("tape", "share_in_window_core")),
            ("tape hue (unwrapped)", ("tape", "hue_unwrapped", "mean")), ("tape S", ("tape", "sat", "mean")),
            ("tape V", ("tape", "val", "mean")), ("floor mean V", ("floor", "per_frame_mean_val", "mean")),
            ("floor per-frame mean V sd", ("floor", "per_frame_mean_val", "sd")),
            ("floor within-frame V std", ("floor", "within_frame_std_val", "mean")),
            ("floor S", ("floor", "sat", "mean")), ("glare probability (frames with a blob >= 20 px)",
                                                     ("glare", "probability")),
            ("glare blobs per frame", ("glare", "blobs_per_frame")),
            ("glare blob area p90 (crop px)", ("glare", "blob_area_crop_px", "p90")),
            ("glare blob area max (crop px)", ("glare", "blob_area_max")))
"""The headline statistics: (label, key path into an ImageStats summary)."""


def _get(d: dict, path):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return float("nan")
        d = d[k]
    return float(d)


def appearance_table(real_stats: dict, sim_stats: dict, **more) -> list[dict]:
    """The headline statistics, real vs sim per lens -> rows {"statistic", "lens", "real", "sim",
    **more}: each extra keyword is another {lens: summary} column (e.g. ``varied=...``). Turn it
    into a DataFrame with ``pandas.DataFrame(rows)``."""
    cols = {"real": _lenses(real_stats), "sim": _lenses(sim_stats), **{k: _lenses(v) for k, v in more.items()}}
    rows = []
    for label, path in HEADLINE:
        for lens in ("left", "right"):
            row = {"statistic": label, "lens": lens}
            row.update({name: round(_get(src.get(lens, {}), path), 3) for name, src in cols.items()})
            rows.append(row)
    return rows


def sim_appearance_stats(track="paper", n: int = 200, lighting: str = "constant", seed: int = 0,
                         speed: float = config.SPEED_HIGH) -> dict:
    """ImageStats summaries {lens: summary} of ``n`` consecutive simulated frames per lens along
    ``track`` at ``speed`` (25 frames/s, a slow weave about the line), through the real data's crop
    and JPEG (lib.study.realstats); ``lighting`` "varied" draws a new lighting every 50 frames."""
    cam = StereoCamera(track, seed=seed)
    t = cam.track
    out = {}
    for lens in ("left", "right"):
        rng = config.make_rng(seed, "appearance", lighting, lens)
        frames = []
        for k in range(n):
            if k % 50 == 0:
                light = (Lighting.sample(config.make_rng(seed, "appearance-light", k // 50))
                         if lighting == "varied" else Lighting.constant())
            s, ph = (speed * k / 25.0 + 0.5) % t.length, 2 * np.pi * k / 100.0
            x, y, h = t.pose(s, 0.05 * np.sin(ph))
            h += 0.03 * np.cos(ph)
            frames.append(cam.render(x - CAM_X * np.cos(h), y - CAM_X * np.sin(h), h, lens, light, rng, speed))
        out[lens] = image_stats(frames, seed)
    return out
