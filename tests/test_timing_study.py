"""The camera-rate recording (lib.study.camera_rate: frames at the camera's rate, the PD on every
one of them, a recorder on the real intervals that writes exactly the frames asked) and the
timing study (lib.study.timing_study: detector jitter, mixed rows, the exported rows and their
ratios, the command line's one-line errors)."""
from __future__ import annotations

import numpy as np
import pytest

from lib import config
from lib.data.sources import load_logs
from lib.errors import ConfigError
from lib.sim.spec import RunSpec, timing_samples
from lib.sim.track import load_track
from lib.sim.world import EPOCH_NS
from lib.study import camera_rate
from lib.study import timing_study as study
from lib.study.experts import expert_spec
from lib.study.grids import build_controller
from lib.study.recording import RecordSpec


def test_camera_substeps_add_up_to_the_rate():
    assert camera_rate.camera_substeps(30.0) == (7, 6, 7)          # 100 ms per three frames
    assert camera_rate.camera_substeps(50.0) == (4,)
    assert camera_rate.camera_substeps(60.0) == (3, 4, 3)          # 50 ms per three frames
    with pytest.raises(ConfigError, match="camera rate"):
        camera_rate.camera_substeps(0.5)


def _pd_run_spec(seed: int = 3):
    """(track, RunSpec) of a PD recording on the oval with the real PD's timing."""
    trk = load_track("oval")
    spec = RunSpec(trk, speed=config.SPEED_LOW, laps=10_000, seed=seed, max_time_s=30.0,
                   lighting="constant", **expert_spec("pd"))
    return trk, spec


def test_world_steps_at_the_camera_rate_and_the_recorder_writes_the_frames_asked(tmp_path):
    trk, spec = _pd_run_spec()
    rec = camera_rate.ScheduledRecorder(tmp_path / "bag", timing_samples("pd")["intervals"],
                                     config.make_rng(3, "record-times"), 25)
    pd = build_controller("pd", trk, 3, config.SPEED_LOW)
    with camera_rate.CameraRateWorld(spec, ("left",), [rec]) as world:
        obs = world.reset()
        while not world.done:
            if rec.full:
                world.stop()
            obs = world.step(pd(obs))
    t_ms = np.round(np.asarray([r.t for r in world.trace.rows]) * 1000).astype(int)
    steps = np.diff(t_ms)
    assert set(steps) == {30, 35} and abs(steps.mean() - 1000 / 30) < 1.0   # 30 FPS
    assert len(rec.pubs) == len(world.trace.rows) > 25   # the PD ran on every camera frame
    (log,) = load_logs([tmp_path / "bag"])
    assert np.sum(log.camera == "left") == np.sum(log.camera == "right") == 25
    left = log.stamps_ns[log.camera == "left"]
    assert np.all(np.diff(left) > 0)                      # a camera frame is written once
    # every label is a command the PD published at or before the image, within the skew
    pubs = np.asarray(rec.pubs)
    cmds = np.asarray([r.steer_cmd for r in world.trace.rows], np.float32)
    for stamp, label in zip(left, log.steering[log.camera == "left"]):
        j = np.searchsorted(pubs, stamp, side="right") - 1
        assert j >= 0 and stamp - pubs[j] <= 100_000_000
        assert label == pytest.approx(cmds[j], abs=1e-6)
    # the image is the latest camera frame at or before its stamp: at most one frame older
    capture_s = np.asarray([r.t for r in world.trace.rows])
    cap_ns = np.round(capture_s * 1e9).astype(np.int64) + EPOCH_NS
    age_ms = [(s - cap_ns[np.searchsorted(cap_ns, s, side="right") - 1]) / 1e6 for s in left]
    assert max(age_ms) < 35.0 + 1e-6


def test_record_async_set_is_deterministic_and_exact(tmp_path):
    spec = RecordSpec("pd_train", "pd", 20, "ccw", 0.0, 5)
    a = camera_rate.record_async_set(spec, tmp_path / "a", track="oval")
    b = camera_rate.record_async_set(spec, tmp_path / "b", track="oval")
    la, lb = load_logs(a, "left")[0], load_logs(b, "left")[0]
    assert len(la) == 20
    assert np.array_equal(la.stamps_ns, lb.stamps_ns) and np.array_equal(la.steering, lb.steering)
    with pytest.raises(ConfigError, match="PD sets"):
        camera_rate.record_async_set(RecordSpec("h", "manual", 5, "ccw", 0.0, 1), tmp_path / "h")


