"""The stereo-geometry study: floor matches between the lenses, the disparity fit, the geometry it
implies, and the right-lens probe — checked on frames rendered with known geometry."""
from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError, DataError
from lib.sim.camera import GEOMETRY, StereoCamera
from lib.sim.track import load_track
from lib.study import stereo_geometry as sg
from lib.study import stereo_study as ss
from lib.study.calibration_features import frame_features
from lib.study.format_study import real_format


def _pairs(geometry=None, shift_px: float = 0.0, n: int = 30) -> list:
    """``n`` stereo pairs of crops in the real format, rendered along the paper track (headings varied)."""
    trk = load_track("paper")
    cam = StereoCamera(trk, geometry=geometry)
    out = []
    with sg.right_lens_shift(shift_px):
        for k, s in enumerate(np.linspace(0.0, trk.length, n, endpoint=False)):
            x, y, yaw = trk.pose(s)
            left, right = cam.render_stereo(x, y, yaw + 0.1 * np.sin(k))
            out.append((real_format(left[None])[0], real_format(right[None])[0]))
    return out


def _matches(geometry=None, shift_px: float = 0.0, n: int = 30) -> list:
    """Floor matches of :func:`_pairs`."""
    return [sg.floor_matches(a, b) for a, b in _pairs(geometry, shift_px, n)]


def _tape_rows(pairs) -> list:
    out = []
    for a, b in pairs:
        fa, fb = frame_features(a), frame_features(b)
        if fa is not None and fb is not None:
            out.append((fa["rows"], fb["rows"]))
    return out


@pytest.fixture(scope="module")
def renderer_pairs():
    return _pairs()


@pytest.fixture(scope="module")
def renderer_fit(renderer_pairs):
    return sg.fit_stereo([sg.floor_matches(a, b) for a, b in renderer_pairs])


def test_the_tapes_disparity_recovers_the_renderers_geometry_and_a_turned_right_lens(renderer_pairs, renderer_fit):
    offset = GEOMETRY.cy("right") - GEOMETRY.cy("left")
    t = sg.tape_disparity(_tape_rows(renderer_pairs), renderer_fit["vertical_offset_px"])
    assert t["pairs"] >= 25
    assert t["disparity_per_row"] == pytest.approx(config.ZED_BASELINE / GEOMETRY.height, rel=0.01)
    assert t["disparity_zero_row"] == pytest.approx(GEOMETRY.horizon_row("left"), abs=1.0)
    turned = sg.tape_disparity(_tape_rows(_pairs(shift_px=-10.0, n=12)), offset)
    assert turned["disparity_at_row_300_px"] - t["disparity_at_row_300_px"] == pytest.approx(10.0, abs=1.0)
    with pytest.raises(DataError, match="tape in both lenses"):
        sg.tape_disparity([], offset)


def test_the_fit_recovers_the_renderers_own_stereo_geometry(renderer_fit):
    f = renderer_fit
    assert f["pairs"] == 30 and f["points"] > 1000
    assert f["disparity_per_row"] == pytest.approx(config.ZED_BASELINE / GEOMETRY.height, rel=0.03)
    assert f["disparity_zero_row"] == pytest.approx(GEOMETRY.horizon_row("left"), abs=2.0)
    assert f["vertical_offset_px"] == pytest.approx(GEOMETRY.cy("right") - GEOMETRY.cy("left"), abs=1.0)
    assert abs(f["roll_deg"]) < 0.3 and f["disparity_rms_px"] < 3.0
    g = sg.implied_geometry(f)
    assert g["height_m"] == pytest.approx(GEOMETRY.height, rel=0.03) and abs(g["right_shift_px"]) < 1.5


