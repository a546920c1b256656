"""Timing, appearance and label statistics of real folders and of simulated frames (issue 12).

Every statistic is computed by the same code for real and simulated frames, so a notebook can
show real against simulated histograms. Simulated 640x360 frames first go through the real
data's crop (rows 180:360 -> 224x224, INTER_AREA, JPEG q85: calibration_features.to_crop).

- timing (:func:`interval_stats`, :func:`stereo_offsets`): frame intervals per lens from the
  stamps (the real capture times of the file names), with a histogram and a subsample of the
  intervals to resample from; right-minus-left stamp offsets;
- tape (:class:`ImageStats`): HSV of the tape component (calibration_features.tape_component) and
  of its 3x3-eroded core (no JPEG/blur edge pixels), the share inside the authors' HSV window
  (``config.HSV_LOWER``/``HSV_UPPER``, :func:`tape_window_share`); hue is reported unwrapped
  (hue < 90 counts as hue + 180: the real tape sits on the wrap);
- floor: crop rows 56..211 without the tape (7x7 dilated) and the dark lines (5x5 dilated):
  pixel V/S histograms, per-frame mean V and within-frame V std (contrast);
- glare: near-white low-saturation pixels (V >= 240, S < 40) in crop rows >= 56, and their
  8-connected blobs (>= 3 crop px; areas in crop px, x2.30 for 640x360 px);
- labels (:func:`label_stats`; their power spectrum is :mod:`lib.study.spectra`) and the PD's
  command latency (:func:`pd_latency`);
- frame-to-frame colour changes (:func:`frame_flicker`) and a synthetic white-balance wobble to
  test them against (:func:`channel_flicker`).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from lib import config
from lib.control.lane import detect_line, real_to_frame
from lib.data.real import read_real_folder, scan_real_folder
from lib.data.sources import load_logs
from lib.errors import ConfigError
from lib.study.calibration_features import S, dark_lines, tape_component, to_crop

INTERVAL_EDGES_MS = (0, 10, 20, 25, 30, 35, 40, 45, 50, 55, 60, 70, 80, 100, 120, 150, 200, 300, 500, math.inf)
"""Histogram bins of the frame intervals, ms."""
PCTS = (1, 5, 10, 25, 50, 75, 90, 95, 99)
"""Percentiles reported."""
HUE_BINS = np.arange(140, 197, 1.0)
"""Bins of the unwrapped tape hue (OpenCV units; 180+ = hue 0+)."""
LEVEL_BINS = np.arange(0, 260, 4.0)
"""Bins of S and V, grey levels."""
FLOOR_ROWS = (56, S - 12)
"""Crop rows of the floor band [start, stop): below the floor's far edge, above the bumper."""
GLARE = {"v_min": 240, "s_max": 40, "min_blob": 3, "big_blob": 20}
"""Glare pixels (V >= v_min, S < s_max), the smallest blob counted and a 'frame with glare' blob."""


def _pct(x, ps=PCTS) -> dict:
    x = np.asarray(x, float)
    return {f"p{p}": float(np.percentile(x, p)) for p in ps} if x.size else {}


def _hist(x, bins) -> dict:
    counts, edges = np.histogram(np.asarray(x, float), bins)
    return {"edges": edges.tolist(), "counts": counts.tolist()}


# --------------------------------------------------------------------------------------------
# Labels and timing
# --------------------------------------------------------------------------------------------
def label_stats(stamps_s, labels) -> dict:
    """The project's steering-label summary (docs/REFERENCE.md §8; the same definitions as
    /work/shared/tools/labelstats.py, line for line).

    Labels clipped to ±0.34 rad; ``std``; ``big_share`` = share |u| > 0.2 rad;
    ``mean_abs_rate`` = mean |Δu|/Δt over consecutive labels with 0 < Δt <= 60 ms; ``ac_0.2s`` =
    correlation of u(t) with the label 0.2 s later (the first label at or after t + 0.2 s;
    labels with none are dropped). Stamps in seconds, in time order."""
    t, u = np.asarray(stamps_s, float), np.clip(np.asarray(labels, float), -0.34, 0.34)
    dt, du = np.diff(t), np.diff(u)
    ok = (dt > 0) & (dt <= 0.06)
    j = np.searchsorted(t, t + 0.2)
    keep = j < len(t)
    ac = float(np.corrcoef(u[keep], u[j[keep]])[0, 1])
    return {"n": int(len(u)), "std": float(u.std()), "big_share": float(np.mean(abs(u) > 0.2)),
            "mean_abs_rate": float(np.mean(abs(du[ok]) / dt[ok])), "ac_0.2s": ac}