@pytest.mark.parametrize("args, message", [(["--fps", "0"], "camera rate"),
                                           (["--fps", "--mix", "timing"], "PD_STEP:PERSON_STEP"),
                                           (["--fps", "--mix", "timing:lens"], "unknown calibration step"),
                                           (["--fps"], "nothing to run"),
                                           (["--fps", "--person-period-ms", "42"], "frame period"),
                                           (["--fps", "--person-frames", "800", "--calibrated"],
                                            "--person-period-ms"),
                                           (["--fps", "--person-period-ms", "45", "--person-frames", "0"],
                                            "person-like sets of 0 frames")])
def test_cli_bad_arguments_are_one_line(capsys, args, message):
    assert study._cli(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_check_mix():
    assert study.check_mix("timing:calibrated") == ("timing", "calibrated")


def test_ratios_are_within_a_seed_and_the_export_reads_back(tmp_path):
    from lib.study import calibration_ablation
    rows = [{"step": "calibrated", "seed": 0, "test_mse_rad2": 4.0, "october_mse_rad2": 2.0},
            {"step": "calibrated", "seed": 1, "test_mse_rad2": 8.0, "october_mse_rad2": 1.0},
            {"step": "async_pd_30fps", "seed": 0, "test_mse_rad2": 2.0, "october_mse_rad2": 1.0},
            {"step": "async_pd_30fps", "seed": 1, "test_mse_rad2": 2.0, "october_mse_rad2": 3.0},
            {"step": "async_pd_60fps", "seed": 2, "test_mse_rad2": 1.0, "october_mse_rad2": 1.0}]
    out = study.with_ratios([dict(r) for r in rows])
    assert [r.get("test_vs_calibrated") for r in out] == [1.0, 1.0, 0.5, 0.25, None]
    assert [r.get("october_vs_calibrated") for r in out] == [1.0, 1.0, 0.5, 3.0, None]
    path = study.export(out, config.get_profile("smoke"), tmp_path / "study.json")
    doc = calibration_ablation.recorded_rows(path)
    assert doc["rows"] == out and doc["command"] == "python -m lib.study.timing_study --export"
    fig = study.study_figure(out, 3.0)
    assert fig.axes[0].get_ylabel() == "MSE on real frames, rad²"


def test_detector_jitter_measures_a_known_frame_to_frame_shift():
    """A rendered frame shifted sideways by +-a px on alternate frames: e moves 2a per frame and
    its second difference is +-2a, so the robust sd is 1.4826 x 2a; gaps over 60 ms count not."""
    from lib.sim.world import World
    with World(RunSpec("oval", lighting="constant"), ("left",)) as world:
        frame = world.reset().left
    stamps = np.arange(12) * 0.04
    still = study.detector_jitter([frame] * 12, stamps, real=False)
    assert still["found_%"] == 100.0 and still["mean_abs_step_px"] == 0.0
    assert still["robust_sd_d2_px"] == 0.0
    a = 20
    shaken = [np.roll(frame, a * (-1) ** k, axis=1) for k in range(12)]
    j = study.detector_jitter(shaken, stamps, real=False)
    assert j["mean_abs_step_px"] == pytest.approx(2 * a, rel=0.15)
    assert j["robust_sd_d2_px"] == pytest.approx(1.4826 * 2 * a, rel=0.15)
    gaps = study.detector_jitter(shaken, np.arange(12) * 0.1, real=False)
    assert np.isnan(gaps["mean_abs_step_px"]) and np.isnan(gaps["robust_sd_d2_px"])


def test_mixed_row_takes_the_pd_set_of_one_step_and_the_person_sets_of_the_other(monkeypatch,
                                                                                   tmp_path):
    from lib.study import calibration_ablation
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    fake = {name: {s: [f"{name}/{s}"] for s in ("pd_train", "pd_test", "human_ccw", "human_cw")}
            for name in ("timing", "calibrated")}
    seen = {}

    def train_and_score(sets, ckpt, root, profile, progress=True, seed=None, transform=None):
        seen.update(sets=sets, ckpt=ckpt, seed=seed)
        return {"test_mse_rad2": 1.0, "october_mse_rad2": 2.0}

    monkeypatch.setattr(calibration_ablation, "step_sets", lambda name, p=None: fake[name])
    monkeypatch.setattr(calibration_ablation, "train_and_score", train_and_score)
    profile = config.get_profile("smoke")
    row = study.mixed_row("timing", "calibrated", profile, real_root=tmp_path, seed=1)
    assert seen["sets"]["pd_train"] == ["timing/pd_train"]
    assert seen["sets"]["human_ccw"] == ["calibrated/human_ccw"]
    assert seen["sets"]["human_cw"] == ["calibrated/human_cw"]
    assert seen["ckpt"].name == "cnn_lstm_sim-pd_timing-person_calibrated-seed1.pt"
    assert row["step"] == "pd:timing, person:calibrated" and row["seed"] == seen["seed"] == 1
    with pytest.raises(ConfigError, match="unknown calibration step"):
        study.mixed_row("lens", "calibrated", profile, real_root=tmp_path)


def test_fixed_period_person_set_has_exact_frames_and_intervals(tmp_path):
    spec = RecordSpec("human_ccw", "manual", 25, "ccw", 0.25, 7)
    bags = camera_rate.record_fixed_period_set(spec, tmp_path / "h", 45.0, track="oval")
    (log,) = load_logs(bags)
    assert np.sum(log.camera == "left") == np.sum(log.camera == "right") == 25
    left = log.stamps_ns[log.camera == "left"]
    assert set(np.diff(left).tolist()) == {45_000_000}
    assert camera_rate.period_substeps(45.0) == 9
    with pytest.raises(ConfigError, match="frame period"):
        camera_rate.period_substeps(42.0)
    with pytest.raises(ConfigError, match="person-like sets"):
        camera_rate.record_fixed_period_set(RecordSpec("p", "pd", 5, "ccw", 0.0, 1), tmp_path / "p", 45.0)


def test_fixed_period_40ms_records_the_ablations_timing_undone_person_set(tmp_path):
    """The fixed-period rows compare with the ablation's timing row: at 40 ms the fixed-period
    recording gives the same labels, stamps and images as the recording with the timing undone."""
    from lib.study.recording import Undo, record_set
    spec = RecordSpec("human_cw", "manual", 30, "cw", 0.6, 11)
    (a,) = load_logs(camera_rate.record_fixed_period_set(spec, tmp_path / "a", 40.0, track="oval"))
    (b,) = load_logs(record_set(spec, tmp_path / "b", track="oval", undo=Undo(timing=True)))
    assert len(a) == len(b) == 60 and np.ptp(a.steering) > 0
    for field in ("stamps_ns", "steering", "camera", "images"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_fixed_period_rows_name_their_frame_count(tmp_path, monkeypatch):
    seen = {}

    def fake_record(spec, folder, period_ms, track="paper", speed=None):
        seen[spec.name] = (spec.frames, period_ms, folder.parent.name)
        return [folder / "bag"]
    monkeypatch.setattr(study, "record_fixed_period_set", fake_record)
    monkeypatch.setattr(study, "ensure_datasets", lambda p: {"pd_train": ["pd"]})
    monkeypatch.setattr(config, "data_dir", lambda: tmp_path)
    sets = study.person_period_sets(config.get_profile("smoke"), 45.0, frames=12)
    assert seen == {"human_ccw": (12, 45.0, "person_45ms_12f"), "human_cw": (12, 45.0, "person_45ms_12f")}
    assert sets["pd_train"] == ["pd"] and sets["human_cw"][0].parent.name == "human_cw"
    assert study._period_name(45.0, None) == "person_45ms"
    assert study._short_label("person_45ms_800f") == "person sets:\nexact 45 ms, 800 fr."
    assert study._short_label("real_format_raw") == "frames as the real\nfiles: raw"
    with pytest.raises(ConfigError, match="person-like sets of 0 frames"):
        study.person_period_sets(config.get_profile("smoke"), 45.0, frames=0)


def test_merged_rows_keep_other_steps_and_replace_the_same(tmp_path):
    path = tmp_path / "study.json"
    assert study.merged_rows(path, [{"step": "a", "seed": 0}]) == [{"step": "a", "seed": 0}]
    old = [{"step": "calibrated", "seed": 0, "test_mse_rad2": 1.0},
           {"step": "x", "seed": 0, "test_mse_rad2": 2.0}]
    study.export(old, config.get_profile("smoke"), path)
    new = [{"step": "x", "seed": 0, "test_mse_rad2": 3.0}, {"step": "x", "seed": 1, "test_mse_rad2": 4.0}]
    assert study.merged_rows(path, new) == [old[0], *new]
    later = [{"step": "x", "seed": 2, "test_mse_rad2": 5.0}, {"step": "calibrated", "seed": 1, "test_mse_rad2": 6.0}]
    assert [(r["step"], r["seed"]) for r in study.merged_rows(path, later)] == [
        ("calibrated", 0), ("calibrated", 1), ("x", 0), ("x", 2)]      # by step, then seed
