"""lib.study.realstats: label statistics, frame intervals, the tape window, image statistics, latency."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lib import config
from lib.data.log import DriveLog
from lib.errors import ConfigError
from lib.sim.camera import camera_views
from lib.study import realstats as R

LABELSTATS = Path("/work/shared/tools/labelstats.py")


def test_label_stats_hand_computed():
    t = np.array([0.0, 0.04, 0.08, 0.21, 0.25, 0.5])
    u = np.array([0.0, 0.1, 0.5, -0.1, -0.3, 0.0])          # 0.5 is clipped to 0.34
    s = R.label_stats(t, u)
    clipped = np.array([0.0, 0.1, 0.34, -0.1, -0.3, 0.0])
    assert s["n"] == 6
    assert s["std"] == pytest.approx(clipped.std())
    assert s["big_share"] == pytest.approx(2 / 6)           # |0.34| and |-0.3| > 0.2
    # intervals 40, 40, 130, 40, 250 ms: only the three 40 ms steps count
    assert s["mean_abs_rate"] == pytest.approx((0.1 / 0.04 + 0.24 / 0.04 + 0.2 / 0.04) / 3)
    # the first label at or after t + 0.2 s: 0->3, 1->4, 2->5, 3->5, 4->5, 5 has none
    a = [0.0, 0.1, 0.34, -0.1, -0.3]
    b = [-0.1, -0.3, 0.0, 0.0, 0.0]
    assert s["ac_0.2s"] == pytest.approx(np.corrcoef(a, b)[0, 1])


@pytest.mark.skipif(not LABELSTATS.is_file(), reason=f"{LABELSTATS} is not here to compare with")
def test_label_stats_matches_the_shared_tool():
    spec = importlib.util.spec_from_file_location("labelstats", LABELSTATS)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.choice([0.02, 0.04, 0.045, 0.08], 400))
    u = np.cumsum(rng.normal(0, 0.03, 400))
    assert R.label_stats(t, u) == pytest.approx(tool.stats(t, u))


def test_interval_stats_on_synthetic_stamps():
    dt = np.array([0.04] * 8 + [0.08, 0.02])                # one drop (80 ms) and one short gap
    t = np.concatenate([[10.0], 10.0 + np.cumsum(dt)])
    t = np.sort(np.concatenate([t, t[:1]]))                 # a duplicate stamp: dropped
    s = R.interval_stats(t)
    assert s["n_intervals"] == 10
    assert s["median_ms"] == pytest.approx(40.0)
    assert s["mean_ms"] == pytest.approx(dt.mean() * 1000)
    assert s["share_gt_60ms"] == pytest.approx(0.1) and s["share_lt_30ms"] == pytest.approx(0.1)
    assert s["max_ms"] == pytest.approx(80.0)
    assert sum(s["hist_counts"]) == 10 and len(s["hist_counts"]) == len(s["hist_edges_ms"]) - 1
    assert sorted(s["intervals_s"]) == pytest.approx(sorted(dt))
    assert len(R.interval_stats(np.arange(5000) * 0.04, max_samples=100)["intervals_s"]) == 100


def test_stereo_offsets():
    left = np.arange(100) * 0.04
    right = left + np.where(np.arange(100) % 2, 0.003, -0.001)
    s = R.stereo_offsets(left, right)
    assert s["median_ms"] == pytest.approx(1.0)               # half -1 ms, half +3 ms
    assert s["share_abs_le_2ms"] == pytest.approx(0.5)
    assert s["share_unpaired_gt_20ms"] == 0.0


def test_tape_window_share_on_hsv_patches():
    inside = np.full((10, 10, 3), (170, 100, 120), np.uint8)
    wrapped = np.full((10, 10, 3), (5, 100, 120), np.uint8)    # hue 5: red, but outside 154-180
    pale = np.full((10, 10, 3), (170, 50, 120), np.uint8)      # S 50 < 60
    edge = np.full((10, 10, 3), (154, 60, 0), np.uint8)        # the bounds are inclusive
    assert R.tape_window_share(inside) == 1.0 and R.tape_window_share(edge) == 1.0
    assert R.tape_window_share(wrapped) == 0.0 and R.tape_window_share(pale) == 0.0
    mix = np.concatenate([inside, inside, inside, wrapped])
    assert R.tape_window_share(mix) == pytest.approx(0.75)
    cv = cv2.inRange(mix, np.array(config.HSV_LOWER), np.array(config.HSV_UPPER)) > 0
    assert np.array_equal(R.in_tape_window(mix), cv)
    assert R.unwrap_hue([5, 175]).tolist() == [185.0, 175.0]


def _synthetic_crop(tape_hsv=(172, 150, 160), floor_v=130, glare_area=(6, 6)):
    hsv = np.zeros((224, 224, 3), np.uint8)
    hsv[..., 2] = floor_v
    hsv[:, 100:116] = tape_hsv                                 # a vertical red tape, 16 px wide
    hsv[150:150 + glare_area[0], 30:30 + glare_area[1]] = (0, 0, 250)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def test_image_stats_on_a_synthetic_crop():
    s = R.image_stats([_synthetic_crop()] * 3)
    assert s["n_frames"] == 3
    assert s["tape"]["share_in_window_core"] == 1.0
    assert s["tape"]["hue_unwrapped"]["mean"] == pytest.approx(172, abs=1)
    assert s["floor"]["val"]["mean"] == pytest.approx(130, abs=2)
    assert s["floor"]["within_frame_std_val"]["mean"] < 10     # flat floor plus one glare patch
    g = s["glare"]
    assert g["blobs_per_frame"] == 1.0 and g["probability"] == 1.0
    assert g["blob_area_max"] == 36.0
    # a 640x360 frame is cropped like the real data first
    # (its tape's share in the detector's window is a per-view number; the pooled one is held to
    # the real one in test_camera.test_rendered_red_line_falls_in_the_detector_range)
    full = R.image_stats([camera_views("paper", 0.0)["left"]])
    assert full["n_frames"] == 1 and full["tape"]["frames_with_tape"] == 1 and "floor" in full
    assert 175 < full["tape"]["hue_unwrapped"]["mean"] < 185 and 0 <= full["tape"]["share_in_window_core"] <= 1


def test_sim_stats_from_arrays_and_drive_logs():
    views = camera_views("paper", 0.1)
    frames = np.stack([views["left"], views["right"]])
    a = R.sim_stats(frames)
    assert a["frames"]["n_frames"] == 2
    log = DriveLog(images=np.concatenate([frames, frames]), steering=np.zeros(4, np.float32),
                   stamps_ns=np.array([0, 40, 0, 41], np.int64) * 1_000_000,
                   camera=np.array(["left", "left", "right", "right"]), source=Path("sim"), run="sim")
    b = R.sim_stats([log])
    assert set(b) == {"sim:left", "sim:right"}
    assert b["sim:left"]["timing"]["median_ms"] == pytest.approx(40.0)
    share = a["frames"]["tape"]["share_in_window_core"]
    assert b["sim:left"]["tape"]["share_in_window_core"] == pytest.approx(share, abs=0.2)


def test_pd_latency_recovers_a_known_delay():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.choice([0.025, 0.04, 0.045, 0.08], 1500))
    e = lambda tt: 80 * np.sin(2 * np.pi * tt / 2.5) + 30 * np.sin(2 * np.pi * tt / 0.9)
    labels = np.radians(config.KP * e(t - 0.045))
    r = R.pd_latency(t, labels, e(t), boot=40)
    assert r["best_ms"] == pytest.approx(45, abs=5)
    assert abs(r["mean_ms"] - 45) <= 5 and r["sd_ms"] < 5
    assert len(r["samples_s"]) == 40 and math.isfinite(r["scan"]["mse_rad2"][0])


@pytest.mark.skipif(config.real_data_root() is None,
                    reason="RACECAR_REAL_DATA is unset: set it to a clone of the authors' data folder")
def test_folder_stats_on_the_pd_training_folder():
    folder = config.real_data_root() / config.REAL_TRAIN_DIRS[0]
    s = R.folder_stats(folder, stride=6, max_frames=240)
    for lens in ("left", "right"):
        assert 30 < s[lens]["timing"]["median_ms"] < 60
        assert s[lens]["n_frames"] == 40
        assert 0.2 < s[lens]["tape"]["share_in_window_core"] < 0.95   # the window cuts the real tape
        assert 90 < s[lens]["floor"]["per_frame_mean_val"]["mean"] < 170
    assert -10 < s["stereo_right_minus_left"]["median_ms"] < 20
    assert s["left"]["tape"]["share_in_window_core"] > s["right"]["tape"]["share_in_window_core"]


def test_frame_jitter_and_channel_flicker():
    t = np.arange(50) * 0.04
    assert R.frame_jitter(np.arange(50) * 3.0, t) == 0.0          # a steady drift is no jitter
    alt = np.where(np.arange(50) % 2, 1.0, -1.0)                  # +-1 every frame: d = +-2
    assert R.frame_jitter(alt, t) == pytest.approx(1.4826 * 2.0)  # d = +-2 about its median 0
    noisy = np.random.default_rng(0).normal(0, 1.0, 2000)
    assert R.frame_jitter(noisy, np.arange(2000) * 0.04) == pytest.approx(np.sqrt(1.5), rel=0.1)
    gapped = np.arange(50) * 0.1                                  # every interval over 60 ms
    assert math.isnan(R.frame_jitter(noisy[:50], gapped))
    frames = np.full((6, 8, 8, 3), 100, np.uint8)
    assert np.array_equal(R.channel_flicker(frames, 0.0), frames)
    a, b = R.channel_flicker(frames, 0.05, seed=3), R.channel_flicker(frames, 0.05, seed=3)
    assert np.array_equal(a, b) and not np.array_equal(a, frames)
    assert np.all(a[..., 1] == 100)                               # green is the reference
    with pytest.raises(ConfigError, match="sigma"):
        R.channel_flicker(frames, 0.7)


def test_frame_flicker_sees_a_white_balance_wobble():
    view = camera_views("paper", 0.1)["left"]
    crops = np.stack([R.to_crop(view)] * 40)
    t = np.arange(40) * 0.04
    steady = R.frame_flicker(crops, t)
    assert steady["frames"] == 40 and steady["floor_b_minus_r_jitter"] == pytest.approx(0.0, abs=1e-9)
    wobble = R.frame_flicker(R.channel_flicker(crops, 0.02, seed=1), t)
    assert wobble["floor_b_minus_r_jitter"] > 0.5 and wobble["floor_s_jitter"] > 0.1


def test_texture_bands_tell_a_plain_band_from_a_textured_one():
    rng = np.random.default_rng(0)
    crops = rng.integers(0, 255, (3, 224, 224, 3)).astype(np.uint8)
    crops[:, :20] = 110                                    # a plain band on top, as a flat wall
    rows = R.texture_bands(crops)
    assert [r["band"] for r in rows] == ["0-16", "16-40", "40-100", "100-160", "160-200"]
    assert rows[0]["edge_share"] == 0.0 and rows[0]["row_std"] == 0.0
    assert all(r["edge_share"] > 0.2 and r["row_std"] > 40 for r in rows[1:])
    with pytest.raises(ConfigError, match="texture_bands: expected"):
        R.texture_bands(np.zeros((2, 360, 640, 3), np.uint8))
