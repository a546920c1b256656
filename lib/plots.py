"""Notebook-level figures: every figure has labelled axes with units and goes out via lib.report."""
from __future__ import annotations

import math

import cv2
import matplotlib.pyplot as plt
import numpy as np

from lib import config


def rgb(img: np.ndarray) -> np.ndarray:
    """A BGR uint8 image as RGB for matplotlib."""
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def image_grid(images: list, titles: list[str], ncols: int = 3, size: float = 3.2,
               suptitle: str = ""):
    """BGR images in a grid, one title each; returns the Figure."""
    nrows = math.ceil(len(images) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(size * ncols, size * 0.75 * nrows),
                             squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, img, title in zip(axes.flat, images, titles):
        ax.imshow(rgb(img))
        ax.set_title(title, fontsize=9)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


def detector_scatter(results: dict[str, dict]):
    """Label vs our detector's error e for each lens, with the fit and the authors' Kp line."""
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.2), squeeze=False)
    for ax, (name, r) in zip(axes.flat, results.items()):
        ok = r["found"]
        ax.scatter(r["e"][ok], r["labels"][ok], s=4, alpha=0.35, label="recorded label")
        xs = np.linspace(np.nanmin(r["e"]), np.nanmax(r["e"]), 50)
        ax.plot(xs, r["a"] * xs + r["b"], "r-", lw=2,
                label=f"fit: {r['a'] * 1e3:.3f} mrad/px · e {r['b']:+.3f}")
        ax.plot(xs, r["kp_rad_per_px"] * xs, "k--", lw=1.5,
                label=f"Kp·π/180 = {r['kp_rad_per_px'] * 1e3:.3f} mrad/px")
        ax.axhline(config.STEER_LIMIT, color="grey", lw=0.8, ls=":")
        ax.axhline(-config.STEER_LIMIT, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("our detector's error e = 320 − cx (px)")
        ax.set_ylabel("recorded steering label (rad)")
        ax.set_title(f"{name}: detected {100 * r['detection_rate']:.1f} %, "
                     f"corr(fit) {r['fit']['corr']:.2f}")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def gain_heatmaps(rows: list[dict], kp_mark: float = config.KP, kd_mark: float = config.KD):
    """Heat maps of laps completed and mean |CTE| over Kp x Kd, one row per speed."""
    speeds = sorted({r["speed"] for r in rows})
    gains = sorted({r["kp"] for r in rows})
    fig, axes = plt.subplots(len(speeds), 2, figsize=(10, 4 * len(speeds)), squeeze=False)
    for i, v in enumerate(speeds):
        laps = np.full((len(gains), len(gains)), np.nan)
        cte = np.full_like(laps, np.nan)
        for r in rows:
            if r["speed"] == v:
                a, b = gains.index(r["kd"]), gains.index(r["kp"])
                laps[a, b] = r["laps_completed"]
                cte[a, b] = r["mean_abs_cte_m"] * 100
        for ax, data, name, cmap in ((axes[i, 0], laps, "laps completed", "viridis"),
                                     (axes[i, 1], cte, "mean |CTE| (cm)", "magma_r")):
            im = ax.imshow(data, origin="lower", cmap=cmap)
            for (a, b), val in np.ndenumerate(data):
                ax.text(b, a, f"{val:.0f}" if name.startswith("laps") else f"{val:.1f}",
                        ha="center", va="center", color="w", fontsize=8)
            ax.set_xticks(range(len(gains)), [f"{g:g}" for g in gains])
            ax.set_yticks(range(len(gains)), [f"{g:g}" for g in gains])
            ax.set_xlabel("Kp (deg / px)")
            ax.set_ylabel("Kd (deg / px per sample)")
            if kp_mark in gains and kd_mark in gains:
                ax.scatter([gains.index(kp_mark)], [gains.index(kd_mark)], marker="s", s=500,
                           facecolors="none", edgecolors="cyan", lw=2)
            ax.set_title(f"{name} at {v} m/s (cyan square: the paper's gains)", fontsize=10)
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    return fig


def label_histograms(sets: dict[str, list]):
    """Histogram of steering labels (rad) per recorded set of DriveLogs."""
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(-config.STEER_LIMIT, config.STEER_LIMIT, 35)
    for name, logs in sets.items():
        y = np.concatenate([lg.steering for lg in logs])
        ax.hist(np.clip(y, -config.STEER_LIMIT, config.STEER_LIMIT), bins=bins, histtype="step",
                lw=1.5, label=f"{name} (n = {len(y)})", density=True)
    ax.set_xlabel("steering label (rad, + = left)")
    ax.set_ylabel("density (1/rad)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def error_signals(e: np.ndarray, labels: np.ndarray, dt: float = config.DT, n: int = 400):
    """e(k), e(k) - e(k-1) and the label over time: the PD analogy for temporal context."""
    e, labels = e[:n], labels[:n]
    t = np.arange(len(e)) * dt
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax1.plot(t, e, label="e(k)")
    ax1.plot(t, np.r_[np.nan, np.diff(e)], label="e(k) − e(k−1)", alpha=0.8)
    ax1.set_ylabel("error (px)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(t, labels, color="k", label="label")
    ax2.set_ylabel("steering (rad)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def augmentation_examples(frame: np.ndarray, size_hw, delta: int = config.BRIGHTNESS_DELTA):
    """A 640x360 frame, its 224x224 crop, the model input, and the brighter and darker copies."""
    from lib.data.dataset import brightness, resize_frame, to_real_format

    crop = to_real_format(frame)
    small = resize_frame(crop, size_hw)
    images = [frame, crop, small, brightness(small, delta), brightness(small, -delta)]
    titles = ["640x360 frame", "rows 180:360 → 224x224", f"model input {size_hw[0]}x{size_hw[1]}",
              f"brighter (+{delta})", f"darker (−{delta})"]
    return image_grid(images, titles, ncols=5, size=3.0)