def interval_stats(stamps_s, max_samples: int = 2000, seed: int = 0) -> dict:
    """Frame-interval distribution of one lens's stamps (s): rate, median, mean, std,
    percentiles (ms), shares > 60 / > 80 / < 30 ms, max, histogram and up to ``max_samples``
    intervals (s, a seeded subsample) to resample from. Zero intervals (duplicates) are dropped."""
    t = np.sort(np.asarray(stamps_s, float))
    dt = np.diff(t) * 1000.0
    dt = dt[dt > 0]
    if dt.size == 0:
        return {"n_frames": int(t.size), "n_intervals": 0}
    sub = dt if dt.size <= max_samples else config.make_rng(seed, "intervals").choice(dt, max_samples, replace=False)
    counts, _ = np.histogram(dt, np.asarray(INTERVAL_EDGES_MS))
    return {"n_frames": int(t.size), "n_intervals": int(dt.size), "duration_s": float(t[-1] - t[0]),
            "rate_hz": float((t.size - 1) / (t[-1] - t[0])), "median_ms": float(np.median(dt)),
            "mean_ms": float(dt.mean()), "std_ms": float(dt.std()),
            **{k + "_ms": v for k, v in _pct(dt).items()},
            "share_gt_60ms": float(np.mean(dt > 60)), "share_gt_80ms": float(np.mean(dt > 80)),
            "share_lt_30ms": float(np.mean(dt < 30)), "max_ms": float(dt.max()),
            "hist_edges_ms": [e if math.isfinite(e) else None for e in INTERVAL_EDGES_MS],
            "hist_counts": counts.tolist(), "intervals_s": [round(float(v) / 1000, 4) for v in sub]}


def stereo_offsets(left_s, right_s, max_samples: int = 2000, seed: int = 0) -> dict:
    """Right-minus-left stamp offsets (ms): for each left stamp, the nearest right stamp.

    -> percentiles, share within 2 ms, share unpaired (> 20 ms) and a subsample (s)."""
    tl, tr = np.sort(np.asarray(left_s, float)), np.sort(np.asarray(right_s, float))
    j = np.clip(np.searchsorted(tr, tl), 1, len(tr) - 1)
    near = np.where(abs(tr[j] - tl) < abs(tr[j - 1] - tl), tr[j], tr[j - 1])
    d = (near - tl) * 1000.0
    sub = d if d.size <= max_samples else config.make_rng(seed, "stereo").choice(d, max_samples, replace=False)
    return {**{k + "_ms": v for k, v in _pct(d).items()}, "median_ms": float(np.median(d)),
            "share_abs_le_2ms": float(np.mean(abs(d) <= 2)), "share_unpaired_gt_20ms": float(np.mean(abs(d) > 20)),
            "offsets_s": [round(float(v) / 1000, 4) for v in sub]}


# --------------------------------------------------------------------------------------------
# Appearance
# --------------------------------------------------------------------------------------------
def in_tape_window(hsv) -> np.ndarray:
    """Whether HSV pixels (..., 3) lie in the authors' window (cv2.inRange: bounds inclusive)."""
    hsv = np.asarray(hsv)
    lo, hi = np.array(config.HSV_LOWER), np.array(config.HSV_UPPER)
    return np.all((hsv >= lo) & (hsv <= hi), axis=-1)


def tape_window_share(hsv) -> float:
    """Share of HSV pixels (..., 3) inside the authors' HSV window (nan for none)."""
    inside = in_tape_window(hsv)
    return float(inside.mean()) if inside.size else math.nan


def unwrap_hue(h) -> np.ndarray:
    """Hue (OpenCV 0-180) unwrapped around red: hue < 90 -> hue + 180."""
    h = np.asarray(h, float)
    return np.where(h < 90, h + 180, h)


def floor_mask(img: np.ndarray, comp: np.ndarray | None) -> np.ndarray:
    """(224, 224) bool: the floor band :data:`FLOOR_ROWS` of a crop without the tape ``comp``
    (7x7 dilated; :func:`lib.study.calibration_features.tape_component`) and the dark lines
    (5x5 dilated)."""
    m = np.zeros((S, S), bool)
    m[FLOOR_ROWS[0]:FLOOR_ROWS[1]] = True
    if comp is not None:
        m &= cv2.dilate(comp, np.ones((7, 7), np.uint8)) == 0
    m &= cv2.dilate(dark_lines(img, comp), np.ones((5, 5), np.uint8)) == 0
    return m


