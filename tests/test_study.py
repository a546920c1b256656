"""lib.study (grids, recording, timing, diagnosis): grids of conditions, cached closed-loop runs, aggregation, recorded data sets."""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from lib import config
from lib.data.sources import load_logs
from lib.models.checkpoint import save_checkpoint
from lib.data import DriveLog
from lib.study.diagnosis import first_failure
from lib.study.grids import SUMMARY_KEYS, Condition, aggregate, closed_loop_grid, conditions, load_grid
from lib.study.recording import RecordSpec, dataset_table, record_set, record_specs
from lib.models import build_model
from lib.control import policy
from lib.study import grids
from lib.study import recording
from lib.sim import camera as simcam
from lib.study import timing

SMOKE = config.PROFILES["smoke"]
TINY = dataclasses.replace(SMOKE, pd_train_frames=10, pd_test_frames=10, human_frames=10)
FAST = Condition(1.2, "ccw", 0.0, "constant")


def boom(*args, **kwargs):
    raise AssertionError("ran again instead of reading the cache")


# --------------------------------------------------------------------------------------------
# Grids
# --------------------------------------------------------------------------------------------
def test_conditions_from_profiles():
    conds = conditions(SMOKE)
    assert conds == [Condition(0.6, "ccw", 0.0, "constant"), Condition(0.6, "cw", 0.0, "constant"),
                     Condition(1.2, "ccw", 0.0, "constant"), Condition(1.2, "cw", 0.0, "constant")]
    default = config.PROFILES["default"]
    conds = conditions(default)
    assert len(conds) == (len(config.SPEEDS) * 2 * len(default.starts) * len(default.lightings)) == 16
    assert len(set(conds)) == 16
    assert {c.speed for c in conds} == set(config.SPEEDS)
    assert {c.start for c in conds} == set(default.starts) == {0.0, 0.5}
    assert {c.lighting for c in conds} == {"constant", "varied"}
    assert {c.direction for c in conds} == {"ccw", "cw"}
    assert all(isinstance(c.speed, float) and isinstance(c.start, float) for c in conds)
    # explicit choices override the profile
    conds = conditions(default, speeds=(1.2,), directions=("cw",), starts=(0, 0.25),
                       lightings=("varied",))
    assert conds == [Condition(1.2, "cw", 0.0, "varied"), Condition(1.2, "cw", 0.25, "varied")]


def test_conditions_default_profile_from_environment(monkeypatch):
    monkeypatch.setenv("RACECAR_PROFILE", "smoke")
    assert conditions() == conditions(SMOKE)


def row(controller, speed, laps, asked, cte, max_cte, off, dsteer, **kw):
    return {"controller": controller, "speed": speed, "laps_completed": laps, "laps_asked": asked,
            "mean_abs_cte_m": cte, "max_abs_cte_m": max_cte, "off_track": off,
            "mean_abs_dsteer": dsteer, "direction": "ccw", "start": 0.0, "lighting": "constant",
            **kw}


def test_aggregate_by_hand():
    rows = [row("PD", 0.6, 10, 10, 0.02, 0.05, 0, 0.001),
            row("PD", 0.6, 4, 10, 0.04, 0.30, 1, 0.003),
            row("PD", 1.2, 10, 10, 0.06, 0.10, 0, 0.010),
            row("CNN", 0.6, 0, 10, 0.20, 0.45, 1, 0.020),
            row("CNN", 0.6, 10, 10, 0.10, 0.15, 0, 0.004)]
    out = aggregate(rows)
    assert [(r["controller"], r["speed"]) for r in out] == [("PD", 0.6), ("PD", 1.2), ("CNN", 0.6)]
    pd06 = out[0]
    assert pd06["runs"] == 2 and pd06["full_runs"] == 1 and pd06["laps_of"] == 10
    assert pd06["laps_mean"] == pytest.approx(7.0)
    assert pd06["mean_abs_cte_m"] == pytest.approx(0.03)
    assert pd06["max_abs_cte_m"] == pytest.approx(0.30)
    assert pd06["off_track"] == 1 and pd06["mean_abs_dsteer"] == pytest.approx(0.002)
    assert out[1] == {"controller": "PD", "speed": 1.2, "runs": 1, "full_runs": 1,
                      "full_ci95_lo": 0.207, "full_ci95_hi": 1.0, "laps_mean": 10.0, "laps_of": 10, "mean_abs_cte_m": 0.06,
                      "max_abs_cte_m": 0.10, "off_track": 0, "mean_abs_dsteer": 0.010}
    cnn = out[2]
    assert cnn["full_runs"] == 1 and cnn["laps_mean"] == pytest.approx(5.0)
    assert cnn["mean_abs_cte_m"] == pytest.approx(0.15) and cnn["max_abs_cte_m"] == pytest.approx(0.45)
    # another grouping
    by_c = aggregate(rows, by=("controller",))
    assert [(r["controller"], r["runs"], r["full_runs"]) for r in by_c] == [("PD", 3, 2), ("CNN", 2, 1)]
    assert by_c[0]["laps_mean"] == pytest.approx(8.0)
    assert aggregate([]) == []


