"""The tape's far fade: the connected tape (a hysteresis threshold), the sheen fitted on it (it
must recover a rendered sheen, Schlick's scale included), the probe's camera patch, and the real
frames' measurement where the real data are set."""
from __future__ import annotations

import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError
from lib.sim.camera import CALIBRATION, StereoCamera
from lib.study import calibration_features as cf
from lib.study import tape_fade as tf
from lib.study import tape_sheen as ts

FLOOR, RED, FAINT = (110, 110, 110), (60, 60, 160), (100, 100, 113)


def stripe_crop() -> np.ndarray:
    """A grey floor, a red stripe in rows 100-224 that goes on faintly red in rows 60-100
    (outside the loose window: R - max(G, B) = 13, S = 29), and a faint blob of its own."""
    img = np.full((cf.S, cf.S, 3), FLOOR, np.uint8)
    img[100:, 100:112] = RED
    img[60:100, 100:112] = FAINT
    img[10:30, 10:30] = FAINT
    return img


def test_connected_tape_grows_through_faint_red_only_from_the_tape():
    img = stripe_crop()
    loose, _ = cf.tape_component(img)
    grown, _ = cf.connected_tape(img)
    rows = lambda m: np.flatnonzero(m.any(axis=1))
    assert rows(loose)[0] == 100 and rows(grown)[0] == 60     # the faint part joins the tape
    assert not grown[10:30, 10:30].any()                      # a faint blob on its own does not
    assert grown[100:].sum() == loose[100:].sum()
    assert cf.connected_tape(np.full((cf.S, cf.S, 3), FAINT, np.uint8))[0] is None   # no tape: none


def test_band_profile_by_extent():
    crops = [stripe_crop()] * 2
    loose, grown = ts.band_profile(crops), ts.band_profile(crops, extent="connected")
    by = lambda prof: {b["band"]: b for b in prof}
    assert by(loose)["64-80"]["px"] == 0 and by(grown)["64-80"]["px"] == 2 * 16 * 12
    assert by(grown)["64-80"]["S"] < 30 < by(loose)["160-176"]["S"]
    with pytest.raises(ConfigError, match="extent must be one of"):
        list(cf.band_pixels(crops, ts.BANDS, extent="strict"))


def test_fit_on_the_connected_tape_recovers_a_rendered_sheen():
    # "real" frames rendered with a stronger sheen than Schlick's (k 1.5) and a darker grey:
    # the free analytic fit finds k, the fit through the renderer S, V and g
    truth = {"sat": 95.0, "val": 100.0, "g": 150.0, "k": 1.5}
    cam = StereoCamera("paper", seed=0, calibration=ts.with_sheen(CALIBRATION, "left", truth["sat"], truth["val"],
                                                                   truth["k"], truth["g"]))
    real = ts.render_check("left", n=80, seed=3, camera=cam, extent="connected")
    free = ts.fit_profile(real, 180.0, 350.0, k=None)
    assert free["k"] == pytest.approx(truth["k"], abs=0.15)                # measured 1.57
    fit = ts.refine({**free, "profile": real, "extent": "connected"}, "left", iterations=4, n=80, seed=0)
    assert fit["g"] == pytest.approx(truth["g"], abs=8.0)                  # measured 147
    assert 255 * fit["sat"] == pytest.approx(truth["sat"], abs=4.0)       # 97.8
    assert fit["val"] == pytest.approx(truth["val"], abs=4.0)             # 102.7
    assert fit["rms_rendered"] < 2.0


def test_rendered_with_gives_every_world_the_candidate_and_restores():
    from lib.sim import world
    from lib.sim.spec import RunSpec
    cand = ts.with_sheen(CALIBRATION, "left", 90.0, 95.0, 1.5, 150.0)
    spec = RunSpec("paper", speed=0.6, laps=1, max_time_s=0.2, seed=0)
    saved = world.camera_for
    with tf.rendered_with(cand):
        with world.World(spec, ("left",)) as w:
            w.reset()
            assert w.camera.calibration is cand
    assert world.camera_for is saved
    with pytest.raises(RuntimeError, match="inside"):
        with tf.rendered_with(cand):
            raise RuntimeError("inside")
    assert world.camera_for is saved
    with world.World(spec, ("left",)) as w:
        w.reset()
        assert w.camera.calibration is not cand


