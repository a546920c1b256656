"""The camera-motion study: the rigid fit recovers known motions (synthetic and rendered), the two
lenses' agreement separates signal from noise, the shake probe does what it says, bad input gets
one line, and the committed study is complete."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from lib.errors import ConfigError
from lib.sim import camera as simcam
from lib.sim.camera import GEOMETRY, StereoCamera
from lib.sim.track import load_track
from lib.study import camera_motion as cm
from lib.study import camera_shake as cs
from lib.study.format_study import real_format


def _floor_points(n: int = 150, seed: int = 0, lens: str = "left"):
    """Random floor points (X 0.5-2.4 m ahead, Y ±0.8 m) and their first-frame pixels."""
    rng = np.random.default_rng(seed)
    X, Y = rng.uniform(0.5, 2.4, n), rng.uniform(-0.8, 0.8, n)
    cy = GEOMETRY.cy_left if lens == "left" else GEOMETRY.cy_right
    return X, Y, np.c_[GEOMETRY.cx - GEOMETRY.fx * Y / X, cy + GEOMETRY.fy * GEOMETRY.height / X]


@pytest.mark.parametrize("lens", ["left", "right"])
def test_fit_recovers_a_synthetic_motion_despite_outliers(lens):
    X, Y, uv0 = _floor_points(lens=lens)
    cy = GEOMETRY.cy_left if lens == "left" else GEOMETRY.cy_right
    truth = (*cm.lens_step(0.025, 0.012, lens), 0.012, math.radians(0.2), math.radians(-0.15))
    uv1 = np.c_[cm.project(truth, X, Y, GEOMETRY, cy)]
    fit = cm.fit_motion(uv0, uv1, lens=lens)
    assert np.allclose([fit[k] for k in cm.PARAMS], truth, atol=2e-6)
    # a tenth of the matches land anywhere: the robust weights keep the fit
    bad = np.random.default_rng(1).choice(len(X), 15, replace=False)
    uv1[bad] += np.random.default_rng(2).normal(0.0, 8.0, (15, 2))
    fit = cm.fit_motion(uv0, uv1, lens=lens)
    assert np.allclose([fit[k] for k in cm.PARAMS[2:]], truth[2:], atol=1.5e-4)
    assert fit["forward_m"] == pytest.approx(truth[0], abs=5e-4)


@pytest.fixture(scope="module")
def rendered():
    """Pairs of crops rendered at known poses: a straight step, a turning step, a pitched second
    frame (0.3 deg down); at two places on the paper track."""
    trk = load_track("paper")
    level = StereoCamera(trk, geometry=GEOMETRY)
    pitched = StereoCamera(trk, geometry=replace(GEOMETRY, pitch=math.radians(0.3)))
    out = []
    for s0 in (0.0, 4.0):
        x, y, yaw = trk.pose(s0)
        for arc, psi, cam, pitch in ((0.02, 0.0, level, 0.0), (0.02, 0.012, level, 0.0), (0.02, 0.0, pitched, 0.3)):
            x1, y1 = x + arc * math.cos(yaw + psi / 2), y + arc * math.sin(yaw + psi / 2)
            a, b = real_format(np.stack([level.render(x, y, yaw), cam.render(x1, y1, yaw + psi)]))
            out.append({"arc": arc, "yaw": psi, "pitch_deg": pitch, "fit": cm.pair_motion(a, b)})
    return out


def test_rendered_pairs_give_the_yaw_and_the_pitch(rendered):
    for case in rendered:
        fit = case["fit"]
        assert fit is not None and fit["points"] >= 50
        assert fit["yaw_rad"] == pytest.approx(case["yaw"], abs=0.1 * case["yaw"] + 1e-3)
        assert math.degrees(fit["pitch_rad"]) == pytest.approx(case["pitch_deg"], abs=0.06)
        assert abs(math.degrees(fit["roll_rad"])) < 0.1


def test_rendered_forward_step_reads_low(rendered):
    """The module docstring's caveat: the step is under the truth on the renderer's bare floor."""
    ratios = [c["fit"]["forward_m"] / cm.lens_step(c["arc"], c["yaw"])[0] for c in rendered]
    assert all(0.3 < r < 1.0 for r in ratios), ratios


def test_lens_agreement_separates_signal_and_noise():
    rng = np.random.default_rng(0)
    n = 4000
    common = {k: rng.normal(0.0, 0.01, n) for k in cm.PARAMS}
    left = {"dt_s": np.full(n, 0.04), **{k: v + rng.normal(0.0, 0.005, n) for k, v in common.items()}}
    right = {"dt_s": np.full(n, 0.04), **{k: v + rng.normal(0.0, 0.005, n) for k, v in common.items()}}
    left["pitch_rad"][:10] = np.nan                                   # skipped pairs drop out
    out = cm.lens_agreement(left, right)
    assert out["pairs"] == n - 10
    assert out["forward_m"]["signal"] == pytest.approx(0.01, rel=0.05)
    assert out["forward_m"]["noise"] == pytest.approx(0.005, rel=0.05)
    assert out["pitch_deg"]["r"] == pytest.approx(0.8, abs=0.03)      # 0.01² / (0.01² + 0.005²)
    assert out["pitch_px"] == pytest.approx(0.01 * GEOMETRY.fy, rel=0.05)


def test_shake_frame_moves_the_content_as_a_pitched_and_rolled_camera():
    img = np.zeros((360, 640, 3), np.uint8)
    img[250:254] = 255                                               # a horizontal bar
    out = cs.shake_frame(img, 0.5, 0.0)
    rows = np.flatnonzero(out[:, 320, 0] > 128)
    assert rows.mean() == pytest.approx(251.5 - GEOMETRY.fy * math.tan(math.radians(0.5)), abs=0.3)
    rolled = cs.shake_frame(img, 0.0, 2.0)                           # counter-clockwise: the right end rises
    left_end, right_end = (np.flatnonzero(rolled[:, c, 0] > 128).mean() for c in (100, 540))
    assert left_end - right_end == pytest.approx(440 * math.tan(math.radians(2.0)), abs=1.0)
    assert np.array_equal(cs.shake_frame(img, 0.0, 0.0), img)


def test_shaken_probe_shares_one_draw_per_pose_and_restores():
    trk = load_track("paper")
    cam = StereoCamera(trk)
    x, y, yaw = trk.pose(1.0)
    plain = {lens: cam.render(x, y, yaw, lens, rng=np.random.default_rng(5)) for lens in ("left", "right")}
    original = simcam.StereoCamera.render
    with cs.shaken(0.2, 0.3, seed=7):
        got = {lens: cam.render(x, y, yaw, lens, rng=np.random.default_rng(5)) for lens in ("left", "right")}
    assert simcam.StereoCamera.render is original
    from lib import config
    rng = config.make_rng(7, "camera-shake")
    angles = (rng.normal(0.0, 0.2), rng.normal(0.0, 0.3))
    for lens in ("left", "right"):
        assert np.array_equal(got[lens], cs.shake_frame(plain[lens], *angles))
    with pytest.raises(ConfigError, match="shaken: roll"):
        with cs.shaken(0.1, -1.0):
            pass


def test_bad_input_gets_one_line(capsys):
    crops = np.zeros((3, 224, 224, 3), np.uint8)
    with pytest.raises(ConfigError, match="not in time order"):
        cm.run_motion(crops, [0.0, 0.04, 0.02])
    with pytest.raises(ConfigError, match="3 crops and 2 stamps"):
        cm.run_motion(crops, [0.0, 0.04])
    with pytest.raises(ConfigError, match="two \\(K, 2\\) arrays"):
        cm.fit_motion(np.zeros((5, 2)), np.zeros((4, 2)))
    with pytest.raises(ConfigError, match="lens must be"):
        cm.fit_motion(np.zeros((5, 2)), np.zeros((5, 2)), lens="middle")
    _, _, uv0 = _floor_points(n=5)
    assert cm.fit_motion(uv0, uv0) is None                           # too few points
    assert cm._cli(["--frames", "10"]) == 2                            # one line, exit 2
    grey = np.full((2, 224, 224, 3), 120, np.uint8)                  # nothing to track
    out = cm.run_motion(grey, [0.0, 0.04])
    assert np.isnan(out["pitch_rad"]).all()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--frames 10" in err[0]


def test_the_committed_study():
    doc = cm.load_export()
    sources = [r["source"] for r in doc["rows"]]
    assert sources == ["real PD run", "real person run", "sim pd_train (recorded set)",
                       "sim human_ccw (recorded set)"]
    for r in doc["rows"]:
        assert r["pairs"] > 300 and all(math.isfinite(r[k]["signal"]) for k in ("pitch_deg", "roll_deg", "yaw_deg"))
        assert len(r["series"]["pitch"]) == r["frames"] - 1
    assert [r["source"] for r in doc["shake"]][0] == "real PD run" and len(doc["shake"]) == 5
    assert [r["seed"] for r in doc["shake"]] == [None, None, 0, 1, 2]
    assert [r["seed"] for r in doc["labels"]] == [None, 0, 1, 2]
    assert doc["labels"][0]["probe"] == "as calibrated" and doc["labels"][0]["pitch_deg"] == 0.0
    assert len(cm.table(doc["rows"])) == 4 and len(cs.shake_table(doc["shake"])) == 5
    rows = cs.label_table(doc["labels"], {"mean_abs_rate": 0.7, "ac_0.2s": 0.8}, doc["shake"])
    assert rows[0]["labels"] == "real PD run" and rows[0]["e jitter px (stored format)"] == f"{doc['shake'][0]['e_jitter_px']:.2f}"
