"""lib.study.tape_input: the model's inputs (the tape emphasised, the tape mask alone), the same
transform on the training and the scored frames, a row's pooled test score, the export and the
command line's one-line errors."""
from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError, DataError
from lib.study import tape_input as ti
from tests.helpers import make_log


def tape_crop() -> np.ndarray:
    """A 224x224 grey floor with a pale red tape down the middle and a black border line."""
    img = np.full((224, 224, 3), 120, np.uint8)
    img[:, 100:112] = (90, 85, 170)          # BGR: a pale tape (S about 128)
    img[:, 30:36] = (30, 30, 30)
    return img


def test_emphasis_saturates_the_tape_and_leaves_the_rest():
    img = tape_crop()
    out = ti.emphasise(img)
    hsv_in, hsv_out = (cv2.cvtColor(x, cv2.COLOR_BGR2HSV) for x in (img, out))
    assert hsv_in[:, 100:112, 1].max() < 140 and (hsv_out[:, 100:112, 1] == 255).all()
    assert np.array_equal(hsv_out[:, 100:112, 2], hsv_in[:, 100:112, 2])    # value kept
    keep = np.ones((224, 224), bool)
    keep[:, 100:112] = False
    assert np.array_equal(out[keep], img[keep])
    grey = np.full((224, 224, 3), 120, np.uint8)
    assert np.array_equal(ti.emphasise(grey), grey)                         # no tape: unchanged


def test_the_mask_input_is_the_tape_alone():
    out = ti.mask_only(tape_crop())
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    assert set(np.unique(out)) == {0, 255}
    assert (out[:, 100:112] == 255).all() and out.sum() == 255 * 3 * 224 * 12


def test_the_near_mask_clears_the_rows_above_its_cut():
    img = tape_crop()
    img[:50, 100:112] = 120                                             # the tape starts at row 50
    out = ti.near_mask(img, 121)
    assert not out[:121].any() and np.array_equal(out[121:], ti.mask_only(img)[121:])
    assert np.array_equal(ti.near_mask(img, 0), ti.mask_only(img))
    assert list(ti.top_rows([img, np.full((224, 224, 3), 120, np.uint8)])[:1]) == [50.0]
    assert np.isnan(ti.top_rows([np.full((224, 224, 3), 120, np.uint8)])[0])
    with pytest.raises(ConfigError, match="row 300"):
        ti.near_mask(img, 300)
    with pytest.raises(ConfigError, match="needs its row"):
        ti.input_fn("tape mask, near rows")
    assert ti.input_fn("tape mask, near rows", 121)(img).sum() == ti.near_mask(img, 121).sum()


def test_inputs_transform_full_frames_and_keep_the_labels():
    log = make_log(3, h=360, w=640)
    log.images[:, 180:, 280:330] = (90, 85, 170)
    same, mask = ti.transformed([log], "frames")[0], ti.transformed([log], "tape mask only")[0]
    from lib.data.dataset import to_real_format
    assert np.array_equal(same.images, np.stack([to_real_format(i) for i in log.images]))
    assert mask.images.shape == (3, 224, 224, 3) and mask.images.any()
    assert np.array_equal(mask.images[0], ti.mask_only(same.images[0]))
    assert np.array_equal(mask.steering, log.steering) and np.array_equal(mask.stamps_ns, log.stamps_ns)
    with pytest.raises(ConfigError, match="'edges'"):
        ti.transformed([log], "edges")


@pytest.mark.parametrize("name, tag, cut", [("tape mask only", "tapemask", None),
                                            ("tape mask, near rows", "tapemasknear", 150)])
def test_a_row_trains_and_scores_through_the_same_input(monkeypatch, tmp_path, name, tag, cut):
    from lib.study import calibration_ablation, recording
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    log = make_log(4)
    log.images[:] = tape_crop()
    seen = {}

    class Res:
        best_val_loss = 0.5

    def train_recipe(sets, ckpt, profile, progress=True, seed=None, transform=None):
        seen.update(ckpt=ckpt, seed=seed, out=transform([log]))
        return Res()

    def evaluate_cached(ckpt, logs, key, lens):
        seen.setdefault("keys", []).append(key)
        seen.setdefault("scored", []).append(logs[0].images)
        n = 4 if "left" in key else 2
        return {"mse": 1.0 if "test left" in key else 4.0, "pred": np.arange(n, dtype=np.float32),
                "true": np.arange(n, dtype=np.float32) - 0.5}

    from lib.data import sources
    from lib.study import protocol
    monkeypatch.setattr(recording, "ensure_datasets", lambda p: {"pd_test": ["sim"]})
    monkeypatch.setattr(calibration_ablation, "train_recipe", train_recipe)
    monkeypatch.setattr(protocol, "evaluate_cached", evaluate_cached)
    monkeypatch.setattr(sources, "load_logs", lambda paths, lens, max_frames=0: [log])
    monkeypatch.setattr(ti, "reach_row", lambda root: 150)
    row = ti.run_row(name, 1, config.get_profile("smoke"), root=tmp_path, progress=False)
    assert seen["ckpt"].name == f"cnn_lstm_sim-{tag}-seed1.pt" and seen["seed"] == 1
    want = ti.input_fn(name, cut)(tape_crop())
    assert np.array_equal(seen["out"][0].images[0], want) and row["cut_row"] == cut
    assert all(np.array_equal(x[0], want) for x in seen["scored"])
    assert all(k.startswith(f"tape-input {name} ") and (cut is None or k.endswith(f"row {cut}"))
               for k in seen["keys"])
    assert row["test_left_mse_rad2"] == 1.0 and row["test_right_mse_rad2"] == 4.0
    assert row["test_mse_rad2"] == pytest.approx((1.0 * 4 + 4.0 * 2) / 6)        # pooled by frames
    assert row["real_train_mean_mse_rad2"] == 4.0 and len(row["real_train_mse_rad2"]) == 4
    assert row["scores"]["october"]["bias_rad"] == pytest.approx(0.5)
    assert row["scores"]["october"]["corr"] == pytest.approx(1.0)
    table = ti.rows_table([row])[0]
    assert table["input"] == name and table["bias left / right, rad"] == "+0.500 / +0.500"


