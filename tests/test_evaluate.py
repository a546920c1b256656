"""lib.learning.evaluate: metrics by hand, baselines, the Fig. 4 plot, ModelPolicy, CLI, real models."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from lib import config
from lib.cli import main
from lib.data import DriveLog
from lib.models.checkpoint import load_checkpoint
from lib.data.dataset import TorchFrames, build_frameset, zscore_stats
from lib.errors import CheckpointError, ConfigError, DataError
from lib.control.policy import ModelPolicy
from lib.learning.evaluate import (constant_baseline, evaluate_checkpoint, metrics, plot_predictions,
                                   predict, previous_label_baseline)
from lib.sim import world


def test_metrics_by_hand():
    # errors 0, 0.1 rad (5.73 deg), -0.05 rad (2.86 deg), 6 deg = 0.10471976 rad
    pred = [0.0, 0.1, -0.05, 0.3]
    true = [0.0, 0.0, 0.0, 0.3 - 6 * math.pi / 180]
    m = metrics(pred, true)
    # mse = (0 + 0.01 + 0.0025 + 0.0109662271) / 4 = 0.0058665568
    assert m["mse"] == pytest.approx(0.0058665568, rel=1e-7)
    assert m["rmse_deg"] == pytest.approx(4.388482, rel=1e-6)  # sqrt(mse) = 0.0765934 rad
    assert m["within_5deg"] == 50.0 and m["n"] == 4
    # exactly 5 degrees counts as within
    assert metrics([math.radians(5.0), 0.0], [0.0, 0.0])["within_5deg"] == 100.0
    with pytest.raises(DataError, match="3 predictions for 2 labels"):
        metrics([0, 0, 0], [0, 0])
    with pytest.raises(DataError, match="no samples"):
        metrics([], [])


def make_log(n=12, camera="left", run="r", seed=0, labels=None, hw=(config.FRAME_H, config.FRAME_W)):
    """A DriveLog of ``n`` random-ish 640x360 frames at 25 Hz."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8)
    images = np.stack([np.kron(b, np.ones((hw[0] // 8, hw[1] // 8, 1), np.uint8)) for b in base])
    images = np.clip(images.astype(np.int16) + rng.integers(-20, 21, images.shape), 0, 255).astype(np.uint8)
    steer = rng.uniform(-0.3, 0.3, n).astype(np.float32) if labels is None else np.float32(labels)
    return DriveLog(images=images, steering=steer, stamps_ns=np.arange(n, dtype=np.int64) * 40_000_000,
                    camera=np.full(n, camera), source=Path(f"/fake/{run}"), run=run)


def test_baselines_by_hand():
    a = make_log(3, "left", "a", labels=[0.0, 0.1, 0.3])
    b = make_log(3, "right", "a", labels=[0.3, -0.1, -0.2])
    fs = build_frameset([a, b], (8, 8), seq_len=1)
    # predecessors: 0.1<-0.0, 0.3<-0.1, (0.3 first of its camera), -0.1<-0.3, -0.2<-(-0.1)
    m = previous_label_baseline(fs)
    assert m["n"] == 4 and m["mse"] == pytest.approx((0.01 + 0.04 + 0.16 + 0.01) / 4)
    fs2 = build_frameset([a, b], (8, 8), seq_len=2)  # samples end on frames 1, 2 and 4, 5
    assert previous_label_baseline(fs2)["mse"] == pytest.approx((0.01 + 0.04 + 0.16 + 0.01) / 4)
    fs3 = build_frameset([a, b], (8, 8), seq_len=3)  # samples end on frame 2 and 5 only
    assert previous_label_baseline(fs3)["mse"] == pytest.approx((0.04 + 0.01) / 2)
    # a run change also breaks the chain
    c = make_log(2, "left", "c", labels=[0.2, 0.2])
    assert previous_label_baseline(build_frameset([a, c], (8, 8)))["n"] == 3
    # constant: train mean 0.2; test labels 0.2 and 0.0 -> errors 0, 0.2
    assert constant_baseline(np.float32([0.1, 0.3]), np.float32([0.2, 0.0]))["mse"] == pytest.approx(0.02)
    m = constant_baseline(fs, fs)  # FrameSets work too: their sample labels
    labels = fs.targets.astype(np.float64)
    assert m["mse"] == pytest.approx(np.mean((labels - labels.mean()) ** 2))


def test_plot_predictions():
    true = np.float32([0.0, 0.1, 0.2, 0.1])
    pred = np.float32([0.0, 0.1, 0.1, 0.1])
    fig = plot_predictions(true, pred, "CNN")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time (s)" and ax.get_ylabel() == "steering (rad)"
    assert "CNN" in ax.get_title() and "MSE 2.500e-03" in ax.get_title()
    assert len(ax.lines) == 2
    assert np.allclose(ax.lines[0].get_xdata(), [0, 0.04, 0.08, 0.12])
    assert np.array_equal(ax.lines[1].get_ydata(), pred)
    assert plot_predictions(true, pred, dt=None).axes[0].get_xlabel() == "sample"


class Recorder(nn.Module):
    """Returns a fixed output and remembers every input (B, T, 3, H, W)."""

    def __init__(self, seq_len, out=0.0):
        super().__init__()
        self.seq_len, self.out, self.seen = seq_len, out, []

    def forward(self, x):
        self.seen.append(x.clone())
        return torch.full((x.shape[0],), self.out)


def test_policy_buffer_matches_offline_preprocessing_bit_for_bit():
    log = make_log(6)
    hw = (20, 30)
    fs = build_frameset(log, hw, seq_len=3)
    mean, std = zscore_stats(fs)
    offline = TorchFrames(fs, mean, std)
    model = Recorder(3)
    # eager: the recorder sees the very tensors the policy builds (onnxruntime would run a copy)
    policy = ModelPolicy(model, {"input_hw": hw, "mean": mean, "std": std, "seq_len": 3}, engine="eager")
    assert policy.cameras == ("left",)
    live = [policy.preprocess(f) for f in log.images]
    for k, frame in enumerate(log.images):
        policy(frame)
    first = model.seen[0][0]
    assert all(torch.equal(first[t], live[0]) for t in range(3))  # the first frame repeated
    second = model.seen[1][0]
    assert torch.equal(second[0], live[0]) and torch.equal(second[1], live[0]) and torch.equal(second[2], live[1])
    for k in range(2, 6):  # later calls: the buffer shifts; identical to the offline sample
        x_offline, _ = offline[k - 2]
        assert torch.equal(model.seen[k][0], x_offline), k
    assert len(policy.timings_ms) == 6 and policy.mean_ms > 0
    policy.reset()
    assert policy.timings_ms == [] and math.isnan(policy.mean_ms)
    policy(log.images[3])
    assert all(torch.equal(model.seen[-1][0][t], live[3]) for t in range(3))


def test_policy_saturates_and_reads_its_lens():
    frame = make_log(1).images[0]
    pre = {"input_hw": [8, 8], "mean": [0, 0, 0], "std": [1, 1, 1], "seq_len": 1}
    assert ModelPolicy(Recorder(1, 1.0), pre)(frame) == pytest.approx(config.STEER_LIMIT)
    assert ModelPolicy(Recorder(1, -5.0), pre)(frame) == pytest.approx(-config.STEER_LIMIT)
    assert ModelPolicy(Recorder(1, 0.1), pre)(frame) == pytest.approx(0.1)
    obs = type("Obs", (), {"left": None, "right": frame})()
    right = ModelPolicy(Recorder(1, 0.2), pre, lens="right")
    assert right.cameras == ("right",) and right(obs) == pytest.approx(0.2)
    with pytest.raises(DataError, match="no 'left' frame"):
        ModelPolicy(Recorder(1), pre)(obs)


@pytest.mark.parametrize("name,seq_len", [("cnn", 1), ("cnn_lstm", 3), ("cnn_node", 3)])
def test_policy_engines_agree(name, seq_len):
    # onnxruntime runs the trunk (cached features) or the whole model; eager torch the same
    # weights: the commands agree up to float rounding, call after call
    from lib.models import build_model
    config.seed_everything(0)
    hw = (32, 32) if name == "cnn" else (66, 200)
    model = build_model(name, input_hw=list(hw))
    pre = {"input_hw": hw, "mean": [0.4, 0.4, 0.4], "std": [0.2, 0.2, 0.2], "seq_len": seq_len}
    eager, ort = ModelPolicy(model, pre, engine="eager"), ModelPolicy(model, pre, engine="onnxruntime")
    assert eager.engine == "eager" and ort.engine == "onnxruntime"
    assert not model.training   # exporting for onnxruntime leaves the shared model in eval mode
    frames = make_log(5).images
    diffs = [abs(eager(f) - ort(f)) for f in frames]
    assert max(diffs) < 1e-5
    with pytest.raises(ConfigError, match="engine must be one of eager, onnxruntime"):
        ModelPolicy(model, pre, engine="tensorrt")


@pytest.fixture(scope="module")
def lstm_checkpoint(tmp_path_factory):
    """A tiny real CNN-LSTM trained one epoch by lib.learning.train.fit on synthetic logs."""
    from lib.learning.train import fit

    out = tmp_path_factory.mktemp("ckpt") / "lstm.pt"
    logs = [make_log(40, "left", "a", seed=1), make_log(40, "right", "a", seed=2)]
    res = fit("cnn_lstm", {"input_hw": [66, 200]}, logs, "smoke", out, epochs=1, batch_size=16,
              progress=False)
    return out, logs, res


def test_fit_evaluate_and_policy_with_a_real_model(lstm_checkpoint, capsys):
    out, logs, res = lstm_checkpoint
    assert res.history[0]["epoch"] == 1 and res.val_metrics["n"] > 0
    # predict on the validation split reproduces the validation MSE of training
    from lib.learning.train import training_split

    model, ckpt = load_checkpoint(out, expect_model="cnn_lstm")
    pre = ckpt["preprocess"]
    assert pre["input_hw"] == [66, 200] and pre["seq_len"] == 3 and ckpt["label_saturation"] == 0.34
    _, val, _ = training_split(logs, model, seed=0)
    pred = predict(model, val, np.float32(pre["mean"]), np.float32(pre["std"]), progress=False)
    assert metrics(pred, val.targets)["mse"] == pytest.approx(res.best_val_loss, rel=1e-5)
    # evaluate_checkpoint builds its own frameset from the logs (both cameras)
    m = evaluate_checkpoint(out, logs, progress=False)
    assert m["n"] == 2 * (40 - 2) and m["model_name"] == "cnn_lstm"
    whole = build_frameset(logs, (66, 200), 3)
    pred = predict(model, whole, np.float32(pre["mean"]), np.float32(pre["std"]), progress=False)
    assert m["mse"] == pytest.approx(np.mean((pred - whole.targets) ** 2), rel=1e-5)
    # the policy drives from the same checkpoint, saturated, T=3 buffer
    policy = ModelPolicy.from_checkpoint(out)
    u = [policy(f) for f in logs[0].images[:5]]
    assert all(abs(v) <= config.STEER_LIMIT for v in u) and len(policy.timings_ms) == 5
    with pytest.raises(CheckpointError, match="expected 'cnn'"):
        ModelPolicy.from_checkpoint(out, expect_model="cnn")


def test_policy_feature_cache_equals_offline_predictions(lstm_checkpoint):
    """The policy buffers trunk features (one trunk pass per call) yet predicts what predict() does."""
    out, logs, _ = lstm_checkpoint
    model, ckpt = load_checkpoint(out)
    pre = ckpt["preprocess"]
    policy = ModelPolicy.from_checkpoint(out)
    assert policy.cache_features
    live = np.asarray([policy(f) for f in logs[0].images[:12]])
    fs = build_frameset(logs[:1], (66, 200), 3)
    offline = predict(model, fs, np.float32(pre["mean"]), np.float32(pre["std"]), progress=False)
    offline = np.clip(offline, -config.STEER_LIMIT, config.STEER_LIMIT)
    # live call k (k >= 2) sees frames k-2, k-1, k: offline sample k-2
    np.testing.assert_allclose(live[2:], offline[:10], atol=1e-5)
    assert np.abs(live[2:]).max() > 0      # a model that answers something


def test_cli_evaluate_and_bad_input(lstm_checkpoint, tmp_path, capsys):
    out, logs, _ = lstm_checkpoint
    from lib.data import DriveLogWriter

    bag = tmp_path / "bag"
    with DriveLogWriter(bag, fmt="sqlite3") as w:
        for log in logs:
            for i, (img, stamp) in enumerate(zip(log.images, log.stamps_ns)):
                w.write_image(log.camera[i], int(stamp) + 1_000_000, img)
        for i, (stamp, steer) in enumerate(zip(logs[0].stamps_ns, logs[0].steering)):
            w.write_steering(int(stamp), float(steer), 0.6)
    assert main(["evaluate", "--model", str(out), "--data", str(bag), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert {"mse", "rmse_deg", "within_5deg", "n"} <= set(m) and m["n"] == 2 * 38
    assert main(["evaluate", "--model", str(out), "--data", str(bag), "--camera", "right"]) == 0
    assert "n=38" in capsys.readouterr().out
    # train from the command line: flags reach the model cfg
    node = tmp_path / "node.pt"
    assert main(["train", "--model", "cnn_node", "--mode", "b", "--solver", "euler", "--data",
                 str(bag), "--out", str(node), "--profile", "smoke", "--epochs", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "best epoch 1/1" in text and "within 5 deg" in text and str(node) in text
    cfg = load_checkpoint(node, expect_model="cnn_node")[1]["model_cfg"]
    assert cfg["mode"] == "b" and cfg["method"] == "euler"
    assert cfg["input_hw"] == list(config.PROFILES["smoke"].seq_input)  # mode b: one frame per step
    # bad input: one line on stderr, exit code 2
    assert main(["evaluate", "--model", str(out), "--data", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope: no such bag or folder" in err[0]
    (tmp_path / "bad.pt").write_bytes(b"\x00" * 100)
    assert main(["evaluate", "--model", str(tmp_path / "bad.pt"), "--data", str(bag)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.pt: corrupt" in err[0]
    assert main(["train", "--model", "cnn_lstm", "--data", str(tmp_path / "nope"), "--out",
                 str(tmp_path / "x.pt"), "--profile", "smoke"]) == 2
    assert "nope: no such bag or folder" in capsys.readouterr().err
    assert main(["train", "--model", "cnn", "--variant", "stacked", "--data", str(bag), "--out",
                 str(tmp_path / "x.pt")]) == 2
    assert "--variant applies to cnn_lstm only" in capsys.readouterr().err


def test_real_reference_points(real_root):
    """The README's reference figures on the real test folder, and live = offline on real frames."""
    from lib.data import read_real_folder

    train = [read_real_folder(real_root / d) for d in config.REAL_TRAIN_DIRS]
    test = read_real_folder(real_root / config.REAL_TEST_DIR)
    tr, te = build_frameset(train, (8, 8)), build_frameset(test, (8, 8))
    assert constant_baseline(tr, te)["mse"] == pytest.approx(config.REAL_CONSTANT_MSE, abs=5e-5)
    assert previous_label_baseline(te)["mse"] == pytest.approx(config.REAL_PREVIOUS_LABEL_MSE, abs=5e-5)
    fs = build_frameset(test.select(np.arange(5)), (66, 200))
    mean, std = zscore_stats(fs)
    policy = ModelPolicy(Recorder(1), {"input_hw": (66, 200), "mean": mean, "std": std, "seq_len": 1})
    for k in range(5):
        assert torch.equal(policy.preprocess(test.images[k]), TorchFrames(fs, mean, std)[k][0][0])


def test_policy_drives_the_simulator(lstm_checkpoint):
    out, _, _ = lstm_checkpoint
    policy = ModelPolicy.from_checkpoint(out, lens="right")
    res = world.run_closed_loop(policy, track="paper", laps=1, max_time_s=1.0)
    assert len(policy.timings_ms) == res.summary["frames"] > 0
    assert np.all(np.abs(res.trace["steer_cmd"]) <= config.STEER_LIMIT + 1e-9)
