"""lib.study.protocol: the real-data folders, metrics cached next to a checkpoint, table rows, references."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lib import config
from lib.study import protocol
from lib.models.checkpoint import save_checkpoint
from lib.data import DriveLog
from lib.errors import CheckpointError
from lib.io import file_digest
from lib.learning.evaluate import metrics
from lib.models import build_model
from lib.study.protocol import evaluate_cached, predict_checkpoint, real_paths, result_rows

HW = [33, 100]


def make_log(n=10, seed=0, camera="left", run="r") -> DriveLog:
    """``n`` blocky random 640x360 frames at 25 Hz with random labels (some beyond the limit)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (n, 9, 16, 3), dtype=np.uint8)
    images = np.stack([np.kron(b, np.ones((40, 40, 1), np.uint8)) for b in base])
    steer = rng.uniform(-0.5, 0.5, n).astype(np.float32)
    return DriveLog(images=images, steering=steer, stamps_ns=np.arange(n, dtype=np.int64) * 40_000_000,
                    camera=np.full(n, camera), source=Path(f"/fake/{run}"), run=run)


def save_model(path: Path, seed: int = 0) -> Path:
    torch.manual_seed(seed)
    model = build_model("cnn_lstm", variant="stacked", input_hw=HW).eval()
    pre = {"input_hw": HW, "mean": [100.0, 110.0, 120.0], "std": [60.0, 60.0, 60.0],
           "seq_len": model.seq_len}
    save_checkpoint(path, model, model_name="cnn_lstm", model_cfg=model.cfg, preprocess=pre,
                    data_description="protocol test")
    return path


def boom(*args, **kwargs):
    """Stands in for predict_checkpoint where only the cache may answer."""
    raise AssertionError("predicted again")


def test_real_paths(tmp_path):
    p = real_paths(str(tmp_path))  # a str root works too
    assert set(p) == {"train", "test", "crossday"}
    assert p["train"] == [tmp_path / d for d in config.REAL_TRAIN_DIRS] and len(p["train"]) == 2
    assert p["test"] == tmp_path / config.REAL_TEST_DIR
    assert p["crossday"] == tmp_path / config.REAL_CROSSDAY_DIR
    assert "cnn-lstm/data/train/" in str(p["train"][0]) and "/test/" in str(p["test"])


def test_real_paths_exist(real_root):
    p = real_paths(real_root)
    assert all(d.is_dir() for d in p["train"] + [p["test"], p["crossday"]])