def test_a_higher_camera_and_a_turned_right_lens_are_recovered(renderer_fit):
    geometry = replace(GEOMETRY, height=0.275)
    f = sg.fit_stereo(_matches(geometry, shift_px=-18.0))
    g = sg.implied_geometry(f)
    assert g["height_m"] == pytest.approx(0.275, rel=0.03)
    assert g["right_shift_px"] == pytest.approx(-18.0, abs=1.5)
    # the renderer's check corrects the slope's small bias: closer to the truth than uncorrected
    sim = {**renderer_fit, "renderer": {"disparity_per_row": config.ZED_BASELINE / GEOMETRY.height}}
    spec = ss.probe_specs(f, sim)["height+shift"]
    assert abs(spec["height_m"] - 0.275) <= abs(g["height_m"] - 0.275) + 1e-4
    assert spec["tape_width_m"] == pytest.approx(load_track("paper").line_width * spec["height_m"] / GEOMETRY.height,
                                                 abs=1e-4)


def test_right_lens_shift_moves_only_the_right_lens_and_is_undone():
    trk = load_track("paper")
    cam = StereoCamera(trk)
    x, y, yaw = trk.pose(1.0)
    rng = lambda: np.random.default_rng(3)  # noqa: E731  (the same sensor noise each time)
    left0, right0 = cam.render(x, y, yaw, "left", rng=rng()), cam.render(x, y, yaw, "right", rng=rng())
    with sg.right_lens_shift(-12.0):
        left1, right1 = cam.render(x, y, yaw, "left", rng=rng()), cam.render(x, y, yaw, "right", rng=rng())
    assert np.array_equal(left0, left1) and not np.array_equal(right0, right1)
    assert np.array_equal(cam.render(x, y, yaw, "right", rng=rng()), right0)
    # the floor content moved left by about 12 columns
    rows = slice(250, 340)
    a, b = right0[rows].astype(np.float32).mean(axis=(0, 2)), right1[rows].astype(np.float32).mean(axis=(0, 2))
    lags = range(0, 25)
    best = min(lags, key=lambda k: float(np.mean((a[k + 40:600] - b[40:600 - k]) ** 2)))
    assert abs(best - 12) <= 2
    for bad in (float("nan"), 100.0, "3"):
        with pytest.raises(ConfigError, match="right_lens_shift"):
            with sg.right_lens_shift(bad):
                pass


def test_walls_above_crops_texture_the_right_lens_top_rows_and_are_undone():
    from lib.sim import camera as simcam
    from lib.sim.camera import camera_for
    from lib.study.realstats import texture_bands
    trk = load_track("paper")
    poses = [trk.pose(s) for s in np.linspace(0.0, trk.length, 6, endpoint=False)]

    def crops(lens):
        cam = camera_for(trk)
        return real_format(np.stack([cam.render(*p, lens, rng=np.random.default_rng(0)) for p in poses]))
    before = crops("right")
    assert texture_bands(before)[0]["row_std"] < 3.0                 # the plain band
    with sg.walls_above_crops(0.8):
        inside = crops("right")
        assert simcam.WALL_ROW0 == 140
    top = texture_bands(inside)[0]
    assert top["row_std"] > 20.0 and top["edge_share"] > 0.02
    assert simcam.WALL_ROW0 == 165 and np.array_equal(crops("right"), before)
    with pytest.raises(ConfigError, match="walls_above_crops: top"):
        with sg.walls_above_crops(0.5):
            pass


def test_fit_stereo_recovers_exact_synthetic_matches_despite_outliers():
    rng = np.random.default_rng(0)
    du, dv = (-60.0, 0.44, 0.02), (17.0, -0.002, 0.008)
    pairs = []
    for _ in range(20):
        uL, vL = rng.uniform(0, 640, 100), rng.uniform(190, 360, 100)
        d = du[0] + du[1] * vL + du[2] * uL
        e = dv[0] + dv[1] * vL + dv[2] * uL
        d[:8] += rng.uniform(20, 40, 8)                      # mirror images, matched elsewhere
        pairs.append(np.c_[uL, vL, uL - d, vL + e])
    f = sg.fit_stereo(pairs, boot=4)
    assert np.allclose(f["disparity_coef"], du, atol=1e-6) and np.allclose(f["vertical_coef"], dv, atol=1e-6)
    assert f["disparity_zero_row"] == pytest.approx(-(du[0] + du[2] * 320) / du[1])
    assert f["roll_deg"] == pytest.approx(np.degrees(np.arctan2(du[2], du[1])))
    assert set(f["sd"]) >= {"disparity_per_row", "disparity_zero_row"}
    with pytest.raises(DataError, match="stereo pairs"):
        sg.fit_stereo([pairs[0], None])


