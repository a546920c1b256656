"""lib.study.scene_randomisation: the tape mask, the random scenes (seeded, within their
ranges, nothing red), the randomised crop (the tape's pixels kept, the rest changed), the
probe's training transform, the ranges from the real training folders, the figures and the
command line's one-line errors."""
from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError, DataError
from lib.study import scene_randomisation as sr
from lib.study.calibration_features import loose_red
from tests.helpers import make_log


def tape_crop() -> np.ndarray:
    """A 224x224 grey floor with a red tape down the middle and a black border line."""
    img = np.full((224, 224, 3), 120, np.uint8)
    img[:, 100:112] = (50, 45, 170)          # BGR: the tape
    img[:, 30:36] = (30, 30, 30)             # a black line
    return img


def test_the_mask_holds_the_tape_grown_by_its_edge_and_nothing_else():
    img = tape_crop()
    m0, m1 = sr.tape_mask(img, grow_px=0), sr.tape_mask(img)
    assert m0[:, 100:112].all() and m0.sum() == 224 * 12
    assert m1[:, 99:113].all() and m1.sum() == 224 * 14          # one pixel each side
    with pytest.raises(DataError, match="224, 224, 3"):
        sr.tape_mask(np.zeros((360, 640, 3), np.uint8))


def test_random_scenes_are_seeded_within_their_mean_and_never_red():
    rng = lambda s: config.make_rng(s, "test")
    a, b, c = sr.random_scene(rng(0)), sr.random_scene(rng(0)), sr.random_scene(rng(1))
    assert a.shape == (224, 224, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    plain = sr.SceneRanges(mean_v=(100.0, 100.0), std_v=(0.0, 0.0), shapes=0, bands=0, blobs=0)
    flat = sr.random_scene(rng(2), plain)
    assert abs(float(flat.max(axis=2).mean()) - 100) < 1.5            # V = the drawn mean
    vivid = sr.SceneRanges(sat_max=255.0, hue_gap=2)                 # the most saturated tints
    for s in range(60):                                              # no pixel in the tape's window
        for ranges in (sr.SceneRanges(), vivid):
            img = sr.random_scene(rng(s), ranges)
            assert loose_red(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), img).sum() == 0


def test_a_randomised_crop_keeps_the_tape_and_changes_the_rest():
    img = tape_crop()
    out = sr.randomise_crop(img, config.make_rng(0, "t"), sr.SceneRanges(blend=(0.0, 0.0)))
    keep = sr.tape_mask(img).astype(bool)
    assert np.array_equal(out[keep], img[keep])
    assert np.mean(np.any(out[~keep] != img[~keep], axis=1)) > 0.9
    same = sr.randomise_crop(img, config.make_rng(0, "t"), sr.SceneRanges(blend=(1.0, 1.0)))
    assert np.array_equal(same, img)                                  # weight 1: the crop as it was
    assert np.array_equal(img, tape_crop())                           # the input is untouched


def test_randomised_logs_crop_full_frames_seed_per_log_and_keep_the_labels():
    logs = [make_log(3, h=360, w=640, run=f"r{k}") for k in range(2)]
    for log in logs:
        log.images[:, 180:, 280:300] = (50, 45, 170)
    a, b = sr.randomised_logs(logs, 0), sr.randomised_logs(logs, 0)
    c = sr.randomised_logs(logs, 1)
    assert a[0].images.shape == (3, 224, 224, 3)
    assert all(np.array_equal(x.images, y.images) for x, y in zip(a, b))
    assert not np.array_equal(a[0].images, c[0].images)
    assert not np.array_equal(a[0].images, a[1].images)               # each log its own draws
    assert np.array_equal(a[0].steering, logs[0].steering)
    assert np.array_equal(a[0].stamps_ns, logs[0].stamps_ns)
    with pytest.raises(ConfigError, match="blend"):
        sr.randomised_logs(logs, 0, sr.SceneRanges(blend=(0.5, 2.0)))


@pytest.mark.parametrize("field, value, pattern", [("mean_v", (200.0, 100.0), "mean_v"),
                                                   ("std_v", (float("nan"), 1.0), "std_v"),
                                                   ("sat_max", -1.0, "sat_max"),
                                                   ("shapes", -1, "shapes"),
                                                   ("blend", 0.5, "pair"),
                                                   ("cells", (1, 2, 3), "pair"),
                                                   ("hue_gap", 70, "hue_gap"),
                                                   ("hue_gap", 1, "hue_gap")])
def test_bad_ranges_name_the_field(field, value, pattern):
    with pytest.raises(ConfigError, match=pattern):
        sr.SceneRanges(**{field: value}).check()


