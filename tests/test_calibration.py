"""lib.study.calibration and calibration_features: the crop mapping, the tape features, the
flat-floor fit on exact model data and on frames rendered by lib.sim.camera at known parameters."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from lib.sim.track import load_track
from lib import config
from lib.errors import ConfigError
from lib.study import calibration as C
from lib.study import calibration_features as F
from lib.study import realstats as R

REAL = pytest.mark.skipif(config.real_data_root() is None,
                          reason="RACECAR_REAL_DATA is unset: set it to a clone of the authors' data folder")


def test_crop_mapping():
    # the crop's first and last pixel centres in the 640x360 frame
    assert F.col640(0) == pytest.approx(0.5 * 640 / 224 - 0.5)
    assert F.col640(223) == pytest.approx(639.5 - 0.5 * 640 / 224)
    assert F.row640(0) == pytest.approx(180 + 0.5 * 180 / 224 - 0.5)
    assert F.row640(223.5) == pytest.approx(359.5)
    j = np.linspace(0, 223, 7)
    assert F.crop_row(F.row640(j)) == pytest.approx(j)
    frame = np.zeros((360, 640, 3), np.uint8)
    frame[180:] = 200
    assert F.to_crop(frame, None).shape == (224, 224, 3) and F.to_crop(frame, None).min() == 200


def test_row_features_of_a_drawn_tape():
    img = np.full((224, 224, 3), 140, np.uint8)
    img[:, 100:110] = (60, 60, 200)                           # 10 crop px wide red tape
    f = F.frame_features(img)
    v, u, w = f["rows"].T
    assert len(v) > 200
    assert u == pytest.approx(F.col640(104.5), abs=0.2)        # its centre column, in 640 px
    assert w == pytest.approx(10 * F.SX, abs=0.6)              # its width, in 640 px
    assert F.is_straight(f) and abs(f["line"][1]) < 1e-3
    assert F.frame_features(np.full((224, 224, 3), 140, np.uint8)) is None


def _exact_pairs(h=0.25, vh=168.0, vhR=175.0, W=0.045, cw=2.0, f=350.0, B=0.12, n=30, seed=0):
    """Stereo rows of straight tapes computed from the model itself."""
    rng = np.random.default_rng(seed)
    v = np.arange(256.0, 359.0, 0.8)
    pairs = []
    for _ in range(n):
        x0, psi = rng.normal(0.06, 0.04), rng.normal(0, 0.05)
        rows = []
        for shift, horizon in ((0.0, vh), (-B, vhR)):
            den, c2 = C.StereoTapeModel.geometry(v, horizon, f)
            u = C.CX + f * den * (x0 + shift) / h + f * c2 * math.tan(psi)
            w = f * den * W / (h * math.cos(psi)) + cw
            rows.append(np.c_[v, u + rng.normal(0, 0.05, len(v)), w])
        pairs.append(tuple(rows))
    return pairs


def test_fit_recovers_exact_model_data_with_pitch():
    fit = C.fit_pairs(_exact_pairs(), boot=3, checks=True)
    val = fit.values
    assert val["height_m"] == pytest.approx(0.25, rel=0.005)
    assert val["horizon_row_left"] == pytest.approx(168.0, abs=0.3)
    assert val["horizon_row_right"] == pytest.approx(175.0, abs=0.3)
    assert val["tape_width_m"] == pytest.approx(0.045, rel=0.01)
    assert val["width_offset_px"] == pytest.approx(2.0, abs=0.2)
    assert val["pitch_deg_left"] == pytest.approx(math.degrees(math.atan(12 / 350)), abs=0.05)
    assert fit.rms_centre_px < 0.1 and fit.n_pairs == 30 and set(fit.sd) == set(val)
    assert fit.fixed["fx_is_prior"] and fit.fixed["baseline_m"] == config.ZED_BASELINE
    back = json.loads(fit.to_json())
    assert back["values"] == pytest.approx(val) and "width_anchor" in back


def test_fx_is_not_identifiable_for_a_level_camera():
    fit = C.fit_pairs(_exact_pairs(vh=180.0, vhR=180.0), boot=0, checks=True)
    for f in ("280", "420"):
        assert abs(fit.fx_check[f]["rms_change_px"]) < 0.01       # noise 0.05 px
        assert fit.fx_check[f]["height_m"] == pytest.approx(0.25, rel=0.01)


@pytest.fixture(scope="module")
def synthetic():
    """The renderer's camera, its tape without the sheen and 0.048 m wide (the geometry fit's
    design case; the fitted 0.038 m tape leaves fewer rows wide enough for the width residuals)."""
    return C.synthetic_check(n=50, seed=1, sheen=False, track=load_track("paper").with_line_width(0.048))


@pytest.fixture(scope="module")
def synthetic_sheen():
    """The renderer as it is: the far tape pales as on the real frames."""
    return C.synthetic_check(n=50, seed=1)


def test_the_fitted_tape_moves_the_fitted_horizon(synthetic, synthetic_sheen):
    # the renderer's tape as fitted (0.038 m, paling with distance) images narrower far widths:
    # the fit puts both horizons higher (smaller rows) than on the 0.048 m tape without sheen,
    # still within 3 px; the height stays within 3 %
    for lens in ("left", "right"):
        key = f"horizon_row_{lens}"
        assert synthetic_sheen["error"][key] < synthetic["error"][key]
        assert abs(synthetic_sheen["error"][key]) < 3.0
    assert abs(synthetic_sheen["error"]["height_m"]) < 0.03 * synthetic_sheen["truth"]["height_m"]


def test_synthetic_check_recovers_the_sim_camera(synthetic):
    truth, fit, err = synthetic["truth"], synthetic["fit"], synthetic["error"]
    assert truth == pytest.approx({**C.sim_truth(), "tape_width_m": truth["tape_width_m"]})
    assert fit["n_pairs"] >= 30
    assert abs(err["height_m"]) < 0.03 * truth["height_m"]               # within 3 %
    assert abs(err["horizon_row_left"]) < 2.0 and abs(err["horizon_row_right"]) < 2.0
    # the tape: drawn ~0.055 m wide for a nominal 0.048 m; within 15 %
    assert abs(err["tape_width_m"]) < 0.15 * truth["tape_width_m"]
    assert fit["rms_centre_px"] < 2.5


def test_border_vanishing_rows_find_the_sim_horizon(synthetic):
    truth, bh = synthetic["truth"], synthetic["fit"]["border_horizon"]
    for lens in ("left", "right"):
        assert bh[lens]["n"] >= 20
        assert bh[lens]["median"] == pytest.approx(truth[f"horizon_row_{lens}"], abs=2.0)


def test_scoring_folders_are_refused(tmp_path):
    for held in (config.REAL_TEST_DIR, config.REAL_CROSSDAY_DIR):
        with pytest.raises(ConfigError, match="scoring folder"):
            C.check_fit_folder(tmp_path / held)
        with pytest.raises(ConfigError, match="scoring folder"):
            C.fit_camera([tmp_path / held])
    C.check_fit_folder(tmp_path / config.REAL_TRAIN_DIRS[0])


def test_write_calibration_schema(tmp_path):
    fit = C.fit_pairs(_exact_pairs(n=10), boot=0, checks=False)
    fit.folders = ["exact"]
    crop = np.full((224, 224, 3), 140, np.uint8)
    crop[:, 100:110] = (60, 60, 200)
    img = R.image_stats([crop] * 2)
    stamps = np.arange(50) * 0.04
    folder = {"folder": "f", "stereo_right_minus_left": R.stereo_offsets(stamps, stamps + 0.002)}
    for lens in ("left", "right"):
        folder[lens] = {"timing": R.interval_stats(stamps), **img}
    lat = {"folder": "f", **R.pd_latency(stamps, np.zeros(50), np.zeros(50), boot=3)}
    path = C.write_calibration(fit, R.calibration_sections({"pd": folder, "person": folder}, lat), tmp_path / "c.json")
    doc = json.loads(path.read_text())
    assert set(doc) == {"schema", "camera", "tape", "floor", "glare", "timing", "pd_latency"}
    assert doc["camera"]["height_m"]["value"] == pytest.approx(fit.values["height_m"])
    assert doc["camera"]["fx_px"]["prior"] is True
    assert set(doc["tape"]["left"]) >= {"hue_unwrapped", "sat", "val", "evidence"}
    assert doc["timing"]["pd"]["interval_samples_s"][0] == pytest.approx(0.04)
    assert doc["timing"]["pd"]["stereo_offset_median_ms"] == pytest.approx(2.0)


@REAL
def test_fit_camera_on_a_slice_of_the_training_folders():
    root = config.real_data_root()
    fit = C.fit_camera([root / d for d in config.REAL_TRAIN_DIRS], boot=0, max_frames=300)
    assert fit.n_pairs >= 15
    assert 0.20 < fit.values["height_m"] < 0.28
    assert fit.values["horizon_row_right"] > fit.values["horizon_row_left"]   # the right lens looks higher
    assert fit.rms_centre_px < 5.0
    assert fit.border_horizon["right"]["median"] > fit.border_horizon["left"]["median"]


def test_real_frame_like_crop_is_what_the_features_measure():
    """A synthetic tape drawn in a 640x360 frame keeps its 640-px centre through to_crop."""
    frame = np.full((360, 640, 3), 140, np.uint8)
    cv2.line(frame, (300, 360), (300, 180), (60, 60, 200), 20)
    f = F.frame_features(F.to_crop(frame))
    assert np.median(f["rows"][:, 1]) == pytest.approx(300, abs=1.5)
    assert np.median(f["rows"][:, 2]) == pytest.approx(21, abs=3)