def test_first_failure():
    ok = row("PD", 0.6, 2, 2, 0.0, 0.0, 0, 0.0)
    bad1 = row("PD", 1.2, 1, 2, 0.0, 0.0, 1, 0.0, direction="cw", start=0.5, lighting="varied")
    bad2 = row("PD", 0.6, 0, 2, 0.0, 0.0, 1, 0.0)
    assert first_failure([ok, ok]) is None and first_failure([]) is None
    assert first_failure([ok, bad1, bad2]) == Condition(1.2, "cw", 0.5, "varied")


def test_build_controller_specs():
    from lib.control.pd import PDController

    pd = grids.build_controller(("pd", {"kp": 0.3, "kd": 0.03}), None, 0, 0.6)
    assert isinstance(pd, PDController) and pd.kp == 0.3 and pd.kd == 0.03
    assert isinstance(grids.build_controller("pd", None, 0, 0.6), PDController)
    with pytest.raises(ValueError, match="unknown controller tuple kind"):
        grids.build_controller(("lqr", {}), None, 0, 0.6)


def test_spec_key_tracks_checkpoint_content(tmp_path):
    assert grids._spec_key("pd") == '"pd"'
    assert grids._spec_key(("pd", {"kp": 1, "kd": 2})) == grids._spec_key(
        ["pd", {"kd": 2, "kp": 1}])
    ckpt = tmp_path / "m.pt"
    assert grids._spec_key(f"model:{ckpt}") == "model:m.pt:missing"
    ckpt.write_bytes(b"one")
    k1 = grids._spec_key(f"model:{ckpt}")
    ckpt.write_bytes(b"two")
    assert grids._spec_key(f"model:{ckpt}") not in (k1, "model:m.pt:missing")


@pytest.mark.parametrize("k,n", [(7, 16), (1, 4), (3, 3), (0, 12), (50, 100)])
def test_wilson_interval_solves_the_score_equation(k, n):
    lo, hi = grids.wilson_interval(k, n)
    z, p = 1.959964, k / n
    assert 0.0 <= lo <= p <= hi <= 1.0
    for bound in (lo, hi):   # each bound p0 solves (p - p0)^2 = z^2 p0 (1 - p0) / n, or is 0 / 1
        if 0.0 < bound < 1.0:
            assert (p - bound) ** 2 == pytest.approx(z * z * bound * (1 - bound) / n, rel=1e-9)
    assert grids.wilson_interval(7, 16) == pytest.approx((0.2310, 0.6682), abs=1e-4)
    assert grids.wilson_interval(0, 0) == (0.0, 1.0)


