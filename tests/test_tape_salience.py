"""lib.study.tape_salience: the saturation blend, the probe's per-image jitter (seeded, within
its range, labels untouched), the probe's training transform, the diagnosis's rows, and the
command line's one-line errors."""
from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from lib.errors import ConfigError
from lib.study import tape_salience as ts
from tests.helpers import make_log


def red_on_grey() -> np.ndarray:
    img = np.full((20, 30, 3), 120, np.uint8)
    img[:, 10:20] = (40, 50, 200)                      # BGR: a red tape on a grey floor
    return img


def saturation(img: np.ndarray) -> float:
    return float(cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[:, 10:20, 1].mean())


def test_saturate_blends_with_the_frames_own_grey():
    img = red_on_grey()
    assert np.array_equal(ts.saturate(img, 1.0), img)
    grey = ts.saturate(img, 0.0)
    assert (grey[..., 0] == grey[..., 1]).all() and (grey[..., 1] == grey[..., 2]).all()
    assert np.array_equal(grey[:, :10], img[:, :10])    # the grey floor stays as it was
    s = [saturation(ts.saturate(img, f)) for f in (0.5, 1.0, 1.5)]
    assert s[0] < s[1] < s[2]
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="saturation factor"):
            ts.saturate(img, bad)


def test_saturated_log_takes_one_factor_per_image_and_keeps_the_labels():
    log = make_log(4, h=20, w=30)
    log.images[:] = red_on_grey()
    out = ts.saturated_log(log, np.array([0.5, 1.0, 1.5, 2.0]))
    s = [saturation(im) for im in out.images]
    assert s == sorted(s) and s[1] == saturation(log.images[1])
    assert np.array_equal(out.steering, log.steering) and np.array_equal(out.stamps_ns, log.stamps_ns)
    assert np.array_equal(log.images[0], red_on_grey())   # the input log is left as it was


def test_jitter_logs_is_seeded_per_log_and_within_its_range():
    logs = [make_log(6, h=20, w=30, run=f"r{k}") for k in range(2)]
    for log in logs:
        log.images[:] = red_on_grey()
    a, b, c = ts.jitter_logs(logs, 0), ts.jitter_logs(logs, 0), ts.jitter_logs(logs, 1)
    assert all(np.array_equal(x.images, y.images) for x, y in zip(a, b))
    assert not all(np.array_equal(x.images, y.images) for x, y in zip(a, c))
    lo, hi = (saturation(ts.saturate(red_on_grey(), f)) for f in ts.SAT_RANGE)
    s = [saturation(im) for log in a for im in log.images]
    assert all(lo - 1 <= v <= hi + 1 for v in s) and len({round(v) for v in s}) > 3
    assert not np.array_equal(a[0].images, a[1].images)   # each log its own draws


def test_the_probe_trains_on_jittered_logs(monkeypatch, tmp_path):
    from lib import config
    from lib.study import calibration_ablation, recording, stereo_study
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    seen = {}

    def train_and_score(sets, ckpt, root, profile, progress=True, seed=None, transform=None):
        seen.update(ckpt=ckpt, seed=seed, out=transform([log]))
        return {"test_mse_rad2": 1.0, "october_mse_rad2": 2.0}

    log = make_log(5, h=20, w=30)
    log.images[:] = red_on_grey()
    monkeypatch.setattr(recording, "ensure_datasets", lambda p: {"pd_train": ["x"]})
    monkeypatch.setattr(calibration_ablation, "train_and_score", train_and_score)
    monkeypatch.setattr(stereo_study, "lens_scores", lambda c, r, p: {"test_left_mse_rad2": 3.0})
    monkeypatch.setattr(ts, "train_scores", lambda c, r: {"real_train_mean_mse_rad2": 4.0})
    row = ts.run_probe(1, config.get_profile("smoke"), root=tmp_path, progress=False)
    assert row["probe"] == ts.PROBE and row["seed"] == 1 and seen["seed"] == 1
    assert row["test_mse_rad2"] == 1.0 and row["test_left_mse_rad2"] == 3.0
    assert row["real_train_mean_mse_rad2"] == 4.0
    assert seen["ckpt"].name == "cnn_lstm_sim-satjitter-seed1.pt"
    assert np.array_equal(seen["out"][0].images, ts.jitter_logs([log], 1)[0].images)


def test_dose_rows_score_every_factor_once_with_the_frames_as_they_are(monkeypatch):
    seen = []

    def score(ckpt, log, lens):
        seen.append(saturation(log.images[0]))
        return {"mse_rad2": seen[-1], "bias_rad": 0.0, "corr": 1.0, "n": len(log)}

    monkeypatch.setattr(ts, "_score", score)
    log = make_log(3, h=20, w=30)
    log.images[:] = red_on_grey()
    rows = ts.dose_rows("ck.pt", [("real test", "left", log)], factors=(2.0, 0.5, 1.0))
    assert [r["factor"] for r in rows] == [0.5, 1.0, 2.0]
    assert rows[1]["mse_rad2"] == saturation(red_on_grey())
    assert rows[0]["mse_rad2"] < rows[1]["mse_rad2"] < rows[2]["mse_rad2"]
    assert all(r["data"] == "real test" and r["lens"] == "left" for r in rows)