def test_an_export_merges_rows_and_drops_another_data_versions(monkeypatch, tmp_path):
    from lib.study import recording
    path = tmp_path / "study.json"
    monkeypatch.setattr(ti, "EXPORT_PATH", path)
    monkeypatch.setattr(ti, "_root", lambda: tmp_path)
    monkeypatch.setattr(recording, "data_version", lambda p: "v1")
    row = lambda name, seed, mse: {"input": name, "seed": seed, "test_mse_rad2": mse, "scores": {}}
    monkeypatch.setattr(ti, "run_row", lambda name, seed, p, r, sets: row(name, seed, 2.0))
    path.write_text(json.dumps({"data_version": "v1", "rows": [row("tape mask only", 0, 9.0),
                                                               row("frames", 1, 7.0)]}))
    assert ti.main(["--inputs", "tape mask only", "frames", "--seeds", "0", "--export"]) == 0
    doc = json.loads(path.read_text())
    assert doc["command"] == "python -m lib.study.tape_input --inputs 'tape mask only' frames --seeds 0 --export"
    assert [(r["input"], r["seed"], r["test_mse_rad2"]) for r in doc["rows"]] == [
        ("frames", 0, 2.0), ("frames", 1, 7.0), ("tape mask only", 0, 2.0)]
    monkeypatch.setattr(ti, "closed_loop", lambda p, r: {"rows": [], "summary": [{"controller": "frames"}]})
    assert ti.main(["--inputs", "--closed-loop", "--export"]) == 0            # the closed loop alone
    assert ti.main(["--inputs", "frames", "--seeds", "1", "--export"]) == 0   # kept by a later export
    doc = json.loads(path.read_text())
    assert doc["closed_loop"]["summary"] == [{"controller": "frames"}] and len(doc["rows"]) == 3
    monkeypatch.setattr(recording, "data_version", lambda p: "v2")
    assert ti.main(["--inputs", "frames", "--seeds", "3", "--export"]) == 0
    assert [(r["input"], r["seed"]) for r in json.loads(path.read_text())["rows"]] == [("frames", 3)]


def test_the_training_sets_are_named_and_their_checkpoints_apart(monkeypatch, tmp_path):
    from lib.study import track_variety
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    profile = config.get_profile("smoke")
    assert ti.checkpoint(profile, "frames", 1).name == "cnn_lstm_sim-seed1.pt"
    assert ti.checkpoint(profile, "tape mask only", 1, "layouts-64random").name == "cnn_lstm_sim-tapemask-layouts-64random-seed1.pt"
    assert ti.checkpoint(profile, "frames", 1, "layouts-64random").name == "cnn_lstm_sim-layouts-64random-seed1.pt"
    seen = {}
    monkeypatch.setattr(track_variety, "real_track_sets",
                        lambda p, offset_rad: seen.update(trim=offset_rad) or ("real_feb_trim", {"pd_train": []}))
    sets, tag = ti.training_sets("reconstructed track, trimmed", profile)
    assert tag == "track-real_feb_trim" and seen["trim"] == ti.measured_trim()
    assert -0.1 < ti.measured_trim() < 0                       # the real car drives straight a little left of zero
    with pytest.raises(ConfigError, match="'oval'"):
        ti.training_sets("oval", profile)


def test_the_closed_loop_policy_sees_the_frames_through_its_input(tmp_path):
    from lib.control.policy import ModelPolicy
    from lib.data.dataset import to_real_format
    from lib.study import grids
    from tests.test_protocol import save_model
    ckpt = save_model(tmp_path / "m.pt")
    frame = np.full((360, 640, 3), 120, np.uint8)
    frame[180:, 300:330] = (90, 85, 170)
    masked, plain = ti.input_policy(ckpt, "tape mask only"), ModelPolicy.from_checkpoint(ckpt)
    want = plain.preprocess(ti.mask_only(to_real_format(frame)))
    assert np.array_equal(masked.preprocess(frame).numpy(), want.numpy())
    assert not np.array_equal(want.numpy(), plain.preprocess(frame).numpy())
    assert np.isfinite(masked(frame)) and "tape mask only" in masked.name
    assert np.array_equal(ti.input_policy(ckpt, "frames").preprocess(frame).numpy(), plain.preprocess(frame).numpy())
    assert grids.build_controller(masked, None, 0, 0.6) is masked            # a built controller as it is
    assert ti.input_cost_ms("frames") == 0.0 and ti.input_cost_ms("tape mask only", n=4) > 0


