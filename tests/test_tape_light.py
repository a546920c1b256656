"""The tape-light study: the tape's brightness against the floor's (lib.study.tape_light)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lib.errors import ConfigError, DataError
from lib.study import tape_light as tl


def crop(floor_v: int = 120, tape_v: int = 170) -> np.ndarray:
    """A 224x224 grey floor at ``floor_v`` with a red tape down the middle whose red channel is
    ``tape_v`` (its HSV V)."""
    img = np.full((224, 224, 3), floor_v, np.uint8)
    img[:, 100:112] = (int(tape_v * 0.53), int(tape_v * 0.5), tape_v)   # BGR, S about 128
    return img


def test_frame_levels_read_the_floor_and_the_tape_per_band():
    lv = tl.frame_levels([crop(120, 170), crop(90, 150), np.full((224, 224, 3), 120, np.uint8)])
    assert lv.shape == (3, 1 + len(tl.BANDS))
    assert list(lv[0]) == [120.0, 170.0, 170.0] and list(lv[1]) == [90.0, 150.0, 150.0]
    assert np.isnan(lv[2]).all()                                        # no tape: nothing read
    short = crop()
    short[:150, 100:112] = 120                                          # tape only in the near band
    assert np.isnan(tl.frame_levels([short])[0, 2]) and tl.frame_levels([short])[0, 1] == 170.0


def test_slow_share_separates_slow_and_fast_changes():
    t = np.arange(0, 60, 0.05)
    assert tl.slow_share(t, np.sin(2 * np.pi * t / 19.0)) > 0.95       # one lap in 19 s
    assert tl.slow_share(t, np.sin(2 * np.pi * t * 2.0)) < 0.05        # 2 Hz
    assert tl.slow_share(t[:100], t[:100]) is None                      # 5 s: too short


def test_follow_stats_measure_how_the_tape_follows_the_floor():
    rng = np.random.default_rng(0)
    floor = rng.normal(120, 15, 400)
    lv = np.stack([floor, 0.5 * floor + rng.normal(0, 1, 400), np.full(400, 100.0) + rng.normal(0, 5, 400)], axis=1)
    s = tl.follow_stats(lv, np.arange(400) * 0.04)
    assert s["near slope"] == pytest.approx(0.5, abs=0.02) and s["near r"] > 0.95
    assert abs(s["mid slope"]) < 0.1 and abs(s["mid r"]) < 0.2
    assert s["floor V sd"] == pytest.approx(15, rel=0.1) and s["frames"] == 400
    assert tl.follow_stats(lv)["floor slow share"] is None
    lv[5:, 1] = np.nan
    with pytest.raises(DataError, match="5 frames with floor and near tape"):
        tl.follow_stats(lv)


def test_the_mirror_probe_moves_the_tape_with_the_floor_under_it_and_restores():
    from lib.sim import camera
    from lib.sim.calib import load_calibration
    from lib.sim.camera import StereoCamera
    cal = load_calibration()
    painted = camera.paint_tape
    plain = StereoCamera("paper", seed=0, calibration=cal)
    tex = plain.texture
    base = painted(tex, cal.look["left"])
    with tl.mirrored(1.0):
        assert camera.paint_tape is not painted
        mirror = camera.paint_tape(tex, cal.look["left"])
    assert camera.paint_tape is painted
    with tl.mirrored(0.0):
        assert np.array_equal(camera.paint_tape(tex, cal.look["left"]), base)
    grey = tex.tape_floor.astype(np.float32).mean(axis=1)
    moved = mirror[tex.tape_idx].astype(np.float32).mean(axis=1) - base[tex.tape_idx].astype(np.float32).mean(axis=1)
    full = tex.tape_alpha > 0.99                                         # fully covered texels: +1x the deviation
    assert np.corrcoef(moved[full], grey[full] - grey.mean())[0, 1] > 0.95
    keep = np.ones(tex.image.shape[:2], bool)
    keep[tex.tape_idx] = False
    assert np.array_equal(mirror[keep], base[keep])                      # the floor itself is untouched
    with pytest.raises(RuntimeError), tl.mirrored(1.0):
        raise RuntimeError("boom")
    assert camera.paint_tape is painted                                  # restored after an error too
    with pytest.raises(ConfigError, match="beta 3"):
        with tl.mirrored(3.0):
            pass


def test_the_light_field_is_smooth_world_fixed_and_of_its_size():
    from types import SimpleNamespace
    tex = SimpleNamespace(image=np.zeros((1200, 1600, 3), np.uint8), res=0.005, key="k")
    f = tl.light_field(tex, 0.1, scale_m=3.0, seed=0)
    assert f.shape == (1200, 1600) and f.dtype == np.float32
    assert f.mean() == pytest.approx(1.0, abs=0.05) and f.std() == pytest.approx(0.1, rel=0.25)
    assert np.abs(np.diff(f, axis=1)).max() < 0.01                      # smooth over 5 mm texels
    assert np.array_equal(f, tl.light_field(tex, 0.1, scale_m=3.0, seed=0))
    assert not np.array_equal(f, tl.light_field(tex, 0.1, scale_m=3.0, seed=1))
    assert (tl.light_field(tex, 0.0) == 1.0).all()


def test_the_room_light_lights_floor_and_tape_of_both_lenses_and_restores():
    from lib.sim import camera, texture, world
    painted, gloss, camera_for = camera.paint_tape, texture.GLOSS, world.camera_for
    from lib.sim.track import load_track
    trk = load_track("paper")
    x, y, yaw = trk.pose(1.0, 0.0)
    plain = {lens: world.camera_for("paper").render(x, y, yaw, lens) for lens in ("left", "right")}
    with tl.room_light(0.15, 0.5):
        assert texture.GLOSS == pytest.approx(0.5 * gloss) and world.camera_for is not camera_for
        cam = world.camera_for("paper")
        lit = {lens: cam.render(x, y, yaw, lens) for lens in ("left", "right")}
        tex = cam.texture
        f = tl.light_field(tex, 0.15)
    assert camera.paint_tape is painted and texture.GLOSS == gloss and world.camera_for is camera_for
    for lens in ("left", "right"):
        assert not np.array_equal(lit[lens], plain[lens])
    with tl.room_light(0.15, 1.0):                                     # the painted texture is the plain one times the field
        img = camera.paint_tape(tex, camera.CALIBRATION.look["left"])
    base = painted(tex, camera.CALIBRATION.look["left"]).astype(np.float32)
    assert np.abs(img.astype(np.float32) - np.clip(base * f[..., None], 0, 255)).max() <= 1.0
    with pytest.raises(ConfigError, match="amplitude 0.9"):
        with tl.room_light(0.9):
            pass
    with pytest.raises(ConfigError, match="gloss_factor -1"):
        with tl.room_light(0.1, -1):
            pass


def test_candidates_are_scored_against_the_real_folders_and_the_best_is_picked():
    real_rows = [{"source": "real a", "lens": "left", **{k: 1.0 for k in tl.MATCH_SCALES}},
                 {"source": "real b", "lens": "left", **{k: 3.0 for k in tl.MATCH_SCALES}},
                 {"source": "real a", "lens": "right", **{k: 9.0 for k in tl.MATCH_SCALES}},
                 {"source": "sim", "lens": "left", **{k: 9.0 for k in tl.MATCH_SCALES}}]
    real = tl.real_reference(real_rows)
    assert real == {k: 2.0 for k in tl.MATCH_SCALES}
    row = {**real, "floor V sd": 5.0}
    assert tl.match_score(row, real) == pytest.approx(1.0)             # 3 levels = one unit
    study = {"light": [{"amplitude": 0.0, "score": 4.0}, {"amplitude": 0.1, "score": 1.5}, {"amplitude": 0.2, "score": 2.0}]}
    assert tl.best_light(study)["amplitude"] == 0.1
    assert tl.light_tag(0.09, 0.6) != tl.light_tag(0.09, 1.0)


def test_lag_corr_reads_a_series_against_itself_later():
    t = np.arange(0, 60, 0.04)
    assert tl.lag_corr(t, np.sin(2 * np.pi * t / 20.0), 1.0) == pytest.approx(np.cos(2 * np.pi / 20.0), abs=0.01)
    assert abs(tl.lag_corr(t, np.random.default_rng(0).normal(size=len(t)), 1.0)) < 0.1
    assert tl.lag_corr(t[:100], t[:100], 1.0) is None


def test_the_exposure_drifts_every_pixel_of_a_frame_alike_and_slowly():
    from tests.helpers import make_log
    log = make_log(3000, h=8, w=8, seed=0)                              # 120 s at 25 Hz
    log.images[:] = 100
    out = tl.exposure_logs([log], seed=0, sd=0.13, tau_s=4.0)[0]
    g = out.images.reshape(len(out), -1).astype(float)
    assert (g.max(axis=1) - g.min(axis=1) <= 1).all()                  # one gain per frame
    lv = np.log(g.mean(axis=1) / 100.0)
    assert lv.std() == pytest.approx(0.13, rel=0.5)
    t = out.stamps_ns / 1e9
    assert tl.lag_corr(t, lv, 1.0) == pytest.approx(np.exp(-1 / 4.0), abs=0.12)   # an OU process of 4 s
    again = tl.exposure_logs([log], seed=0, sd=0.13, tau_s=4.0)[0]
    assert np.array_equal(again.images, out.images) and np.array_equal(out.steering, log.steering)
    assert not np.array_equal(tl.exposure_logs([log], seed=1, sd=0.13, tau_s=4.0)[0].images, out.images)


def test_the_exposure_time_constant_comes_from_the_real_floor():
    rows = [{"source": "real a", "lens": "left", "floor ac 1s": 0.8}, {"source": "real b", "lens": "left", "floor ac 1s": 0.8},
            {"source": "real a", "lens": "right", "floor ac 1s": 0.1}, {"source": "sim", "lens": "left", "floor ac 1s": 0.1}]
    assert tl.exposure_tau_s({"rows": rows}) == pytest.approx(-1 / np.log(0.8))
    with pytest.raises(DataError, match="1 s apart is 1.000"):
        tl.exposure_tau_s({"rows": [{**rows[0], "floor ac 1s": 1.0}]})


def test_the_series_figure_plots_the_floor_and_the_tape_over_time(monkeypatch):
    import matplotlib
    matplotlib.use("Agg")
    from lib.data import sources
    from lib.study import recording
    from tests.helpers import make_log
    log = make_log(50, seed=0)
    log.images[:] = crop(120, 170)
    monkeypatch.setattr(recording, "ensure_datasets", lambda profile: {"pd_train": ["bag"]})
    monkeypatch.setattr(sources, "load_logs", lambda bags, camera: [log])
    fig = tl.series_figure(None, seconds=1.0)
    (ax,) = fig.axes
    lines = ax.get_lines()
    assert len(lines) == 3 and ax.get_xlabel().endswith(", s") and "V" in ax.get_ylabel()
    assert np.allclose(lines[0].get_ydata(), 120) and np.allclose(lines[1].get_ydata(), 170)
    assert lines[0].get_xdata().max() <= 1.0 and len(lines[0].get_xdata()) == 26    # 25 Hz: 0..1 s


def test_load_export_names_the_file(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"rows": [{"source": "real"}]}))
    with pytest.raises(DataError, match="x.json"):
        tl.load_export(bad)


def test_the_table_rounds_every_row():
    row = {"source": "s", "lens": "left", "floor V sd": 17.61, "floor slow share": None, "frames": 3,
           **{f"{b} {k}": v for b in tl.BANDS for k, v in (("tape V sd", 18.44), ("slope", 0.931), ("r", 0.889))}}
    t = tl.table({"rows": [row]})[0]
    assert t["floor V sd"] == 17.6 and t["floor: share of variance over 5 s"] == ""
    assert t["near tape on floor: slope / r"] == "0.93 / 0.89" and t["floor: r 1 s apart"] == ""
    real = {"source": "real a", "lens": "left", **{k: 1.0 for k in tl.MATCH_SCALES}}
    cand = {"amplitude": 0.1, "gloss_factor": 0.6, **{k: 2.0 for k in tl.MATCH_SCALES},
            "mean_abs_rate": 0.3, "ac_0.2s": 0.9, "e_jitter_px": 1.1, "score": 5.0}
    first, second = tl.light_table({"rows": [real], "light": [cand],
                                    "real_labels": [{"mean_abs_rate": 0.72, "ac_0.2s": 0.8, "e_jitter_px": 3.7}]})
    assert first["PD label rate rad/s"] == 0.72 and first["near r"] == 1.0 and first["score"] == ""
    assert second["room light sd"] == 0.1 and second["detector e jitter px"] == 1.1 and second["score"] == 5.0


def test_the_real_tape_follows_the_floor(real_root):
    from lib.data.real import read_real_folder
    from lib.study.protocol import real_paths
    log = read_real_folder(real_paths(real_root)["train"][0], "left")
    row = tl.log_row("real", "left", log)
    assert row["frames"] > 500 and row["near r"] > 0.5 and row["near slope"] > 0.5
    assert row["floor slow share"] > 0.5


def test_without_the_real_data_the_command_says_so_in_one_line(monkeypatch, capsys):
    monkeypatch.delenv("RACECAR_REAL_DATA", raising=False)
    assert tl._cli([]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tape_light" in err[0] and "RACECAR_REAL_DATA" in err[0]


def test_negative_seeds_get_one_line(capsys):
    assert tl._cli(["--seeds", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seeds" in err[0]
