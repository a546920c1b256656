"""The tape's sheen: Schlick's Fresnel share, the mix with a grey, its fit (analytic and through
the renderer, which must recover known values), the renderer's use of it, and bad input."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError
from lib.sim import calib
from lib.sim.camera import CALIBRATION, StereoCamera
from lib.sim.sheen import apply_sheen, check_sheen, fresnel, row_weights
from lib.study import tape_sheen as ts


def test_fresnel_and_mix():
    f = fresnel([100, 180, 350], cy=180.0, fy=350.0)
    assert f[0] == f[1] == 1.0                       # at and above the horizon: all mirrored
    assert f[2] == pytest.approx((1 - 170 / np.hypot(170, 350)) ** 5) and f[2] < 0.06
    v, s = ts.mix(100.0, 0.4, 0.0, 200.0)
    assert (v, s) == pytest.approx((100.0, 0.4))     # nothing mixed
    v, s = ts.mix(100.0, 0.4, 0.5, 200.0)
    assert v == pytest.approx(150.0) and s == pytest.approx(0.5 * 100 * 0.4 / 150)


def synthetic_profile(val, sat, k, g, cy=180.0, fy=350.0):
    rows = [ts.row640((a + b - 1) / 2) for a, b in ts.BANDS]
    v2, s2 = ts.mix(val, sat, k * fresnel(rows, cy, fy), g)
    return [{"band": f"{a}-{b}", "row640": float(r), "px": 10 * ts.MIN_PX, "S": float(255 * s), "V": float(v)}
            for (a, b), r, s, v in zip(ts.BANDS, rows, s2, v2)]


def test_fit_profile_recovers_a_known_sheen():
    prof = synthetic_profile(105.0, 0.38, 1.0, 175.0)
    held = ts.fit_profile(prof, 180.0, 350.0)
    assert held["k"] == ts.K_SCHLICK
    assert (held["val"], held["sat"], held["g"]) == pytest.approx((105.0, 0.38, 175.0), rel=1e-3)
    free = ts.fit_profile(synthetic_profile(105.0, 0.38, 0.7, 190.0), 180.0, 350.0, k=None)
    assert (free["k"], free["g"]) == pytest.approx((0.7, 190.0), rel=2e-2)
    assert free["rms_S"] < 0.1 and free["rms_V"] < 0.1


def test_fit_profile_needs_four_bands():
    prof = synthetic_profile(105.0, 0.38, 1.0, 175.0)
    for b in prof[:-3]:
        b["px"] = 0
    with pytest.raises(ConfigError, match="3 bands with >= 200 tape pixels, need 4"):
        ts.fit_profile(prof, 180.0, 350.0)


def test_refine_recovers_a_rendered_sheen():
    # "real" frames rendered with a known tape colour and grey; the fit starts from the analytic
    # estimate (biased: the renderer and the JPEG pale the tape, the palest pixels leave the mask)
    truth = {"sat": 100.0, "val": 105.0, "g": 195.0}
    cam = StereoCamera("paper", seed=0, calibration=ts.with_sheen(CALIBRATION, "left", truth["sat"], truth["val"],
                                                                   ts.K_SCHLICK, truth["g"]))
    real = ts.render_check("left", n=80, seed=3, camera=cam)
    start = {**ts.fit_profile(real, 180.0, 350.0), "profile": real}
    fit = ts.refine(start, "left", iterations=4, n=80, seed=0)
    assert abs(fit["g"] - truth["g"]) < abs(start["g"] - truth["g"])
    assert fit["g"] == pytest.approx(truth["g"], abs=8.0)                 # measured 195 -> 200
    assert 255 * fit["sat"] == pytest.approx(truth["sat"], abs=4.0)
    assert fit["val"] == pytest.approx(truth["val"], abs=3.0)
    assert fit["rms_rendered"] < 2.0 and len(fit["check"]) == len(ts.BANDS)


def test_the_renderer_pales_the_far_tape():
    # the committed calibration's sheen against none: far bands lose saturation, near ones hardly
    plain = StereoCamera("paper", seed=0, calibration=calib.without_sheen(CALIBRATION))
    seen = {"sheen": ts.render_check("left", n=40, seed=1), "plain": ts.render_check("left", n=40, seed=1, camera=plain)}
    sat = {k: np.array([b["S"] if b["px"] >= 50 else np.nan for b in v]) for k, v in seen.items()}
    drop = sat["plain"] - sat["sheen"]
    ok = np.isfinite(drop)
    assert ok.sum() >= 6
    far, near = drop[ok][:3].mean(), drop[ok][-2:].mean()
    assert far > near + 5        # the farther, the paler
    assert CALIBRATION.look["left"].sheen_k == ts.K_SCHLICK and 100 < CALIBRATION.look["left"].sheen_g < 255


def test_apply_sheen_mixes_only_covered_pixels():
    frame = np.full((10, 4, 3), (40, 40, 200), np.uint8)
    cov = np.zeros((6, 4), np.uint8)
    cov[2, 1], cov[5, 3] = 255, 128
    w = row_weights(6, 4, 1.0, cy=0.0, fy=350.0)
    before = frame.copy()
    apply_sheen(frame, cov, 4, w, (100, 100, 100))
    changed = np.argwhere((frame != before).any(axis=2))
    assert {tuple(p) for p in changed} <= {(6, 1), (9, 3)}
    share = 255 * w[2] * 1.0
    assert frame[6, 1, 2] == int(200 + share * (100 - 200) + 0.5)
    apply_sheen(frame, np.zeros((6, 4), np.uint8), 4, w, (100, 100, 100))   # nothing covered: no change


def test_bad_sheen_in_a_calibration_file_is_one_clear_error():
    doc = json.loads(calib.PATH.read_text())
    bad = copy.deepcopy(doc)
    bad["tape_sheen"]["left"]["k"] = -1.0
    with pytest.raises(ConfigError, match="tape sheen: k -1.0 must be in 0..4"):
        calib.parse_calibration(bad, "bad.json")
    with pytest.raises(ConfigError):
        check_sheen(1.0, float("nan"))
    assert calib.parse_calibration({k: v for k, v in doc.items() if k != "tape_sheen"}).look["left"].sheen_k == 0.0


def test_the_fit_refuses_the_scoring_folders(tmp_path):
    for held in (config.REAL_TEST_DIR, config.REAL_CROSSDAY_DIR):
        with pytest.raises(ConfigError, match="a scoring folder"):
            ts.real_profile([tmp_path / held], "left")