def test_closed_loop_rows_drive_each_condition_with_the_inputs_latency(monkeypatch, tmp_path):
    from lib.study import executor, grids, timing
    seen = []
    monkeypatch.setattr(timing, "drive_latency_ms", lambda ckpt: 1.5)
    monkeypatch.setattr(ti, "input_cost_ms", lambda name, row: 0.42)
    monkeypatch.setattr(ti, "input_policy", lambda ckpt, name, row: ("policy", name, row))
    monkeypatch.setattr(grids, "run_condition", lambda spec, cond, laps, latency_ms, seed:
                        seen.append((spec, cond, laps, latency_ms)) or {"speed": cond.speed, "laps_completed": 1})
    monkeypatch.setattr(executor, "map_jobs", lambda fn, jobs, workers, desc="": [fn(j) for j in jobs])
    profile = config.get_profile("smoke")
    conds = grids.conditions(profile, starts=(0.0,), lightings=("constant",))
    rows = ti.closed_loop_rows(tmp_path / "m.pt", "tape mask, near rows", 121, conds, "near", profile)
    assert len(rows) == len(conds) and all(r["controller"] == "near" and r["latency_ms"] == 1.9 for r in rows)
    assert all(s[0] == ("policy", "tape mask, near rows", 121) and s[2] == profile.laps and s[3] == 1.9 for s in seen)


def test_load_export_names_the_file(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"rows": [{"input": "frames", "seed": 0}]}')
    with pytest.raises(DataError, match="x.json"):
        ti.load_export(bad)


def test_the_inputs_figure_shows_every_input_and_the_frame_row_is_model_2():
    import matplotlib
    matplotlib.use("Agg")
    study = {"rows": [{"input": "frames", "sets": "calibrated", "seed": 1, "cut_row": None, "test_mse_rad2": 0.02},
                      {"input": "frames", "sets": "64 random layouts", "seed": 0, "cut_row": None},
                      {"input": "frames", "sets": "calibrated", "seed": 0, "cut_row": None, "test_mse_rad2": 0.03},
                      {"input": "tape mask, near rows", "sets": "calibrated", "seed": 0, "cut_row": 121}]}
    assert ti.frames_row(study, 0)["test_mse_rad2"] == 0.03 and ti.frames_row(study, 5) is None
    img = tape_crop()
    fig = ti.inputs_figure([("a", img), ("b", img)], study)
    axes = fig.axes
    assert len(axes) == 2 * len(ti.INPUTS) and [a.get_title() for a in axes[:4]] == list(ti.INPUTS)
    assert axes[0].get_ylabel() == "a" and "crop row 121" in fig._suptitle.get_text()
    shown = axes[3].get_images()[0].get_array()                         # the near mask: nothing above row 121
    assert not np.asarray(shown)[:121].any() and np.asarray(shown)[121:, 100:112].all()
    assert np.array_equal(np.asarray(axes[0].get_images()[0].get_array()), img[..., ::-1])   # the frame, as RGB


def test_the_tape_is_found_on_real_frames_of_both_lenses(real_root):
    from lib.data.sources import load_logs
    from lib.study.protocol import real_paths
    for lens in ("left", "right"):
        crops = ti.transformed(load_logs([real_paths(real_root)["test"]], lens, max_frames=40), "frames")[0].images
        share = np.array([ti.tape_pixels(c).mean() for c in crops])
        assert np.median(share) > 0.005, lens                     # the tape covers 1-3 % of a crop
        emph = ti.transformed(load_logs([real_paths(real_root)["test"]], lens, max_frames=40), "tape emphasised")[0]
        sat = lambda img, m: cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[..., 1][m]
        m = ti.tape_pixels(crops[0])
        assert sat(emph.images[0], m).min() == 255 and sat(crops[0], m).mean() < 200


def test_the_cut_row_is_where_the_real_training_tape_reaches(real_root):
    from lib.data.sources import load_logs
    from lib.study.protocol import real_paths
    row = ti.reach_row(real_root, stride=8)
    assert 0 < row < 224
    tops = {lens: np.concatenate([ti.top_rows(g.images[::8]) for g in load_logs(real_paths(real_root)["train"], lens)])
            for lens in ("left", "right")}
    assert row == round(max(np.nanmedian(v) for v in tops.values()))


@pytest.mark.parametrize("args, pattern", [(["--seeds", "-1"], "--seeds"), (["--inputs", "edges"], "edges"),
                                           (["--sets", "oval"], "oval")])
def test_bad_arguments_get_one_line(args, pattern):
    r = subprocess.run([sys.executable, "-m", "lib.study.tape_input", *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and pattern in r.stderr
    assert "Traceback" not in r.stderr