def test_pair_indices_pairs_each_left_frame_with_a_right_frame_within_4_ms():
    stamps_ns = np.array([0, 2, 40, 47, 80, 83], np.int64) * 1_000_000
    log = SimpleNamespace(camera=np.array(["left", "right"] * 3), stamps_ns=stamps_ns)
    assert sg.pair_indices(log) == [(0, 1), (4, 5)]      # 40 ms and 47 ms are 7 ms apart
    assert sg.pair_indices(SimpleNamespace(camera=np.array(["left"]), stamps_ns=stamps_ns[:1])) == []


def test_bad_input_gets_one_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="left crop"):
        sg.floor_matches(np.zeros((360, 640, 3), np.uint8), np.zeros((224, 224, 3), np.uint8))
    grey = np.full((config.REAL_SIZE, config.REAL_SIZE, 3), 128, np.uint8)
    assert sg.floor_matches(grey, grey) is None
    with pytest.raises(ConfigError, match="scoring folder"):
        sg.folder_stereo(tmp_path / config.REAL_TEST_DIR)
    with pytest.raises(DataError, match="slope"):
        sg.implied_geometry({"disparity_per_row": 0.0, "disparity_zero_row": 150.0, "vertical_offset_px": 0.0})
    bad = tmp_path / "study.json"
    bad.write_text(json.dumps({"rows": []}))
    with pytest.raises(DataError, match="study.json"):
        ss.load_export(bad)
    with pytest.raises(DataError, match="missing.json"):
        ss.load_export(tmp_path / "missing.json")
    with pytest.raises(ConfigError, match="frames"):
        ss.main(["--frames", "1"])
    with pytest.raises(ConfigError, match="unknown probe 'bogus'"):
        ss.main(["--probes", "bogus"])
    with pytest.raises(ConfigError, match="height tape"):
        ss.height_checks({"tape": 3.0}, tmp_path)


def test_the_committed_study_loads_and_holds_the_real_and_simulated_fits():
    doc = ss.load_export()
    sources = [f["source"] for f in doc["fits"]]
    assert set(config.REAL_TRAIN_DIRS[i].split("/")[-1] for i in range(2)) <= set(sources)
    assert any(s.startswith("sim ") for s in sources)
    assert doc["data_version"] and doc["command"].startswith("python -m lib.study.stereo_study")
    assert all("tape" in f for f in doc["fits"]) and {c["height"] for c in doc["checks"]} >= {"renderer", "tape"}
    # every probe at every seed of the command, beside the calibrated row of that seed
    seeds = {r["seed"] for r in doc["rows"]}
    for seed in seeds:
        assert {r["probe"] for r in doc["rows"] if r["seed"] == seed} == {"as calibrated", *ss.PROBE_NAMES}
    for row in doc["rows"]:
        assert np.isfinite(row["test_mse_rad2"]) and np.isfinite(row["october_mse_rad2"])


def test_the_figure_draws_the_fits_and_the_probe_rows(renderer_pairs, renderer_fit):
    import matplotlib.pyplot as plt
    tape = sg.tape_disparity(_tape_rows(renderer_pairs[:10]), renderer_fit["vertical_offset_px"])
    fit = {**renderer_fit, "source": "rendered", "tape": tape}
    rows = [{"probe": "as calibrated", "test_left_mse_rad2": 0.01, "test_right_mse_rad2": 0.02,
             "october_mse_rad2": 0.007}]
    fig = ss.figure([fit], rows)
    assert len(fig.axes) == 3 and fig.axes[0].get_xlabel().startswith("row")
    assert len(ss.figure([fit]).axes) == 2
    plt.close("all")
    table = ss.fit_table([fit])
    assert table[0]["tape_per_row"] == tape["disparity_per_row"]
    assert table[0]["height_from_corners_m"] == pytest.approx(config.ZED_BASELINE / fit["disparity_per_row"])

