"""lib.learning.train: the loss falls, resume continues bit for bit, same seed -> same weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import TensorDataset

from helpers import HW, TinyNet, make_wide_log
from lib import config
from lib.learning.train import last_state_path, plot_history, train_model
from lib.models.checkpoint import read_checkpoint, safe_load
from lib.errors import CheckpointError

def tiny_data(n: int = 96, seq_len: int = 2, seed: int = 0):
    """A learnable set: noisy flat frames; the label is a linear function of their colours (rad)."""
    g = torch.Generator().manual_seed(seed)
    c = torch.rand(n, seq_len, 3, generator=g) * 2 - 1
    x = c[..., None, None] + 0.1 * torch.randn(n, seq_len, 3, *HW, generator=g)
    y = 0.2 * c[:, -1, 0] - 0.1 * c[:, 0, 2]
    return TensorDataset(x[: n * 3 // 4], y[: n * 3 // 4]), TensorDataset(x[n * 3 // 4:], y[n * 3 // 4:])


META = {"model_name": "tiny", "model_cfg": {"seq_len": 2},
        "preprocess": {"input_hw": list(HW), "mean": [0.0] * 3, "std": [1.0] * 3, "seq_len": 2}}


def run(out, epochs, seed=0, lr=1e-2, **kw):
    """Build TinyNet from ``seed`` and train it on tiny_data into ``out``."""
    config.seed_everything(seed)
    model = TinyNet()
    train, val = tiny_data()
    return train_model(model, train, val, epochs=epochs, batch_size=16, lr=lr, seed=seed, out=out,
                       progress=False, meta=META, **kw)


def losses(history):
    return [(h["epoch"], h["train_loss"], h["val_loss"]) for h in history]


def test_loss_falls_and_checkpoint_written(tmp_path):
    res = run(tmp_path / "m.pt", epochs=8)
    hist = res.history
    assert [h["epoch"] for h in hist] == list(range(1, 9))
    assert hist[-1]["train_loss"] < 0.5 * hist[0]["train_loss"]
    assert res.best_val_loss < 0.5 * hist[0]["val_loss"]
    assert res.best_val_loss == min(h["val_loss"] for h in hist)
    assert res.val_metrics["mse"] == res.best_val_loss and res.val_metrics["n"] == 24
    ckpt = read_checkpoint(tmp_path / "m.pt")
    assert ckpt["metrics"]["best_epoch"] == res.best_epoch
    assert len(ckpt["history"]) == 8  # the final checkpoint carries the whole history
    # the returned model holds the best weights, which are the ones in the checkpoint
    for k, v in res.model.state_dict().items():
        assert torch.equal(v, ckpt["state_dict"][k])
    assert not res.model.training
    assert all(h["seconds"] > 0 for h in hist)
    assert not list(tmp_path.glob(".*tmp"))  # no temporary files left behind


def test_resume_continues_and_equals_uninterrupted(tmp_path):
    a, b = tmp_path / "a" / "m.pt", tmp_path / "b" / "m.pt"
    first = run(a, epochs=2)
    assert first.epochs_run == [1, 2] and first.resumed_from == 0
    second = run(a, epochs=4)  # a fresh model object: its weights come from the saved state
    assert second.epochs_run == [3, 4] and second.resumed_from == 2
    whole = run(b, epochs=4)
    assert losses(second.history) == losses(whole.history)
    sa, sb = safe_load(last_state_path(a)), safe_load(last_state_path(b))
    assert sa["epoch"] == sb["epoch"] == 4
    for k in sb["model"]:
        assert torch.equal(sa["model"][k], sb["model"][k]), k
    ca, cb = read_checkpoint(a), read_checkpoint(b)
    for k in cb["state_dict"]:
        assert torch.equal(ca["state_dict"][k], cb["state_dict"][k]), k
    # asking again for 4 epochs trains nothing and returns the same best model
    again = run(a, epochs=4)
    assert again.epochs_run == [] and again.best_epoch == whole.best_epoch
    for k, v in whole.model.state_dict().items():
        assert torch.equal(again.model.state_dict()[k], v)


def test_other_config_or_no_resume_starts_afresh(tmp_path, capsys):
    out = tmp_path / "m.pt"
    run(out, epochs=2)
    other = run(out, epochs=3, lr=5e-3)
    assert other.resumed_from == 0 and other.epochs_run == [1, 2, 3]
    assert "differs in lr" in capsys.readouterr().out
    fresh = run(out, epochs=3, lr=5e-3, resume=False)
    assert fresh.resumed_from == 0 and losses(fresh.history) == losses(other.history)


def test_corrupt_state_refused_unless_fresh(tmp_path):
    out = tmp_path / "m.pt"
    run(out, epochs=1)
    data = last_state_path(out).read_bytes()
    last_state_path(out).write_bytes(data[: len(data) // 3])
    with pytest.raises(CheckpointError, match=r"m\.last\.pt: corrupt.*resume=False"):
        run(out, epochs=2)
    assert run(out, epochs=2, resume=False).epochs_run == [1, 2]


def test_same_seed_same_weights_other_seed_differs(tmp_path):
    r1 = run(tmp_path / "1.pt", epochs=2, seed=3)
    r2 = run(tmp_path / "2.pt", epochs=2, seed=3)
    r3 = run(tmp_path / "3.pt", epochs=2, seed=4)
    s1, s2, s3 = (r.model.state_dict() for r in (r1, r2, r3))
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    assert not all(torch.equal(s1[k], s3[k]) for k in s1)


def test_plot_history(tmp_path):
    res = run(tmp_path / "m.pt", epochs=2)
    fig = plot_history(res.history)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "epoch" and "rad" in ax.get_ylabel()
    assert len(ax.lines) == 2 and list(ax.lines[0].get_xdata()) == [1, 2]


def synthetic_logs():
    """Two short synthetic 640x360 logs (left and right lens), as in the evaluation tests."""
    return [make_wide_log(30, "left", "a", seed=1), make_wide_log(30, "right", "a", seed=2)]


def test_training_split_augments_train_only():
    from lib.models import build_model
    from lib.learning.train import training_split

    model = build_model("cnn", input_hw=[32, 32])
    train, val, text = training_split(synthetic_logs(), model, augment=True, seed=0)
    d = config.BRIGHTNESS_DELTA
    assert train.photometric.shifts == (0, d, -d) and val.photometric is None
    assert set(np.unique(train.shift)) == {0} and set(np.unique(val.shift)) == {0}
    assert not set(val.index[:, -1]) & set(train.index[:, -1])
    assert len(val) == round(0.15 * 60) and len(train) == 60 - len(val)  # drawn per epoch, not x3
    assert "brightness x3" in text and f"{len(train)} train / {len(val)} validation" in text


@pytest.mark.parametrize("zscore", [True, False])  # the smoke profile's z-scored labels, and off
def test_fit_real_model_resumes_bit_for_bit(tmp_path, zscore):
    from lib.learning.train import fit

    kw = dict(batch_size=16, progress=False, label_zscore=zscore)
    logs = synthetic_logs()
    cfg = {}  # the smoke profile's input size for a stacked mode (a) model
    fit("cnn_node", cfg, logs, "smoke", tmp_path / "a.pt", epochs=1, **kw)
    resumed = fit("cnn_node", cfg, logs, "smoke", tmp_path / "a.pt", epochs=2, **kw)
    whole = fit("cnn_node", cfg, logs, "smoke", tmp_path / "b.pt", epochs=2, **kw)
    assert resumed.resumed_from == 1 and resumed.epochs_run == [2]
    assert losses(resumed.history) == losses(whole.history)
    a, b = safe_load(tmp_path / "a.last.pt")["model"], safe_load(tmp_path / "b.last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in b)
    ckpt = read_checkpoint(tmp_path / "b.pt", "cnn_node")
    assert ckpt["model_cfg"]["method"] == "rk4" and ckpt["profile"]["name"] == "smoke"
    assert ckpt["model_cfg"]["input_hw"] == list(config.PROFILES["smoke"].stacked_input)
    assert ckpt["preprocess"]["seq_len"] == 3 and len(ckpt["preprocess"]["mean"]) == 3
    assert "seeded split (seed 0)" in ckpt["data_description"]


def test_profile_model_cfg_picks_the_input_size():
    from lib.learning.train import hyperparameters, profile_model_cfg

    p = config.PROFILES["default"]
    assert profile_model_cfg("cnn", None, p) == {"input_hw": [p.cnn_input] * 2, "pretrained": "env"}
    assert profile_model_cfg("cnn_lstm", {}, p)["input_hw"] == list(p.seq_input)
    assert profile_model_cfg("cnn_lstm", {"variant": "stacked"}, p)["input_hw"] == list(p.stacked_input)
    assert profile_model_cfg("cnn_node", {}, p)["input_hw"] == list(p.stacked_input)  # mode a stacks
    assert profile_model_cfg("cnn_node", {"mode": "b"}, p)["input_hw"] == list(p.seq_input)
    assert profile_model_cfg("cnn_lstm", {"input_hw": [10, 20]}, p)["input_hw"] == [10, 20]
    paper = config.PROFILES["paper"]
    levers = {"schedule": "constant", "weight_decay": 0.0, "patience": 0, "label_zscore": False}
    # the CNN's x3 brightness is drawn per epoch: 3 epochs now are one epoch of old
    assert hyperparameters("cnn", paper) == {"epochs": 45, "batch_size": 128, "lr": 1e-3, **levers}
    assert hyperparameters("cnn_node", paper) == {"epochs": 100, "batch_size": 256, "lr": 1e-3,
                                                  **levers}
    # the smoke and default profiles train on z-scored labels; the paper profile, as the paper, not
    assert hyperparameters("cnn_lstm", p)["label_zscore"] is True
    assert hyperparameters("cnn", config.PROFILES["smoke"])["label_zscore"] is True