def test_closed_loop_grid_runs_then_reads_its_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    kw = dict(conds=[FAST], profile=SMOKE, track="oval", laps=1, workers=1, progress=False)
    rows = closed_loop_grid("manual", "Human", **kw)
    assert len(rows) == 1
    r = rows[0]
    assert set(SUMMARY_KEYS) <= set(r)
    assert (r["speed"], r["direction"], r["start"], r["lighting"]) == (1.2, "ccw", 0.0, "constant")
    assert r["controller"] == "Human" and r["laps_asked"] == 1
    assert r["latency_ms"] == config.PD_LATENCY_MS
    assert r["laps_completed"] == 1 and r["ended"] == "laps" and r["off_track"] == 0
    assert r["frames"] > 0 and 0 < r["mean_abs_cte_m"] <= r["max_abs_cte_m"]
    cache = tmp_path / "runs" / "closed_loop" / "Human-smoke.json"
    assert cache.exists() and list(json.loads(cache.read_text())["entries"].values()) == rows
    assert not list(cache.parent.glob(".*.tmp"))

    # the same call again: read back, nothing is run
    monkeypatch.setattr(grids, "run_condition", boom)
    monkeypatch.setattr(grids, "_run_star", boom)
    assert closed_loop_grid("manual", "Human", **kw) == rows
    assert load_grid("Human", SMOKE) == rows
    assert load_grid("Nobody", SMOKE) is None

    # a latency within the same physics step gives the same run: read back (30 + 20 ms is 10 steps
    # exactly, and the delay rounds up: 49 ms is 10 steps too, 51 ms 11)
    assert closed_loop_grid("manual", "Human", **{**kw, "latency_ms": config.PD_LATENCY_MS - 1.0}) == rows
    with pytest.raises(AssertionError, match="ran again"):
        closed_loop_grid("manual", "Human", **{**kw, "latency_ms": config.PD_LATENCY_MS + 1.0})
    # anything that decides the result misses the cache
    for change in ({"laps": 2}, {"latency_ms": 50.0}, {"track": "paper"},
                   {"conds": [dataclasses.replace(FAST, start=0.5)]},
                   {"profile": dataclasses.replace(SMOKE, seed=1)}):
        with pytest.raises(AssertionError, match="ran again"):
            closed_loop_grid("manual", "Human", **{**kw, **change})
    with pytest.raises(AssertionError, match="ran again"):
        closed_loop_grid("pd", "Human", **kw)
    with pytest.raises(AssertionError, match="ran again"):
        closed_loop_grid("manual", "Human", **{**kw, "use_cache": False})
    # the cache file survived the misses (they raised before writing)
    assert list(json.loads(cache.read_text())["entries"].values()) == rows


