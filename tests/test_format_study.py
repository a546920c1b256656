"""lib.study.format_study: simulated frames in the real files' format (squash, then JPEG at
224x224), the rows' sets and transform, and the command line's one-line errors."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from lib import config
from lib.data.dataset import to_real_format
from lib.data.log import DriveLog
from lib.errors import ConfigError
from lib.study import format_study as fs


def frames(n: int = 3) -> np.ndarray:
    rng = config.make_rng(0, "test-format")
    base = rng.integers(0, 256, (n, 360, 640, 3), dtype=np.uint8)
    return np.ascontiguousarray(cv2.GaussianBlur(base[0], (0, 0), 3)[None].repeat(n, 0))


def test_real_format_squashes_then_compresses_at_224():
    imgs = frames()
    out = fs.real_format(imgs)
    assert out.shape == (3, 224, 224, 3) and out.dtype == np.uint8
    squashed = to_real_format(imgs[0])
    ok, buf = cv2.imencode(".jpg", squashed, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert np.array_equal(out[0], cv2.imdecode(buf, cv2.IMREAD_COLOR))
    diff = np.abs(out[0].astype(int) - squashed.astype(int))
    assert 0 < diff.mean() < 3                              # compressed, still the same picture
    assert not np.array_equal(fs.real_format(imgs, 30)[0], out[0])
    with pytest.raises(ConfigError, match="JPEG quality"):
        fs.real_format(imgs, 0)


def test_real_format_logs_keep_labels_and_stamps():
    n = 3
    log = DriveLog(images=frames(n), steering=np.array([0.1, -0.2, 0.0], np.float32),
                   stamps_ns=np.arange(n, dtype=np.int64) * 40_000_000,
                   camera=np.array(["left"] * n), source="x", image_topics=("a",),
                   steering_topic="s", n_unpaired=0, run="r", speed=np.full(n, 0.6, np.float32))
    (out,) = fs.real_format_logs([log])
    assert out.images.shape == (n, 224, 224, 3)
    assert np.array_equal(out.steering, log.steering) and np.array_equal(out.stamps_ns, log.stamps_ns)
    assert log.images.shape == (n, 360, 640, 3)              # the input log is left as it was


@pytest.mark.parametrize("source, step", [("raw", "jpeg"), ("twice", "calibrated")])
def test_a_row_trains_on_its_sets_in_the_real_format(monkeypatch, tmp_path, source, step):
    from lib.study import calibration_ablation
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    seen = {}

    def train_and_score(sets, ckpt, root, profile, progress=True, seed=None, transform=None):
        seen.update(sets=sets, ckpt=ckpt, seed=seed, transform=transform)
        return {"test_mse_rad2": 1.0, "october_mse_rad2": 2.0}

    monkeypatch.setattr(calibration_ablation, "step_sets", lambda name, p=None: {"pd_train": [name]})
    monkeypatch.setattr(calibration_ablation, "train_and_score", train_and_score)
    row = fs.run_format(source, config.get_profile("smoke"), real_root=tmp_path, seed=1)
    assert seen["sets"] == {"pd_train": [step]} and seen["transform"] is fs.real_format_logs
    assert seen["ckpt"].name == f"cnn_lstm_sim-real_format_{source}-seed1.pt"
    assert row["step"] == f"real_format_{source}" and row["seed"] == 1


@pytest.mark.parametrize("args, message", [(["--sources", "lens"], "unknown source"),
                                           (["--sources"], "nothing to run")])
def test_cli_bad_arguments_are_one_line(capsys, monkeypatch, tmp_path, args, message):
    monkeypatch.setattr(config, "real_data_root", lambda: tmp_path)
    assert fs._cli(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_cli_needs_the_real_data(capsys, monkeypatch):
    monkeypatch.setattr(config, "real_data_root", lambda: None)
    assert fs._cli(["--sources", "raw"]) == 2
    assert "RACECAR_REAL_DATA" in capsys.readouterr().err