def frame_jitter(x, stamps_s, max_step_s: float = 0.06) -> float:
    """1.4826 x the median absolute deviation of x_k - (x_(k-1) + x_(k+1)) / 2 over consecutive
    frames at most ``max_step_s`` apart (nan values dropped): the detector view's jitter
    statistic for any per-frame value."""
    x, t = np.asarray(x, float), np.asarray(stamps_s, float)
    dt = np.diff(t)
    ok = (dt[:-1] <= max_step_s) & (dt[1:] <= max_step_s)
    d = (x[1:-1] - (x[:-2] + x[2:]) / 2)[ok]
    d = d[np.isfinite(d)]
    return float(1.4826 * np.median(np.abs(d - np.median(d)))) if d.size else math.nan


def frame_flicker(crops, stamps_s) -> dict:
    """How much a camera's colour changes from frame to frame: :func:`frame_jitter` of the
    floor's mean S, of the floor's mean B - R (a white-balance proxy) and of the tape's median S,
    over 224x224 crops in time order (simulated frames through the real files' format first)."""
    fs, br, ts = [], [], []
    for img in crops:
        comp, hsv = tape_component(img)
        m = floor_mask(img, comp)
        fs.append(float(hsv[..., 1][m].mean()) if m.any() else math.nan)
        br.append(float(img[..., 0][m].mean() - img[..., 2][m].mean()) if m.any() else math.nan)
        ts.append(float(np.median(hsv[..., 1][comp > 0])) if comp is not None else math.nan)
    return {"frames": len(fs), "floor_s_jitter": frame_jitter(fs, stamps_s),
            "floor_b_minus_r_jitter": frame_jitter(br, stamps_s),
            "tape_s_jitter": frame_jitter(ts, stamps_s)}


TEXTURE_BANDS = ((0, 16), (16, 40), (40, 100), (100, 160), (160, 200))
"""Crop-row bands of :func:`texture_bands`, far to near (the first: the rows the renderer's right
lens draws as plain wall, docs/DECISIONS.md "A plain band atop the right lens's crops")."""


def texture_bands(crops, bands=TEXTURE_BANDS) -> list[dict]:
    """How much structure each band of crop rows holds, over 224x224 BGR crops (simulated frames
    through the real files' format first): per band the median over frames of the share of Canny
    edge pixels (thresholds 50 / 150, columns 10-214) and of the grey level's std along a row
    (median over the band's rows)."""
    crops = np.asarray(crops)
    if crops.ndim != 4 or crops.shape[1:] != (S, S, 3):
        raise ConfigError(f"texture_bands: expected (N, {S}, {S}, 3) crops, got shape {crops.shape}")
    edges, stds = [], []
    for img in crops:
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        e = cv2.Canny(grey, 50, 150)[:, 10:S - 10] > 0
        row_sd = grey[:, 10:S - 10].astype(np.float32).std(axis=1)
        edges.append([e[a:b].mean() for a, b in bands])
        stds.append([np.median(row_sd[a:b]) for a, b in bands])
    e, sd = np.median(edges, axis=0), np.median(stds, axis=0)
    return [{"band": f"{a}-{b}", "edge_share": float(x), "row_std": float(y)} for (a, b), x, y in zip(bands, e, sd)]


def channel_flicker(images, sigma: float, seed: int = 0) -> np.ndarray:
    """``images`` ((N, H, W, 3) uint8 BGR) with the blue and red channels of each frame scaled by
    gains drawn from N(1, sigma) (``make_rng(seed, "channel-flicker")``, one pair per frame): a
    white balance that wobbles from frame to frame, to test what such a wobble does to the
    detector (:func:`frame_flicker` measures the real one)."""
    if not 0 <= float(sigma) < 0.5:
        raise ConfigError(f"channel_flicker: sigma {sigma!r} must be in [0, 0.5)")
    images = np.asarray(images)
    rng = config.make_rng(seed, "channel-flicker")
    gains = np.ones((len(images), 1, 1, 3), np.float32)
    gains[:, 0, 0, [0, 2]] = 1.0 + rng.normal(0.0, float(sigma), (len(images), 2))
    return np.clip(images.astype(np.float32) * gains, 0, 255).round().astype(np.uint8)