def test_the_probe_trains_on_randomised_logs(monkeypatch, tmp_path):
    from lib.study import calibration_ablation, recording, stereo_study, tape_salience
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    seen = {}

    def train_and_score(sets, ckpt, root, profile, progress=True, seed=None, transform=None):
        seen.update(ckpt=ckpt, seed=seed, out=transform([log]))
        return {"test_mse_rad2": 1.0, "october_mse_rad2": 2.0}

    log = make_log(4)
    log.images[:] = tape_crop()
    monkeypatch.setattr(recording, "ensure_datasets", lambda p: {"pd_train": ["x"]})
    monkeypatch.setattr(calibration_ablation, "train_and_score", train_and_score)
    monkeypatch.setattr(stereo_study, "lens_scores", lambda c, r, p: {"test_left_mse_rad2": 3.0})
    monkeypatch.setattr(tape_salience, "train_scores", lambda c, r: {"real_train_mean_mse_rad2": 4.0})
    monkeypatch.setattr(sr, "sim_test", lambda c, p: {"sim_pd_test_mse_rad2": 5.0})
    row = sr.run_row(1, sr.SceneRanges(), config.get_profile("smoke"), root=tmp_path, progress=False)
    assert row["probe"] == sr.NAME and row["seed"] == 1 and seen["seed"] == 1
    assert row["test_left_mse_rad2"] == 3.0 and row["real_train_mean_mse_rad2"] == 4.0
    assert seen["ckpt"].name == "cnn_lstm_sim-scenerand-seed1.pt"
    assert np.array_equal(seen["out"][0].images, sr.randomised_logs([log], 1)[0].images)
    assert sr.rows_table([row]) == [{"probe": sr.NAME, "seed": 1, "test_mse_rad2": 1.0,
                                     "test_left_mse_rad2": 3.0, "test_right_mse_rad2": "",
                                     "october_mse_rad2": 2.0, "real_train_mean_mse_rad2": 4.0,
                                     "sim_pd_test_mse_rad2": 5.0}]


def test_an_export_merges_rows_and_keeps_the_ones_not_run(monkeypatch, tmp_path):
    import json
    path = tmp_path / "study.json"
    monkeypatch.setattr(sr, "EXPORT_PATH", path)
    monkeypatch.setattr(sr, "_root", lambda: tmp_path)
    monkeypatch.setattr(sr, "real_ranges", lambda root: (sr.SceneRanges(), []))
    monkeypatch.setattr(sr, "coverage", lambda rows, ranges, profile: {"real": {}})
    row = lambda probe, seed, mse, n=0: {"probe": probe, "seed": seed, "test_mse_rad2": mse, "n_layouts": n}
    monkeypatch.setattr(sr, "run_row", lambda seed, ranges, p, r, n_layouts=0: row(sr.probe_name(n_layouts), seed, 2.0, n_layouts))
    monkeypatch.setattr(sr, "layouts_row", lambda seed, n, p, r: row(f"{n} random layouts", seed, 3.0, n))
    path.write_text(json.dumps({"command": "first", "ranges": {}, "coverage": {},
                                "rows": [row("calibrated", 0, 1.0), row(sr.NAME, 0, 9.0)]}))
    assert sr.main(["--layouts", "8", "--seeds", "0", "--export"]) == 0
    doc = json.loads(path.read_text())
    assert [(r["probe"], r["test_mse_rad2"]) for r in doc["rows"]] == [
        ("calibrated", 1.0), (sr.NAME, 9.0), ("8 random layouts", 3.0), (sr.probe_name(8), 2.0)]
    assert doc["command"] == "first; python -m lib.study.scene_randomisation --layouts 8 --seeds 0 --export"
    assert sr.main(["--layouts", "8", "--seeds", "0", "--export"]) == 0      # the same command again
    assert json.loads(path.read_text())["command"] == doc["command"]
    from lib.study import tape_salience
    monkeypatch.setattr(tape_salience, "calibrated_row", lambda seed, p, r: row("calibrated", seed, 4.0))
    monkeypatch.setattr(sr, "sim_test", lambda c, p: {"sim_pd_test_mse_rad2": 5.0})
    assert sr.main(["--seeds", "0", "--export"]) == 0                          # the paper track's rows
    rows = json.loads(path.read_text())["rows"]
    assert [(r["probe"], r["test_mse_rad2"]) for r in rows] == [
        ("calibrated", 4.0), (sr.NAME, 2.0), ("8 random layouts", 3.0), (sr.probe_name(8), 2.0)]
    assert rows[0]["sim_pd_test_mse_rad2"] == 5.0
    doc = json.loads(path.read_text())
    doc["data_version"] = "another"
    path.write_text(json.dumps(doc))
    assert sr.main(["--seeds", "0", "--export"]) == 0                          # another data version
    assert [r["probe"] for r in json.loads(path.read_text())["rows"]] == ["calibrated", sr.NAME]