@pytest.mark.parametrize("args, pattern", [(["--factors", "-1"], "saturation factor"),
                                           (["--factors", "nan"], "saturation factor")])
def test_bad_arguments_get_one_line(args, pattern):
    r = subprocess.run([sys.executable, "-m", "lib.study.tape_salience", *args],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and pattern in r.stderr
    assert "Traceback" not in r.stderr


def test_dose_table_and_figure():
    dose = [{"data": d, "lens": "left", "factor": f, "mse_rad2": m}
            for d, pts in (("real test", ((1.0, 0.02), (2.0, 0.01))), ("sim pd_test", ((1.0, 0.001), (2.0, 0.002))))
            for f, m in pts]
    rows = ts.dose_table(dose)
    assert [r["data"] for r in rows] == ["real test", "sim pd_test"]
    assert rows[0]["x2 / x1"] == pytest.approx(0.5) and rows[1]["x2 / x1"] == pytest.approx(2.0)
    fig = ts.dose_figure(dose)
    ax = fig.axes[0]
    assert "saturation" in ax.get_xlabel() and "rad²" in ax.get_ylabel() and len(ax.lines) == 3
    assert ax.lines[1].get_color() == "0.45"                      # the simulated frames in grey


def test_load_export_names_the_file(tmp_path):
    from lib.errors import DataError
    bad = tmp_path / "x.json"
    bad.write_text('{"rows": [{"probe": "a", "test_mse_rad2": 1}], "dose": []}')
    with pytest.raises(DataError, match="x.json"):
        ts.load_export(bad)
    with pytest.raises(DataError, match="missing.json"):
        ts.load_export(tmp_path / "missing.json")


def test_the_second_counter_clockwise_set_is_the_clockwise_spec_turned_and_recorded_once(monkeypatch, tmp_path):
    from lib import config
    from lib.study import recording
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    calls = []

    def record_set(spec, folder, *a, **k):
        calls.append(spec)
        (folder / f"{spec.name}_00").mkdir(parents=True)
        return [folder / f"{spec.name}_00"]

    monkeypatch.setattr(recording, "record_set", record_set)
    profile = config.get_profile("smoke")
    bags = ts.ccw_person_set(profile)
    cw = next(s for s in recording.record_specs(profile) if s.name == "human_cw")
    assert len(calls) == 1 and calls[0].direction == "ccw" and calls[0].name == "human_ccw_b"
    assert (calls[0].start, calls[0].seed, calls[0].frames) == (cw.start, cw.seed, cw.frames)
    assert bags == [tmp_path / "data" / "smoke" / "salience_probe" / "human_ccw_b" / "human_ccw_b_00"]
    assert ts.ccw_person_set(profile) == bags and len(calls) == 1         # reused
    assert not list(bags[0].parent.parent.glob("*.partial"))
    monkeypatch.setattr(recording, "data_version", lambda p=None: "another")
    assert ts.ccw_person_set(profile) == bags and len(calls) == 2         # recorded again


def test_a_failed_recording_leaves_nothing_under_the_sets_name(monkeypatch, tmp_path):
    from lib import config
    from lib.study import recording
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))

    def record_set(spec, folder, *a, **k):
        (folder / f"{spec.name}_00").mkdir(parents=True)
        raise RuntimeError("the run ended early")

    monkeypatch.setattr(recording, "record_set", record_set)
    with pytest.raises(RuntimeError):
        ts.ccw_person_set(config.get_profile("smoke"))
    assert not (tmp_path / "data" / "smoke" / "salience_probe" / "human_ccw_b").exists()


def test_an_export_keeps_the_parts_not_run(monkeypatch, tmp_path):
    import json
    path = tmp_path / "study.json"
    monkeypatch.setattr(ts, "EXPORT_PATH", path)
    monkeypatch.setattr(ts, "_root", lambda: tmp_path)
    row = lambda probe, seed, mse: {"probe": probe, "seed": seed, "test_mse_rad2": mse}
    monkeypatch.setattr(ts, "calibrated_row", lambda seed, p, r: row("calibrated", seed, 1.0))
    monkeypatch.setattr(ts, "run_probe", lambda seed, p, r: row(ts.PROBE, seed, 2.0))
    monkeypatch.setattr(ts, "direction_row", lambda seed, p, r: row(ts.DIRECTION, seed, 3.0))
    dose = [{"data": "real test", "lens": "left", "factor": 1.0, "mse_rad2": 0.5}]
    path.write_text(json.dumps({"command": "first", "dose": dose,
                                "rows": [row("calibrated", 0, 1.0), row(ts.PROBE, 0, 9.0)]}))
    assert ts.main(["--parts", "probe", "direction", "--seeds", "0", "--export"]) == 0
    doc = json.loads(path.read_text())
    assert doc["dose"] == dose                                        # kept from the file
    assert [(r["probe"], r["seed"], r["test_mse_rad2"]) for r in doc["rows"]] == [
        ("calibrated", 0, 1.0), (ts.PROBE, 0, 2.0), (ts.DIRECTION, 0, 3.0)]   # replaced, added, ordered
    assert doc["command"].startswith("first; python -m lib.study.tape_salience --parts probe direction")