class ImageStats:
    """Accumulates tape, floor and glare statistics of 224x224 crops (:meth:`add`, :meth:`summary`).

    Keeps a seeded random subset of pixels per frame (300 tape, 400 floor) and per-frame values."""

    def __init__(self, seed: int = 0):
        self.rng = config.make_rng(seed, "image-stats")
        self.tape, self.core, self.floor, self.frames, self.blobs = [], [], [], [], []

    def _sample(self, px: np.ndarray, n: int) -> np.ndarray:
        return px if len(px) <= n else px[self.rng.choice(len(px), n, replace=False)]

    def add(self, img: np.ndarray) -> None:
        """One frame (224x224 crop, or a 640x360 frame, cropped like the real data)."""
        img = to_crop(img)
        comp, hsv = tape_component(img)
        fr = {}
        if comp is not None:
            core = cv2.erode(comp, np.ones((3, 3), np.uint8))
            self.tape.append(self._sample(hsv[comp > 0], 300))
            if core.any():
                self.core.append(self._sample(np.hstack([hsv[core > 0], img[core > 0]]), 300))
            fr["tape_in_window"] = tape_window_share(hsv[comp > 0])
        m = floor_mask(img, comp)
        if m.any():
            f = hsv[m]
            self.floor.append(self._sample(np.hstack([f, img[m]]), 400))
            fr.update(floor_mean_v=float(f[:, 2].mean()), floor_std_v=float(f[:, 2].std()),
                      floor_mean_s=float(f[:, 1].mean()))
        band = hsv[FLOOR_ROWS[0]:]
        spec = ((band[..., 2] >= GLARE["v_min"]) & (band[..., 1] < GLARE["s_max"])).astype(np.uint8)
        _, _, st, _ = cv2.connectedComponentsWithStats(spec, connectivity=8)
        areas = [int(a) for a in st[1:, 4] if a >= GLARE["min_blob"]]
        fr.update(glare_share=float(spec.mean()), n_blobs=len(areas),
                  big_blob=any(a >= GLARE["big_blob"] for a in areas))
        self.blobs += areas
        self.frames.append(fr)

    def summary(self) -> dict:
        """{"n_frames", "tape", "floor", "glare"} with means, sds, percentiles and histograms."""
        fr = self.frames
        out = {"n_frames": len(fr)}
        if self.core:
            t, c = np.vstack(self.tape).astype(int), np.vstack(self.core).astype(int)
            hue = unwrap_hue(c[:, 0])
            out["tape"] = {
                "frames_with_tape": int(sum("tape_in_window" in x for x in fr)),
                "share_in_window_all": tape_window_share(t[:, :3]), "share_in_window_core": tape_window_share(c[:, :3]),
                "per_frame_share_in_window": _pct([x["tape_in_window"] for x in fr if "tape_in_window" in x]),
                "share_hue_0_12_core": float(np.mean(c[:, 0] <= 12)),
                "share_s_below_60_core": float(np.mean(c[:, 1] < 60)),
                "hue_unwrapped": {"mean": float(hue.mean()), "sd": float(hue.std()), **_pct(hue)},
                "sat": {"mean": float(c[:, 1].mean()), "sd": float(c[:, 1].std()), **_pct(c[:, 1])},
                "val": {"mean": float(c[:, 2].mean()), "sd": float(c[:, 2].std()), **_pct(c[:, 2])},
                "bgr_mean": c[:, 3:6].mean(0).tolist(),
                "hist_hue_unwrapped": _hist(hue, HUE_BINS), "hist_sat": _hist(c[:, 1], LEVEL_BINS),
                "hist_val": _hist(c[:, 2], LEVEL_BINS)}
        if self.floor:
            f = np.vstack(self.floor).astype(int)
            means = [x["floor_mean_v"] for x in fr if "floor_mean_v" in x]
            stds = [x["floor_std_v"] for x in fr if "floor_std_v" in x]
            out["floor"] = {
                "val": {"mean": float(f[:, 2].mean()), "sd": float(f[:, 2].std())},
                "sat": {"mean": float(f[:, 1].mean()), "sd": float(f[:, 1].std())},
                "bgr_mean": f[:, 3:6].mean(0).tolist(),
                "per_frame_mean_val": {"mean": float(np.mean(means)), "sd": float(np.std(means)), **_pct(means)},
                "within_frame_std_val": {"mean": float(np.mean(stds)), **_pct(stds)},
                "hist_val": _hist(f[:, 2], LEVEL_BINS), "hist_sat": _hist(f[:, 1], LEVEL_BINS),
                "hist_per_frame_mean_val": _hist(means, LEVEL_BINS),
                "hist_within_frame_std_val": _hist(stds, np.arange(0, 61, 2.0))}
        blobs = np.array(self.blobs, float)
        out["glare"] = {
            "pixel_share": float(np.mean([x["glare_share"] for x in fr])) if fr else math.nan,
            "probability": float(np.mean([x["big_blob"] for x in fr])) if fr else math.nan,
            "blobs_per_frame": float(np.mean([x["n_blobs"] for x in fr])) if fr else math.nan,
            "blob_area_crop_px": _pct(blobs, (50, 75, 90, 95, 99)),
            "blob_area_max": float(blobs.max()) if blobs.size else 0.0,
            "hist_blob_area_crop_px": _hist(blobs, [3, 5, 10, 20, 50, 100, 200, 500, 1000, 5000])}
        return out


