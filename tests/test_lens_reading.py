"""lib.study.lens_reading: the sideways shift, a model's reading row (its position response
measured on shifted frames), the detector's label relation, the missing-checkpoint error and
the command line's one-line errors."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lib import config
from lib.errors import DataError
from lib.study import lens_reading as lr
from tests.helpers import make_log


def bar_crop(col: int = 100) -> np.ndarray:
    img = np.full((224, 224, 3), 100, np.uint8)
    img[:, col:col + 6] = 250
    return img


def test_a_shift_moves_the_crop_by_its_640_columns():
    out = lr.shifted(bar_crop(), 64.0)                  # 64 of 640 columns = 22.4 crop columns
    cols = np.nonzero(out[100, :, 0] > 200)[0]
    assert abs(cols.mean() - (102.5 + 22.4)) < 1.0
    assert np.array_equal(lr.shifted(bar_crop(), 0.0), bar_crop())
    with pytest.raises(DataError, match="224x224"):
        lr.shifted(np.zeros((360, 640, 3), np.uint8), 5.0)


def test_a_reading_row_measures_the_response_to_the_shift(monkeypatch):
    from lib.study import protocol
    log = make_log(8)
    log.images[:] = bar_crop()
    slope = -1.5e-3                                     # rad per 640 px column, as a PD would

    def predict(ckpt, logs, lens):
        g = logs[0]
        col = np.array([np.nonzero(im[100, :, 0] > 200)[0].mean() for im in g.images])
        pred = slope * (col - 102.5) * 640 / 224 + g.steering * 0.5 - 0.01
        return {"pred": pred, "true": g.steering, "mse": float(np.mean((pred - g.steering) ** 2))}

    monkeypatch.setattr(protocol, "predict_checkpoint", predict)
    row = lr.reading_row("m", "m.pt", {"real test, left": (log, "left")}, px=20.0)
    r = row["real test, left"]
    assert r["shift_response_mrad_per_px"] == pytest.approx(slope * 1e3, rel=0.08)
    assert r["corr"] == pytest.approx(1.0) and r["bias_rad"] == pytest.approx(-0.01, abs=1e-6)
    assert r["mse_rad2"] > 0


def test_detector_rows_fit_the_label_against_the_error(monkeypatch):
    from lib.study import analysis
    log = make_log(10)
    e = np.linspace(-50, 50, 10)
    log.steering[:] = (0.02 + 1.7e-3 * e).astype(np.float32)
    monkeypatch.setattr(analysis, "detect_errors", lambda imgs, progress=False: (e, np.ones(10, bool)))
    row = lr.detector_rows({"sim": (log, "left")})[0]
    assert row["a_rad"] == pytest.approx(0.02, abs=1e-6) and row["b_mrad_per_px"] == pytest.approx(1.7, rel=1e-4)
    assert row["r"] == pytest.approx(1.0) and row["found"] == 1.0 and row["median_e_px"] == pytest.approx(0.0)
    monkeypatch.setattr(analysis, "detect_errors", lambda imgs, progress=False: (e, np.zeros(10, bool)))
    with pytest.raises(DataError, match="finds the line in 0 frames"):
        lr.detector_rows({"sim": (log, "left")})


def test_a_missing_probe_checkpoint_names_the_command(monkeypatch, tmp_path):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    with pytest.raises(DataError, match="scene_randomisation"):
        lr.checkpoints(config.get_profile("smoke"))


def test_the_right_lens_probe_trains_on_right_frames_only(monkeypatch, tmp_path):
    from lib.study import calibration_ablation, recording
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    seen = {}

    def train_and_score(sets, ckpt, root, profile, progress=True, seed=None, transform=None):
        seen.update(ckpt=ckpt, out=transform([make_log(3, cameras=("left", "right"))]))
        return {"test_mse_rad2": 1.0}

    monkeypatch.setattr(recording, "ensure_datasets", lambda p: {})
    monkeypatch.setattr(calibration_ablation, "train_and_score", train_and_score)
    row = lr.right_lens_row(0, config.get_profile("smoke"), root=tmp_path, progress=False)
    assert row["probe"] == "right lens only" and row["test_mse_rad2"] == 1.0
    assert seen["ckpt"].name == "cnn_lstm_sim-rightonly.pt"
    assert list(seen["out"][0].camera) == ["right"] * 3


def test_bad_arguments_get_one_line():
    r = subprocess.run([sys.executable, "-m", "lib.study.lens_reading", "--shift-px", "0"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--shift-px" in r.stderr
    assert "Traceback" not in r.stderr