def test_the_layouts_row_trains_on_the_track_variety_probes_sets(monkeypatch, tmp_path):
    from lib.study import calibration_ablation, stereo_study, tape_salience, track_variety
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    seen = {}
    monkeypatch.setattr(track_variety, "layouts", lambda n: [f"track{k}" for k in range(n)])
    monkeypatch.setattr(track_variety, "variety_sets",
                        lambda p, tracks, root: seen.update(tracks=tracks, root=root) or {"pd_train": []})
    monkeypatch.setattr(calibration_ablation, "train_and_score",
                        lambda sets, ckpt, *a, **k: seen.update(ckpt=ckpt) or {"test_mse_rad2": 1.0})
    monkeypatch.setattr(stereo_study, "lens_scores", lambda c, r, p: {})
    monkeypatch.setattr(tape_salience, "train_scores", lambda c, r: {})
    monkeypatch.setattr(sr, "sim_test", lambda c, p: {})
    profile = config.get_profile("smoke")
    row = sr.run_row(0, sr.SceneRanges(), profile, root=tmp_path, progress=False, n_layouts=3)
    assert row["probe"] == sr.probe_name(3) == "scene randomised, 3 random layouts" and row["n_layouts"] == 3
    assert seen["tracks"] == ["track0", "track1", "track2"]
    assert seen["root"] == tmp_path / "data" / "smoke" / "track_probe" / "layouts-3random"
    assert seen["ckpt"].name == "cnn_lstm_sim-scenerand-layouts-3random.pt"


def test_coverage_spans_the_three_kinds_of_frames(monkeypatch):
    from lib.data import sources
    from lib.study import recording
    log = make_log(6, h=360, w=640)
    log.images[:, 180:, 280:300] = (50, 45, 170)
    monkeypatch.setattr(recording, "ensure_datasets", lambda p=None: {n: ["x"] for n in ("pd_train", "human_ccw", "human_cw")})
    monkeypatch.setattr(sources, "load_logs", lambda paths, lens: [log])
    real = [{"lens": "left", "mean_v": 100.0 + k, "std_v": 20.0, "mean_s": 10.0} for k in range(5)]
    cov = sr.coverage(real, sr.SceneRanges(), frames=4)
    assert list(cov) == ["real training folders", "sim as recorded", "sim randomised"]
    assert cov["real training folders"]["mean_v"]["n"] == 5 and cov["sim as recorded"]["mean_v"]["n"] == 8
    assert cov["real training folders"]["mean_v"]["p50"] == pytest.approx(102.0)
    assert sum(cov["sim randomised"]["std_v"]["hist"]) == 8
    assert cov["sim randomised"]["std_v"]["p50"] != cov["sim as recorded"]["std_v"]["p50"]
    fig = sr.coverage_figure(cov)
    assert all(len(ax.patches) == 3 for ax in fig.axes) and fig.axes[0].get_legend() is not None


def test_ranges_come_from_the_real_training_folders(real_root):
    ranges, rows = sr.real_ranges(real_root, stride=8)
    assert {r["lens"] for r in rows} == {"left", "right"} and len(rows) > 100
    v = np.array([r["mean_v"] for r in rows])
    assert ranges.mean_v == pytest.approx((np.percentile(v, 1), np.percentile(v, 99)))
    assert 0 < ranges.std_v[0] < ranges.std_v[1] and 0 < ranges.sat_max < 255


def test_figures_have_labelled_axes():
    hist = lambda: {k: {"hist": [1] * (len(b) - 1), "edges": b.tolist()} for k, b in sr.STAT_BINS.items()}
    fig = sr.coverage_figure({"real training folders": hist(), "sim as recorded": hist()})
    assert all("grey levels" in ax.get_xlabel() and ax.get_ylabel() for ax in fig.axes)
    fig = sr.examples_figure([tape_crop()], k=2)
    assert len(fig.axes) == 3 and fig.axes[0].get_title() == "as recorded"


def test_load_export_names_the_file(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"command": "c", "rows": [{"probe": "a", "test_mse_rad2": 1}]}')
    with pytest.raises(DataError, match="x.json"):
        sr.load_export(bad)


@pytest.mark.parametrize("args, pattern", [(["--seeds", "-1"], "--seeds"), (["--layouts", "65"], "--layouts")])
def test_bad_arguments_get_one_line(args, pattern):
    r = subprocess.run([sys.executable, "-m", "lib.study.scene_randomisation", *args],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and pattern in r.stderr
    assert "Traceback" not in r.stderr