def image_stats(frames, seed: int = 0) -> dict:
    """:class:`ImageStats` summary of an iterable of frames (224x224 crops or 640x360 frames)."""
    acc = ImageStats(seed)
    for img in frames:
        acc.add(img)
    return acc.summary()


def folder_stats(folder, stride: int = 2, max_frames: int = 0, seed: int = 0) -> dict:
    """Statistics of a real folder per lens: {"left": {"timing", "n_frames", "tape", "floor",
    "glare"}, "right": ..., "stereo_right_minus_left": ...}. Timing uses every frame, the image
    statistics every ``stride``-th frame per lens."""
    rows = scan_real_folder(folder, "both", max_frames)
    out, stamps = {"folder": rows.folder.name}, {}
    for lens in ("left", "right"):
        idx = np.nonzero(rows.camera == lens)[0]
        if not len(idx):
            continue
        stamps[lens] = rows.stamps_ns[idx] / 1e9
        imgs = (cv2.imread(str(rows.files[i])) for i in idx[::max(1, stride)])
        out[lens] = {"timing": interval_stats(stamps[lens], seed=seed), **image_stats(imgs, seed)}
    if len(stamps) == 2:
        out["stereo_right_minus_left"] = stereo_offsets(stamps["left"], stamps["right"], seed=seed)
    return out


def sim_stats(data, max_frames: int = 0, seed: int = 0) -> dict:
    """The same statistics for simulated frames: ``data`` is an array (N, H, W, 3) of frames, or
    anything :func:`lib.data.sources.load_logs` takes (DriveLogs, bag paths) -> per camera
    {"timing" (logs only), "tape", "floor", "glare", ...}; an array gives {"frames": ...}."""
    if isinstance(data, np.ndarray):
        return {"frames": image_stats(data[:max_frames] if max_frames else data, seed)}
    out = {}
    for log in load_logs(data, max_frames=max_frames):
        for cam in np.unique(log.camera):
            sel = np.nonzero(log.camera == cam)[0]
            key = f"{log.run}:{cam}" if log.run else str(cam)
            out[key] = {"timing": interval_stats(log.stamps_ns[sel] / 1e9, seed=seed),
                        **image_stats(log.images[sel], seed)}
    return out


