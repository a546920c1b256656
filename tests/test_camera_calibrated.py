"""The calibrated camera (issue 12): the renderer reads lib/sim/calibration.json, renders at any
known geometry, and the real-frame pipeline recovers that geometry from its frames."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from lib.sim.track import load_track
from lib import config
from lib.cli import main
from lib.errors import ConfigError
from lib.sim import camera as C
from lib.sim.calib import PATH, CameraGeometry, load_calibration, parse_calibration
from lib.sim.lighting import VARIED, Lighting
from lib.study.calibration import synthetic_check

cv2.setNumThreads(1)
KNOWN = CameraGeometry(height=0.27, fx=350.0, fy=350.0, cx=320.0, cy_left=180.0, cy_right=195.0,
                       pitch=math.radians(2.0))
"""A geometry far from the calibrated one: 0.27 m high, pitched 2° down, the right lens's
principal point 15 px lower."""


def test_the_renderer_uses_the_calibration_file():
    doc = json.loads(PATH.read_text())
    cal = load_calibration()
    g, cam = cal.geometry, doc["camera"]
    assert g.height == pytest.approx(cam["height_m"]["value"]) and 0.22 < g.height < 0.25
    assert cam["fx_px"]["prior"] is True and g.fx == cam["fx_px"]["value"]
    bvr = {lens: cam["horizon_row"][lens]["border_vanishing_row"]["median"] for lens in ("left", "right")}
    assert g.cy_left == 180.0 and g.cy_right - g.cy_left == pytest.approx(bvr["right"] - bvr["left"])
    assert 15 < g.cy_right - g.cy_left < 25            # the right lens's horizon ≈ 20 px lower
    assert (C.CAM_HEIGHT, C.FX, C.CY, C.CY_LENS["right"]) == (g.height, g.fx, g.cy_left, g.cy_right)
    assert C.HORIZON_ROW == {lens: g.horizon_row(lens) for lens in ("left", "right")}
    for lens in ("left", "right"):
        look = cal.look[lens]
        assert look.tape_hue == pytest.approx(doc["tape"][lens]["hue_unwrapped"]["mean"])
        assert look.floor_val == pytest.approx(doc["floor"][lens]["mean_val"])
    assert cal.jpeg_quality == doc["jpeg"]["quality"] == 85
    # the lighting box's brightness comes from the real per-frame floor brightness spread
    spread = np.mean([doc["lighting"][k]["per_frame_mean_val"]["p95"] - doc["lighting"][k]["per_frame_mean_val"]["p5"]
                      for k in ("left", "right")])
    assert VARIED["brightness"][1] == pytest.approx(spread / 2, abs=0.1)
    # the right lens: greener, bluish-less white balance from the real floor colours
    gains = C.lens_gains("right")
    assert gains[1] == 1.0 and gains[2] < 1.0


def test_a_bad_calibration_file_is_one_config_error(tmp_path):
    with pytest.raises(ConfigError, match="schema"):
        parse_calibration({"schema": "other"})
    with pytest.raises(ConfigError, match="missing"):
        parse_calibration({"schema": "racecar-il calibration 1", "camera": {}})
    bad = tmp_path / "c.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="cannot read"):
        load_calibration(bad)


@pytest.fixture(scope="module")
def recovered():
    # the tape's sheen off: it pales the far tape and biases the fit's horizons up
    # (test_calibration.test_the_fitted_tape_moves_the_fitted_horizon); the geometry fit is held here
    # and the tape drawn 0.048 m wide, the fit's design case: the fitted 0.038 m tape leaves fewer
    # rows wide enough for the width residuals (with both: about -2.2 / -2.6 px)
    return synthetic_check(n=50, seed=1, geometry=KNOWN, sheen=False,
                           track=load_track("paper").with_line_width(0.048))


def test_synthetic_check_recovers_a_known_geometry(recovered):
    truth, fit, err = recovered["truth"], recovered["fit"], recovered["error"]
    assert truth["height_m"] == 0.27
    assert truth["horizon_row_left"] == pytest.approx(180 - 350 * math.tan(math.radians(2.0)))
    assert truth["horizon_row_right"] - truth["horizon_row_left"] == pytest.approx(15.0)
    assert fit["n_pairs"] >= 30 and fit["rms_centre_px"] < 2.5
    assert abs(err["height_m"]) < 0.03 * 0.27                        # within 3 % (measured +1.2 %)
    assert abs(err["horizon_row_left"]) < 2.0 and abs(err["horizon_row_right"]) < 2.0   # (-1.1, -1.0)
    pitch = fit["values"]["pitch_deg_left"]
    assert pitch == pytest.approx(2.0, abs=0.3)                     # (2.18)
    # the tape is drawn at its true width: the fit's width is within 10 % (it was ~0.055 for 0.048)
    assert abs(err["tape_width_m"]) < 0.1 * truth["tape_width_m"]
    for lens in ("left", "right"):                                   # blur-free border vanishing rows
        bh = fit["border_horizon"][lens]
        assert bh["n"] >= 20 and bh["median"] == pytest.approx(truth[f"horizon_row_{lens}"], abs=1.0)


def test_geometry_arguments_move_the_view():
    track = C.load_track("oval")
    x, y, h = track.pose(1.0)
    plain = Lighting()
    default, known = C.StereoCamera(track), C.StereoCamera(track, geometry=KNOWN)
    assert known.geometry is KNOWN and default.geometry == C.GEOMETRY
    assert known._view["right"]["r0"] == math.floor(KNOWN.horizon_row("right")) + 1
    for cam in (default, known):
        g = cam.geometry
        u, v, _ = cam.project(np.array([x + 3.0]), np.array([y]), 0.0, x - C.CAM_X, y, 0.0, "left")
        # a floor point 3 m ahead of a level lens shows at cy + fy h / 3 (pitched: by the rotation)
        want = g.cy_left + g.fy * math.tan(math.atan(g.height / 3.0) - g.pitch)
        assert v[0] == pytest.approx(want, abs=1e-6)
    assert not np.array_equal(default.render(x, y, h, "left", plain), known.render(x, y, h, "left", plain))


def test_motion_blur_and_determinism():
    cam = C.StereoCamera("oval")
    x, y, h = cam.track.pose(2.0)
    light = Lighting.sample(config.make_rng(3, "l"))
    still = cam.render(x, y, h, "left", light, config.make_rng(1, "n"))
    moving = cam.render(x, y, h, "left", light, config.make_rng(1, "n"), speed=config.SPEED_HIGH)
    again = cam.render(x, y, h, "left", light, config.make_rng(1, "n"), speed=config.SPEED_HIGH)
    assert np.array_equal(moving, again)                     # same seed, same frame
    diff = np.abs(moving.astype(int) - still).max(axis=2)
    first = cam._view["left"]["blur"][0][0]
    assert not diff[:first].any() and diff[first:].any()      # only the lower rows blur
    # blur smooths: the lower rows lose vertical gradient energy
    gy = lambda f: np.abs(np.diff(f[300:350].astype(int), axis=0)).mean()   # noqa: E731
    assert gy(moving) < gy(still)


def test_jpeg_roundtrip_is_the_recorders_quality():
    frame = C.camera_views("oval")["left"]
    out = C.jpeg_roundtrip(frame)
    assert out.shape == frame.shape and not np.array_equal(out, frame)
    assert np.array_equal(out, C.jpeg_roundtrip(frame))
    assert np.abs(out.astype(int) - frame).mean() < 4


def test_calibrate_command_refuses_a_folder_that_is_not_the_data_root(tmp_path, capsys):
    assert main(["calibrate", "--real", str(tmp_path)]) == 2
    assert "not the authors' data root" in capsys.readouterr().err


def test_appearance_histograms_and_table():
    import matplotlib

    matplotlib.use("Agg")
    from lib.study.sim_vs_real import HEADLINE, HIST_PANELS, appearance_histograms, appearance_table
    from lib.study.realstats import image_stats

    views = C.camera_views("oval")
    sim = {lens: image_stats([views[lens]] * 2) for lens in ("left", "right")}
    fig = appearance_histograms(sim, sim)
    axes = fig.get_axes()
    assert len(axes) == 2 * len(HIST_PANELS)
    assert all(ax.get_xlabel() and ax.get_ylabel() for ax in axes)
    rows = appearance_table(sim, sim, varied=sim)
    assert len(rows) == 2 * len(HEADLINE) and set(rows[0]) == {"statistic", "lens", "real", "sim", "varied"}
    share = next(r for r in rows if r["statistic"].startswith("tape share") and r["lens"] == "left")
    assert share["real"] == share["sim"] == pytest.approx(sim["left"]["tape"]["share_in_window_core"], abs=1e-3)