def test_closed_loop_grid_runs_only_missing_conditions(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    kw = dict(profile=SMOKE, track="oval", laps=1, workers=1, progress=False)
    first = closed_loop_grid("manual", "Human", conds=[FAST], **kw)
    calls = []
    real = grids._run_star
    monkeypatch.setattr(grids, "_run_star", lambda job: calls.append(job[1]) or real(job))
    other = dataclasses.replace(FAST, start=0.5)
    both = closed_loop_grid("manual", "Human", conds=[FAST, other], **kw)
    assert calls == [other] and both[0] == first[0] and both[1]["start"] == 0.5
    assert len(load_grid("Human", SMOKE)) == 2


def test_gain_sweep_grid(monkeypatch):
    calls = []

    def fake(spec, label, conds, profile, track, laps, workers=2, progress=True):
        calls.append((spec, label, conds, track, laps))
        return [{"speed": c.speed, "laps_completed": laps} for c in conds]

    monkeypatch.setattr(grids, "closed_loop_grid", fake)
    rows = grids.gain_sweep(profile=SMOKE, track="oval", workers=1)
    gains = SMOKE.sweep_gains
    assert [c[0] for c in calls] == [("pd", {"kp": kp, "kd": kd}) for kp in gains for kd in gains]
    assert calls[0][1] == f"sweep_kp{gains[0]}_kd{gains[0]}"
    assert all(c[2] == [Condition(v, "ccw", 0.0, "constant") for v in config.SPEEDS] for c in calls)
    assert all(c[3] == "oval" and c[4] == SMOKE.sweep_laps for c in calls)
    assert len(rows) == len(gains) ** 2 * len(config.SPEEDS)
    assert rows[0] == {"kp": gains[0], "kd": gains[0], "speed": config.SPEEDS[0],
                       "laps_completed": SMOKE.sweep_laps}


# --------------------------------------------------------------------------------------------
# Recorded data sets
# --------------------------------------------------------------------------------------------
def test_record_specs():
    specs = record_specs(TINY)
    assert [s.name for s in specs] == ["pd_train", "pd_test", "human_ccw", "human_cw"]
    assert [s.controller for s in specs] == ["pd", "pd", "manual", "manual"]
    assert [s.frames for s in specs] == [10, 10, 10, 10]
    assert [s.direction for s in specs] == ["ccw", "ccw", "ccw", "cw"]
    assert len({s.seed for s in specs}) == 4  # separate runs


def test_record_set_writes_readable_bags(tmp_path):
    spec = RecordSpec("tiny", "manual", 15, "ccw", 0.0, 7)
    bags = record_set(spec, tmp_path / "tiny", track="oval")
    assert bags == [tmp_path / "tiny" / "tiny_00"] and bags[0].exists()
    (log,) = load_logs(bags)
    for cam in ("left", "right"):
        assert np.sum(log.camera == cam) == 15      # exactly the frames asked
    assert log.images.shape[1:] == (config.FRAME_H, config.FRAME_W, 3)
    assert np.all(np.isfinite(log.steering)) and np.all(np.abs(log.steering) <= config.STEER_LIMIT)
    (left,) = load_logs(bags, camera="left")
    assert set(left.camera) == {"left"} and len(left) == np.sum(log.camera == "left")
    table = dataset_table({"tiny": [log]})
    assert table[0]["frames_left"] == table[0]["frames_right"] == 15


def test_record_set_pd_gives_exact_frames(tmp_path):
    """With the PD's latency the first image of a run has no command yet: still exactly 12 pairs."""
    bags = record_set(RecordSpec("pd", "pd", 12, "ccw", 0.0, 3), tmp_path / "pd", track="oval")
    (log,) = load_logs(bags)
    assert np.sum(log.camera == "left") == np.sum(log.camera == "right") == 12


def test_ensure_datasets_records_once(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    calls = []
    real = recording.record_set

    def counting(spec, folder, track="paper", speed=config.SPEED_LOW, undo=None):
        calls.append(spec.name)
        return real(spec, folder, track, speed, undo)

    monkeypatch.setattr(recording, "record_set", counting)
    sets = recording.ensure_datasets(TINY, track="oval")
    assert list(sets) == ["pd_train", "pd_test", "human_ccw", "human_cw"] == calls
    root = tmp_path / "data" / "smoke"
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["tag"]["track"] == "oval"
    assert manifest["tag"]["specs"] == [dataclasses.asdict(s) for s in record_specs(TINY)]
    assert manifest["entries"] == {k: [str(p.relative_to(root)) for p in v] for k, v in sets.items()}
    assert not list(root.glob(".*.tmp"))
    for name, paths in sets.items():
        assert paths and all(p.exists() and p.parent == root / name for p in paths)
        (log,) = load_logs(paths[:1])
        assert np.sum(log.camera == "left") == 10 and np.sum(log.camera == "right") == 10

    # second call: read from the manifest, nothing recorded
    monkeypatch.setattr(recording, "record_set", boom)
    assert recording.ensure_datasets(TINY, track="oval") == sets

    # a changed spec, a changed track, a missing bag or force: recorded again
    monkeypatch.setattr(recording, "record_set", counting)
    calls.clear()
    bigger = dataclasses.replace(TINY, human_frames=12)
    sets2 = recording.ensure_datasets(bigger, track="oval")
    assert calls == ["pd_train", "pd_test", "human_ccw", "human_cw"]
    (log,) = load_logs(sets2["human_cw"][:1])
    assert np.sum(log.camera == "left") == 12
    assert json.loads((root / "manifest.json").read_text())["tag"]["specs"][3]["frames"] == 12
    calls.clear()
    recording.ensure_datasets(bigger, track="oval")
    assert calls == []
    shutil.rmtree(sets2["pd_test"][0])
    recording.ensure_datasets(bigger, track="oval")
    assert len(calls) == 4 and sets2["pd_test"][0].exists()
    calls.clear()
    recording.ensure_datasets(bigger, track="oval", force=True)
    assert len(calls) == 4


def fake_log(labels, camera, stamps_s, run="r") -> DriveLog:
    n = len(labels)
    return DriveLog(images=np.zeros((n, 4, 4, 3), np.uint8), steering=np.float32(labels),
                    stamps_ns=np.int64(np.round(np.asarray(stamps_s) * 1e9)),
                    camera=np.asarray(camera), source=Path(f"/fake/{run}"), run=run)


def test_dataset_table_by_hand():
    a = fake_log([0.1, 0.2, 0.3, 0.1, 0.2, 0.3], ["left"] * 3 + ["right"] * 3,
                 [0.0, 0.04, 0.08, 0.0, 0.04, 0.08])
    b = fake_log([-0.2, 0.0], ["left", "left"], [10.0, 12.0])
    rows = dataset_table({"set A": [a, b], "set B": [b]})
    assert [r["set"] for r in rows] == ["set A", "set B"]
    assert list(rows[0]) == ["set", "runs", "frames_left", "frames_right", "duration_s",
                             "label_mean_rad", "label_std_rad", "label_min_rad", "label_max_rad"]
    ra, rb = rows
    assert (ra["runs"], ra["frames_left"], ra["frames_right"]) == (2, 5, 3)
    assert ra["duration_s"] == pytest.approx(0.1 + 2.0)  # 0.08 s rounded to 0.1, plus 2 s
    labels = np.float32([0.1, 0.2, 0.3, 0.1, 0.2, 0.3, -0.2, 0.0])
    assert ra["label_mean_rad"] == pytest.approx(float(labels.mean()), rel=1e-6)
    assert ra["label_std_rad"] == pytest.approx(float(labels.std()), rel=1e-6)
    assert ra["label_min_rad"] == pytest.approx(-0.2) and ra["label_max_rad"] == pytest.approx(0.3)
    assert (rb["runs"], rb["frames_left"], rb["frames_right"], rb["duration_s"]) == (1, 2, 0, 2.0)
    assert rb["label_mean_rad"] == pytest.approx(-0.1)


def test_camera_views_shapes():
    views = simcam.camera_views("oval", s_frac=0.3)
    assert set(views) == {"left", "right"}
    assert all(v.shape == (config.FRAME_H, config.FRAME_W, 3) and v.dtype == np.uint8
               for v in views.values())
    assert not np.array_equal(views["left"], views["right"])  # 0.12 m apart


def _tiny_policy(tmp_path):
    """A seeded, untrained stacked CNN-LSTM at 33x100 saved as ``tmp_path/m.pt``: (model,
    preprocessing, checkpoint path)."""
    torch.manual_seed(0)
    model = build_model("cnn_lstm", variant="stacked", input_hw=[33, 100]).eval()
    pre = {"input_hw": [33, 100], "mean": [100.0, 110.0, 120.0], "std": [60.0, 60.0, 60.0],
           "seq_len": model.seq_len}
    ckpt = save_checkpoint(tmp_path / "m.pt", model, model_name="cnn_lstm", model_cfg=model.cfg,
                           preprocess=pre)
    return model, pre, ckpt


def test_policy_latency_ms(tmp_path):
    model, pre, ckpt = _tiny_policy(tmp_path)
    before = torch.get_num_threads()
    lat = timing.policy_latency_ms(ckpt, n=12, track="oval", threads=1)
    assert torch.get_num_threads() == before  # restored
    assert set(lat) == {"mean_ms", "median_ms", "p95_ms", "budget_ms", "threads", "engine"}
    assert lat["engine"] == config.POLICY_ENGINE
    for k in ("mean_ms", "median_ms", "p95_ms"):
        assert math.isfinite(lat[k]) and lat[k] > 0
    assert lat["median_ms"] <= lat["p95_ms"]
    assert lat["budget_ms"] == pytest.approx(1000 * config.DT) == pytest.approx(40.0)
    assert lat["threads"] == 1
    # measured once per checkpoint: read back (nothing runs), re-measured when the weights change
    real = policy.ModelPolicy.from_checkpoint
    policy.ModelPolicy.from_checkpoint = boom
    try:
        assert timing.policy_latency_ms(ckpt, n=12, track="oval", threads=1) == lat
        with pytest.raises(AssertionError):
            timing.policy_latency_ms(ckpt, n=13, track="oval", threads=1)  # another key
        with torch.no_grad():
            model.fc.bias += 1.0
        save_checkpoint(ckpt, model, model_name="cnn_lstm", model_cfg=model.cfg, preprocess=pre)
        with pytest.raises(AssertionError):
            timing.policy_latency_ms(ckpt, n=12, track="oval", threads=1)
    finally:
        policy.ModelPolicy.from_checkpoint = real
    assert timing.policy_latency_ms(ckpt, n=12, track="oval", threads=1, use_cache=False)["threads"] == 1


def test_a_kept_model_policy_drives_as_a_new_one(tmp_path):
    model, pre, ckpt = _tiny_policy(tmp_path)
    spec, cond = f"model:{ckpt}", grids.Condition(0.6, "ccw", 0.0, "constant")

    def drive():
        r = grids.run_one(spec, cond, track="oval", laps=1)
        return r.summary["frames"], np.asarray(r.trace["steer_cmd"]).tobytes()

    grids._POLICIES.clear()
    fresh = drive()
    kept = grids.build_controller(spec, None, 0, 0.6)
    assert grids.build_controller(spec, None, 0, 0.6) is kept       # built once per process
    assert drive() == fresh                                          # and reset for every run
    with torch.no_grad():
        model.fc.bias += 0.05
    save_checkpoint(ckpt, model, model_name="cnn_lstm", model_cfg=model.cfg, preprocess=pre)
    assert grids.build_controller(spec, None, 0, 0.6) is not kept   # a rewritten file: rebuilt
    assert drive() != fresh
    grids._POLICIES.clear()


def test_a_model_expert_riding_along_is_not_the_learner_itself(tmp_path):
    from lib.study import diagnosis

    model, pre, ckpt = _tiny_policy(tmp_path)
    spec = f"model:{ckpt}"
    res = diagnosis.shadow_expert(spec, grids.Condition(0.6, "ccw", 0.0, "constant"), expert=spec,
                                  track="oval")
    # one policy object would see every frame twice (its frame buffer): the two would differ
    assert len(res["learner"]) > 3 and np.array_equal(res["learner"], res["expert"])
    grids._POLICIES.clear()


def test_grid_cache_file_name_is_safe_for_any_label(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    path = grids._grid_path("PD (paper's /Ts)", config.PROFILES["smoke"])
    assert path.parent == tmp_path / "runs" / "closed_loop" and "/" not in path.name
    assert path.name.endswith("-smoke.json")


def test_export_timings_checks_and_times_both_exports(tmp_path):
    torch.manual_seed(0)
    model = build_model("cnn_node", mode="a", method="rk4", input_hw=[24, 64]).eval()
    pre = {"input_hw": [24, 64], "mean": [100.0, 110.0, 120.0], "std": [60.0, 60.0, 60.0],
           "seq_len": model.seq_len}
    ckpt = save_checkpoint(tmp_path / "node.pt", model, model_name="cnn_node", model_cfg=model.cfg,
                           preprocess=pre)
    row = timing.export_timings(ckpt, tmp_path / "exports", n=5)
    assert (tmp_path / "exports" / "node.torchscript.pt").is_file()
    assert (tmp_path / "exports" / "node.onnx").is_file()
    assert row["torchscript_max_diff"] <= 1e-5 and row["onnx_max_diff"] <= 1e-5
    for k in ("eager_ms", "torchscript_ms", "onnx_ms"):
        assert math.isfinite(row[k]) and row[k] > 0
    assert row["budget_ms"] == pytest.approx(40.0) and row["threads"] == 1


def test_compare_controllers_labels_and_latency(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    seen = []
    monkeypatch.setattr(grids, "closed_loop_grid",
                        lambda spec, label, conds, profile=None, latency_ms=0, **kw:
                        seen.append((spec, label, latency_ms)) or [{"controller": label}])
    # the closed loop drives with the median (a busy machine's slow calls move the mean)
    monkeypatch.setattr(timing, "policy_latency_ms", lambda path: {"mean_ms": 9.87, "median_ms": 2.34})
    rows = grids.compare_controllers({"PD": "pd", "Net": tmp_path / "m.pt"}, [FAST], SMOKE)
    assert rows == [{"controller": "PD"}, {"controller": "Net"}]
    assert seen == [("pd", "PD", config.PD_LATENCY_MS), (f"model:{tmp_path / 'm.pt'}", "Net", 2.3)]


def test_fast_sets_are_separate_and_leave_the_data_version(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    version = recording.data_version(TINY, track="oval")
    sets = recording.ensure_fast_sets(TINY, track="oval")
    assert list(sets) == list(recording.FAST_SETS)
    manifest = json.loads((tmp_path / "data" / "smoke" / "fast" / "manifest.json").read_text())
    assert manifest["tag"]["speed"] == config.SPEED_HIGH
    for name, paths in sets.items():
        (log,) = load_logs(paths[:1])
        assert np.sum(log.camera == "left") == 5              # human_frames / 2
        assert paths[0].parent == tmp_path / "data" / "smoke" / "fast" / name
    assert recording.data_version(TINY, track="oval") == version
    monkeypatch.setattr(recording, "record_set", boom)      # read back from its manifest
    assert recording.ensure_fast_sets(TINY, track="oval") == sets