def test_candidate_tag_names_the_values():
    fits = {lens: {"k": 1.5, "g": 150.0, "base_val": 100.0, "base_sat": 95.0} for lens in tf.LENSES}
    other = {**fits, "right": {**fits["right"], "g": 151.0}}
    assert tf.candidate_tag(fits) == tf.candidate_tag({k: dict(v) for k, v in fits.items()})
    assert tf.candidate_tag(fits) != tf.candidate_tag(other) and tf.candidate_tag(fits).startswith("fade-")


@pytest.mark.skipif(config.real_data_root() is None, reason="RACECAR_REAL_DATA is not set (the real frames)")
def test_the_real_tape_measured_connected_is_paler_and_reaches_less_far():
    from lib.study.protocol import real_paths
    folders = real_paths(config.real_data_root())["train"]
    loose = ts.real_profile(folders, "left", stride=4)
    grown = ts.real_profile(folders, "left", stride=4, extent="connected")
    for a, b in zip(loose, grown):
        if a["px"] >= ts.MIN_PX:
            assert b["px"] > a["px"] and b["S"] < a["S"]     # more of the tape, and paler
    far = {b["band"]: b for b in grown}["80-96"]
    assert far["S"] < 40                                      # measured 31 (the loose window: 52)
    row = tf.reach_rows(config.real_data_root(), {}, lenses=("left",))[0]
    assert row["source"] == "real training folders" and 280 <= row["top_row"] <= 296   # measured 288


def test_methods_and_bad_method():
    assert tf.METHODS["loose window, k 1"] == {"extent": "loose", "free_k": False}
    with pytest.raises(ConfigError, match="method 'strict': needs one of 'loose window, k 1'"):
        tf.check_method("strict")
    with pytest.raises(ConfigError, match="method 'strict'"):
        tf.run(methods=("strict",), real_root="/nonexistent")


def test_fit_rows_one_per_method_and_lens():
    f = {"k": 1.5, "g": 150.0, "base_val": 100.0, "base_sat": 95.0, "rms_rendered": 1.0,
         "analytic_free_k": {"k": 1.4, "g": 140.0}}
    rows = tf.fit_rows({m: {lens: f for lens in tf.LENSES} for m in tf.METHODS})
    assert [(r["method"], r["lens"]) for r in rows] == [(m, lens) for m in tf.METHODS for lens in tf.LENSES]
    assert rows[0]["analytic k (free)"] == 1.4 and rows[0]["tape S"] == 95.0


def test_tracks_and_their_tags():
    fits = {lens: {"k": 1.5, "g": 150.0, "base_val": 100.0, "base_sat": 95.0} for lens in tf.LENSES}
    assert tf.sets_tag(fits, "paper track") == tf.candidate_tag(fits)
    with pytest.raises(ConfigError, match="track 'oval': needs one of 'paper track'"):
        tf.sets_tag(fits, "oval")
    with pytest.raises(ConfigError, match="track 'oval'"):
        tf.run(tracks=("oval",), real_root="/nonexistent")


def test_the_committed_study_and_its_figure_and_tables(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    from lib.errors import DataError
    study = tf.load_export()
    fig = tf.profile_figure(study, "left")
    axes = fig.axes
    assert len(axes) == 4 and all(ax.get_xlabel() or ax.get_ylabel() for ax in axes)
    assert len(axes[0].get_lines()) == 1 + len(tf.METHODS)      # the real folders and each method
    with pytest.raises(ConfigError, match="lens must be one of"):
        tf.profile_figure(study, "middle")
    assert len(tf.reach_table(study)) == len(study["reach"]) == len(tf.LENSES) * (1 + len(tf.METHODS) * len(tf.TRACKS))
    assert {r["method"] for r in tf.fit_table(study)} == set(tf.METHODS)
    assert len(tf.score_table(study)) == len(study["rows"]) + len(study["reference_rows"])
    bad = tmp_path / "tape_fade.json"
    bad.write_text('{"rows": [{"method": "m", "track": "t", "seed": 0}]}')
    with pytest.raises(DataError, match="not a tape-fade study"):
        tf.load_export(bad)