def test_evaluate_cached_round_trip(tmp_path, monkeypatch):
    ckpt = save_model(tmp_path / "m.pt")
    logs = [make_log(10, 0, "left", "a"), make_log(8, 1, "right", "b")]
    direct = predict_checkpoint(ckpt, logs)
    assert direct["n"] == (10 - 2) + (8 - 2)  # sequences of 3 within one camera of one log
    assert np.all(np.abs(direct["true"]) <= config.STEER_LIMIT)  # labels saturated
    m = metrics(direct["pred"], direct["true"])
    assert direct["mse"] == pytest.approx(m["mse"])

    first = evaluate_cached(ckpt, logs, "synthetic")
    cache = tmp_path / "m.pt.metrics.json"
    assert cache.exists() and not list(tmp_path.glob(".*.tmp"))
    stored = json.loads(cache.read_text())
    assert stored["tag"] == file_digest(ckpt) and len(stored["entries"]) == 1
    assert first["pred"].dtype == np.float32 and first["true"].dtype == np.float32
    np.testing.assert_allclose(first["pred"], direct["pred"], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(first["true"], direct["true"])
    assert first["mse"] == pytest.approx(direct["mse"], rel=1e-5) and first["n"] == direct["n"]

    # a second call is served from the cache: predicting again would raise
    monkeypatch.setattr(protocol, "predict_checkpoint", boom)
    second = evaluate_cached(ckpt, logs, "synthetic")
    assert second["mse"] == first["mse"] and second["n"] == first["n"]
    np.testing.assert_array_equal(second["pred"], first["pred"])
    # another key is a miss
    with pytest.raises(AssertionError, match="predicted again"):
        evaluate_cached(ckpt, logs, "another key")


def test_evaluate_cached_new_checkpoint_bytes_invalidate(tmp_path, monkeypatch):
    ckpt = save_model(tmp_path / "m.pt", seed=0)
    logs = [make_log(7, 3)]
    calls = []
    real = protocol.predict_checkpoint

    def counting(*args, **kwargs):
        calls.append(args[2:])
        return real(*args, **kwargs)

    monkeypatch.setattr(protocol, "predict_checkpoint", counting)
    a = evaluate_cached(ckpt, logs, "k", camera="left")
    evaluate_cached(ckpt, logs, "k2", camera="left")
    assert len(calls) == 2 and calls[0] == ("left", 0)
    assert len(json.loads((tmp_path / "m.pt.metrics.json").read_text())["entries"]) == 2
    evaluate_cached(ckpt, logs, "k", camera="left")
    assert len(calls) == 2  # cached

    old_sha = file_digest(ckpt)
    save_model(ckpt, seed=1)  # other weights: other bytes under the same name
    assert file_digest(ckpt) != old_sha
    b = evaluate_cached(ckpt, logs, "k", camera="left")
    assert len(calls) == 3
    assert not np.allclose(a["pred"], b["pred"])
    np.testing.assert_array_equal(a["true"], b["true"])
    stored = json.loads((tmp_path / "m.pt.metrics.json").read_text())
    assert stored["tag"] == file_digest(ckpt) and len(stored["entries"]) == 1  # old ones gone


def test_real_results_protocol(tmp_path, monkeypatch):
    seen = []

    def fake(path, data, key, camera="both", max_frames=0):
        seen.append((key, [Path(d).relative_to(tmp_path).as_posix() for d in data], camera,
                     max_frames))
        return {"mse": 0.0, "rmse_deg": 0.0, "within_5deg": 100.0, "n": 1}

    monkeypatch.setattr(protocol, "evaluate_cached", fake)
    res = protocol.real_results(tmp_path / "m.pt", tmp_path, config.PROFILES["smoke"])
    assert list(res) == ["test, both lenses", "test, left lens", "test, right lens", "cross-day (left)"]
    cap = config.PROFILES["smoke"].real_max_frames
    assert seen == [("test-both", [config.REAL_TEST_DIR], "both", cap),
                    ("test-left", [config.REAL_TEST_DIR], "left", cap),
                    ("test-right", [config.REAL_TEST_DIR], "right", cap),
                    ("crossday", [config.REAL_CROSSDAY_DIR], "left", cap)]


def test_result_rows():
    results = {"test, both lenses": {"mse": 0.002, "rmse_deg": 2.56, "within_5deg": 91.0, "n": 829,
                                     "pred": np.zeros(3)},
               "cross-day (left)": {"mse": 0.01, "rmse_deg": 5.7, "within_5deg": 60.0, "n": 1130}}
    rows = result_rows(results, "CNN", config.TABLE_I["CNN"])
    assert rows == [
        {"model": "CNN", "data": "test, both lenses", "mse_rad2": 0.002, "rmse_deg": 2.56,
         "within_5deg_%": 91.0, "n": 829, "paper_mse_rad2": config.TABLE_I["CNN"]},
        {"model": "CNN", "data": "cross-day (left)", "mse_rad2": 0.01, "rmse_deg": 5.7,
         "within_5deg_%": 60.0, "n": 1130, "paper_mse_rad2": config.TABLE_I["CNN"]}]
    assert config.TABLE_I["CNN"] == pytest.approx(0.003157)
    assert [r["paper_mse_rad2"] for r in result_rows(results, "x")] == ["", ""]
    assert result_rows({}, "x") == []


def test_reference_rows_match_the_data_readme(real_root):
    # ../shared/racecar-real/README.md: constant 0.0160 rad^2, previous label 0.0032 rad^2
    const, prev = protocol.reference_rows(real_root, config.PROFILES["default"])
    assert const["model"].startswith("constant") and prev["model"].startswith("previous")
    assert const["data"] == prev["data"] == "test, both lenses"
    assert abs(const["mse_rad2"] - 0.0160) < 0.00005
    assert abs(prev["mse_rad2"] - 0.0032) < 0.00005
    assert const["n"] == 829 and prev["n"] < const["n"]  # the first frame of each lens has no predecessor
    assert prev["within_5deg_%"] > const["within_5deg_%"]


def test_table_one_reads_every_row_from_its_checkpoint(tmp_path, monkeypatch):
    """Table I rows come from the checkpoints: other weights give other rows; no checkpoint, no row."""
    logs = [make_log(9, 4, "left", "a"), make_log(9, 5, "right", "b")]
    a, b = save_model(tmp_path / "a.pt", seed=0), save_model(tmp_path / "b.pt", seed=1)
    rows = protocol.table_one([("A", a, 0.0016), ("B", b, None)], logs, "toy")
    for row, path in zip(rows, (a, b)):
        direct = predict_checkpoint(path, logs)
        assert row["mse_rad2"] == pytest.approx(direct["mse"], rel=1e-5)
        assert row["n"] == direct["n"] == 2 * (9 - 2) and row["checkpoint"] == path.name
    assert rows[0]["paper_mse_rad2"] == 0.0016 and rows[1]["paper_mse_rad2"] == ""
    assert rows[0]["mse_rad2"] != rows[1]["mse_rad2"]
    save_model(b, seed=2)   # retrained: the table follows the new weights
    again = protocol.table_one([("B", b, None)], logs, "toy")
    assert again[0]["mse_rad2"] == pytest.approx(predict_checkpoint(b, logs)["mse"], rel=1e-5)
    assert again[0]["mse_rad2"] != rows[1]["mse_rad2"]
    with pytest.raises(CheckpointError, match="no checkpoint for the Table I row 'C'"):
        protocol.table_one([("C", tmp_path / "missing.pt", None)], logs, "toy")


def test_logs_reference_rows_by_hand():
    train, test = make_log(6, 7), make_log(5, 8)
    const, prev = protocol.logs_reference_rows([train], [test], seq_len=1, data="toy")
    clip = lambda x: np.clip(x, -config.STEER_LIMIT, config.STEER_LIMIT)  # noqa: E731
    y = clip(test.steering).astype(np.float64)
    assert const["mse_rad2"] == pytest.approx(np.mean((y - clip(train.steering).mean()) ** 2), rel=1e-5)
    assert prev["mse_rad2"] == pytest.approx(np.mean((y[1:] - y[:-1]) ** 2), rel=1e-5)
    assert const["data"] == prev["data"] == "toy" and prev["n"] == 4


def test_paper_value_only_beside_the_papers_configuration():
    # the paper's one CNN-NODE number is its RK4 model; Euler underperformed and (b) is ours
    assert protocol.paper_mse("CNN-NODE (RK4)") == config.TABLE_I["CNN-NODE"]
    assert protocol.paper_mse("CNN-NODE (Euler)") is None
    assert protocol.paper_mse("CNN-NODE (RK4, (b) ODE-RNN)") is None
    assert protocol.paper_mse("CNN") == config.TABLE_I["CNN"]
    assert protocol.paper_mse("CNN-LSTM") == config.TABLE_I["CNN-LSTM"]


def test_a_study_without_the_real_data_names_itself_and_the_variable(monkeypatch, tmp_path):
    from lib.errors import ConfigError
    monkeypatch.setattr(config, "real_data_root", lambda: None)
    with pytest.raises(ConfigError, match="the tape input study scores on the real data: set RACECAR_REAL_DATA"):
        protocol.require_real_root("the tape input study")
    monkeypatch.setattr(config, "real_data_root", lambda: tmp_path)
    assert protocol.require_real_root("any study") == tmp_path