# --------------------------------------------------------------------------------------------
# The PD's latency
# --------------------------------------------------------------------------------------------
def pd_latency(stamps_s, labels, error_px, lags_ms=np.arange(0, 151, 5), block_s: float = 2.0,
               boot: int = 100, seed: int = 0) -> dict:
    """The PD's capture-to-command latency from a PD run: labels against the P term of our
    detector's error on the same frames, delayed by L.

    For each L, the prediction at t is KP·e(t − L) (linear interpolation between frames, in
    rad); the latency is the L of least mean squared error. The labels follow the P term (the
    recorded D term is near zero: the authors' PD ran on more frames than were recorded), so the
    P term carries the timing. The spread comes from a block bootstrap (``block_s`` blocks) of
    the best L -> {"best_ms", "mean_ms", "sd_ms", "percentiles", "samples_s", "scan"}."""
    t, u = np.asarray(stamps_s, float), np.clip(np.asarray(labels, float), -0.34, 0.34)
    p = np.radians(config.KP * np.asarray(error_px, float))
    lags = np.asarray(lags_ms, float)
    err = np.stack([(u - np.interp(t - L / 1000, t, p)) ** 2 for L in lags])   # (lags, n)
    valid = t - lags.max() / 1000 >= t[0]
    err = err[:, valid]
    block = ((t[valid] - t[valid][0]) // block_s).astype(int)
    sums = np.stack([np.bincount(block, err[k]) for k in range(len(lags))])
    counts = np.bincount(block)
    rng = config.make_rng(seed, "pd-latency")
    best = []
    for _ in range(boot):
        pick = rng.integers(0, len(counts), len(counts))
        best.append(lags[int(np.argmin(sums[:, pick].sum(1) / counts[pick].sum()))])
    best = np.array(best)
    mse = err.mean(1)
    return {"best_ms": float(lags[int(np.argmin(mse))]), "mean_ms": float(best.mean()), "sd_ms": float(best.std()),
            "percentiles": _pct(best, (5, 25, 50, 75, 95)), "samples_s": [float(b) / 1000 for b in best],
            "scan": {"lag_ms": lags.tolist(), "mse_rad2": mse.tolist()}, "n_labels": int(valid.sum()),
            "method": "labels vs KP*e(t - L) of lib.control.lane.detect_line on the real frames; block bootstrap"}


def folder_latency(folder, max_frames: int = 0, **kw) -> dict:
    """:func:`pd_latency` of a real PD folder's left lens (our detector on ``real_to_frame``)."""
    log = read_real_folder(folder, "left", max_frames)
    e = np.array([detect_line(real_to_frame(img)).error_px for img in log.images])
    return {"folder": log.run, **pd_latency(log.stamps_ns / 1e9, log.steering, e, **kw)}


def _pooled(stats: dict, lens: str, *keys):
    """Frame-weighted mean over folders of stats[kind][lens][keys...]."""
    vals, weights = [], []
    for s in stats.values():
        v = s[lens]
        for k in keys:
            v = v[k]
        vals.append(v)
        weights.append(s[lens]["n_frames"])
    out = np.average(np.asarray(vals, float), axis=0, weights=weights)
    return out.tolist() if np.ndim(out) else float(out)


def calibration_sections(stats: dict, latency: dict) -> dict:
    """The appearance and timing sections of the calibration file from :func:`folder_stats`
    results ``stats`` {kind ("pd", "person"): stats} and a :func:`folder_latency` result.

    Tape, floor and glare values are frame-weighted means over the folders, per lens; timing
    keeps each run kind's left-lens interval samples and its stereo offsets."""
    tape, floor, glare, timing = {}, {}, {}, {}
    for lens in ("left", "right"):
        ev = {"folders": [s["folder"] for s in stats.values()],
              "n_frames": int(sum(s[lens]["n_frames"] for s in stats.values()))}
        tape[lens] = {k: {"mean": _pooled(stats, lens, "tape", k, "mean"), "sd": _pooled(stats, lens, "tape", k, "sd")}
                      for k in ("hue_unwrapped", "sat", "val")}
        tape[lens].update(share_in_authors_window_core=_pooled(stats, lens, "tape", "share_in_window_core"),
                          evidence=ev)
        floor[lens] = {"mean_val": _pooled(stats, lens, "floor", "per_frame_mean_val", "mean"),
                       "per_frame_mean_val_sd": _pooled(stats, lens, "floor", "per_frame_mean_val", "sd"),
                       "within_frame_std_val": _pooled(stats, lens, "floor", "within_frame_std_val", "mean"),
                       "sat_mean": _pooled(stats, lens, "floor", "sat", "mean"),
                       "bgr_mean": _pooled(stats, lens, "floor", "bgr_mean"), "evidence": ev}
        glare[lens] = {k: _pooled(stats, lens, "glare", k) for k in ("probability", "blobs_per_frame", "pixel_share")}
        glare[lens].update(blob_area_crop_px={kind: s[lens]["glare"]["blob_area_crop_px"] for kind, s in stats.items()},
                           evidence=ev)
    for kind, s in stats.items():
        t, st = s["left"]["timing"], s.get("stereo_right_minus_left", {})
        timing[kind] = {"interval_samples_s": t["intervals_s"], "median_ms": t["median_ms"],
                        "share_gt_60ms": t["share_gt_60ms"], "stereo_offset_samples_s": st.get("offsets_s", []),
                        "stereo_offset_median_ms": st.get("median_ms"),
                        "evidence": {"folder": s["folder"], "lens": "left", "n_intervals": t["n_intervals"]}}
    lat = {"distribution": "empirical (block bootstrap of the best lag)", "samples_s": latency["samples_s"],
           "mean_ms": latency["mean_ms"], "sd_ms": latency["sd_ms"], "best_ms": latency["best_ms"],
           "evidence": {"folder": latency["folder"], "n_labels": latency["n_labels"], "method": latency["method"]}}
    return {"tape": tape, "floor": floor, "glare": glare, "timing": timing, "pd_latency": lat}
