"""lib.study.detector_view: the detector's contour (extent, widths, centres), its frame-to-frame
jitter, the tape by distance in 224x224 crops, the tape-width track and the command line."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError
from lib.sim.track import load_track
from lib.study import detector_view as dv

RED = tuple(int(v) for v in cv2.cvtColor(np.uint8([[[170, 200, 160]]]), cv2.COLOR_HSV2BGR)[0, 0])
"""A BGR red inside the authors' HSV window (hue 170, S 200, V 160)."""
GREY = (120, 120, 120)


def bar_frame(centre_col: int, width: int = 20, top: int = 250) -> np.ndarray:
    """A grey 640x360 frame with a vertical red bar ``width`` px wide centred at ``centre_col``
    from row ``top`` to the bottom."""
    frame = np.full((config.FRAME_H, config.FRAME_W, 3), GREY, np.uint8)
    left = centre_col - width // 2
    frame[top:, left:left + width] = RED
    return frame


def test_contour_features_measure_a_known_bar():
    f = dv.contour_features(bar_frame(300, width=20, top=250))
    assert f["found"] and f["top_row"] == 250
    assert abs(f["e_px"] - 20.5) <= 1.5     # 320 - centroid column (299.5; the 6x6 closing shifts 1 px)
    for r in dv.ROWS:                                       # the mask's blur: about 1 px a side
        assert 20 < f[f"width{r}_px"] <= 23 and f[f"centre{r}_px"] == pytest.approx(20.5, abs=1.5)
    none = dv.contour_features(np.full((360, 640, 3), GREY, np.uint8))
    assert not none["found"] and np.isnan(none["e_px"]) and np.isnan(none["top_row"])


def test_contour_rows_beyond_the_bar_are_missing():
    f = dv.contour_features(bar_frame(320, top=300))
    assert np.isnan(f["width270_px"]) and 20 < f["width310_px"] <= 23


def test_view_stats_jitter_of_a_sideways_shake_and_gaps():
    a = 3                                                   # px, alternating sideways shake
    frames = [bar_frame(300 + (a if k % 2 else -a)) for k in range(12)]
    stamps = np.arange(12) * 0.04
    s = dv.view_stats(frames, stamps)
    assert s["frames"] == 12 and s["found_%"] == 100.0 and s["reach270_%"] == 100.0
    assert s["e_px_jitter"] == pytest.approx(1.4826 * 2 * a, abs=0.2)
    assert s["width310_px_jitter"] == 0.0 and s["top_row_jitter"] == 0.0
    steady = dv.view_stats([bar_frame(300)] * 5, np.arange(5) * 0.04)
    assert steady["e_px_jitter"] == 0.0
    gaps = dv.view_stats(frames, np.arange(12) * 0.1)       # every step longer than 60 ms
    assert np.isnan(gaps["e_px_jitter"])
    with pytest.raises(ConfigError, match="at least 3"):
        dv.view_stats(frames[:2], stamps[:2])
    with pytest.raises(ConfigError, match="one stamp each"):
        dv.view_stats(frames, stamps[:5])


def test_band_stats_of_a_bar_in_a_crop():
    crop = np.full((224, 224, 3), GREY, np.uint8)
    crop[100:, 100:110] = RED
    bands = {b["band"]: b for b in dv.band_stats([crop, crop])}
    assert bands["40-80"]["tape_px_per_frame"] == 0 and np.isnan(bands["40-80"]["in_window"])
    assert bands["80-120"]["tape_px_per_frame"] == 20 * 10
    assert bands["160-200"]["width_px"] == 10 and bands["160-200"]["in_window"] == 1.0
    assert bands["200-224"]["S"] == pytest.approx(200, abs=2) and bands["200-224"]["hue"] == pytest.approx(170, abs=1)
    pooled = dv.pooled([{"frames": 1, "x": 1.0, "bands": [{"band": "a", "v": 1.0}]},
                        {"frames": 3, "x": 3.0, "bands": [{"band": "a", "v": float("nan")}]}])
    assert pooled == {"frames": 4, "x": 2.5, "bands": [{"band": "a", "v": 1.0}]}


def test_width_track_changes_only_the_tape():
    base, t = load_track("paper"), dv.width_track(0.032)
    assert t.line_width == 0.032 and t.lane_width == base.lane_width
    assert t.border_width == base.border_width and t.length == pytest.approx(base.length)
    assert t.key != base.key                                # its own floor texture
    with pytest.raises(ConfigError, match="tape width"):
        dv.width_track(0.0)


def test_a_width_set_is_recorded_with_that_tape(tmp_path):
    from lib.data.sources import load_logs
    bags = dv.record_width_set(0.032, tmp_path / "w", frames=12, profile=config.get_profile("smoke"))
    (log,) = load_logs(bags, "left")
    assert len(log) == 12
    thin = dv.sim_view(bags)
    wide = dv.sim_view(dv.record_width_set(0.048, tmp_path / "v", frames=12,
                                           profile=config.get_profile("smoke")))
    assert thin["width350_px"] < wide["width350_px"]


@pytest.mark.parametrize("args, message", [(["--widths", "-1"], "tape width"),
                                           (["--frames", "2"], "--frames 2")])
def test_cli_bad_arguments_are_one_line(capsys, args, message):
    assert dv._cli(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_cli_needs_the_real_data(capsys, monkeypatch):
    monkeypatch.delenv("RACECAR_REAL_DATA", raising=False)
    monkeypatch.setattr(config, "real_data_root", lambda: None)
    assert dv._cli(["--widths"]) == 2
    assert "RACECAR_REAL_DATA" in capsys.readouterr().err


def test_the_export_reads_back_and_a_missing_one_is_named(tmp_path):
    from lib.errors import DataError
    row = {"frames_of": "x", "lens": "left", "bands": [{"band": "40-80"}]}
    path = dv.export([row], config.get_profile("smoke"), tmp_path / "v.json")
    assert dv.load_export(path)["rows"] == [row]
    with pytest.raises(DataError, match="nothing.json"):
        dv.load_export(tmp_path / "nothing.json")
    (tmp_path / "bad.json").write_text('{"rows": [{"lens": "left"}]}')
    with pytest.raises(DataError, match="malformed"):
        dv.load_export(tmp_path / "bad.json")


def test_band_figure_draws_the_chosen_kinds_with_units():
    import matplotlib
    matplotlib.use("Agg")
    bands = [{"band": "40-80", "tape_px_per_frame": 1.0, "in_window": 0.5, "S": 60.0, "V": 120.0},
             {"band": "80-120", "tape_px_per_frame": 2.0, "in_window": 0.6, "S": 70.0, "V": 110.0}]
    rows = [{"frames_of": "real run", "kind": "real", "bands": bands},
            {"frames_of": "sim set", "kind": "set", "bands": bands},
            {"frames_of": "sim width", "kind": "width", "bands": bands}]
    fig = dv.band_figure(rows)
    axes = fig.axes
    assert len(axes) == 4 and all(ax.get_ylabel() and ax.get_xlabel() for ax in axes)
    assert [ln.get_label() for ln in axes[0].get_lines()] == ["real run", "sim set"]
    with pytest.raises(ConfigError, match="no rows"):
        dv.band_figure(rows, kinds=("other",))
