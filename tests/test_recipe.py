"""Issue 14's recipe levers: LR schedules, AdamW, early stopping, per-epoch augmentation and
exact resume with them, the split by time."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from helpers import make_log
from lib import config
from lib.data.dataset import TorchFrames, build_frameset
from lib.data.photometric import Photometric
from lib.errors import ConfigError, DataError
from lib.learning import levers
from lib.models.checkpoint import safe_load

HW = (8, 10)


def test_schedules_follow_their_curves():
    total = 101
    assert all(levers.lr_at("constant", 1e-3, s, total) == 1e-3 for s in range(total))
    cos = [levers.lr_at("cosine", 1e-3, s, total) for s in range(total)]
    assert cos[0] == pytest.approx(1e-3) and cos[-1] == pytest.approx(1e-6)
    assert cos[50] == pytest.approx((1e-3 + 1e-6) / 2) and all(np.diff(cos) <= 0)
    one = [levers.lr_at("onecycle", 1e-3, s, total) for s in range(total)]
    peak = int(np.argmax(one))
    assert one[0] == pytest.approx(1e-3 / 25) and one[peak] == pytest.approx(1e-3)
    assert peak == 30 and one[-1] == pytest.approx(1e-6)
    with pytest.raises(ConfigError, match="choose one of"):
        levers.lr_at("steps", 1e-3, 0, 10)


def _sets(augment=False, n=40):
    fs = build_frameset(make_log(n=n, h=HW[0], w=HW[1]), HW, seq_len=2, augment=augment)
    train, val = levers.split_by_time(fs)
    mean, std = np.full(3, 127, np.float32), np.full(3, 70, np.float32)
    return TorchFrames(train, mean, std, seed=0), TorchFrames(val, mean, std)


class Net(torch.nn.Module):
    seq_len = 2

    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(2 * 3 * HW[0] * HW[1], 1)

    def forward(self, x):
        return self.lin(x.flatten(1)).reshape(-1)


META = {"model_name": "tiny", "model_cfg": {}, "preprocess": {"input_hw": list(HW), "seq_len": 2,
                                                              "mean": [0.0] * 3, "std": [1.0] * 3}}


def _train(out, epochs, augment=False, **kw):
    from lib.learning.train import train_model

    config.seed_everything(0)
    train, val = _sets(augment)
    return train_model(Net(), train, val, epochs=epochs, batch_size=8, lr=1e-2, seed=0, out=out,
                       progress=False, meta=META, **kw)


def test_split_by_time_keeps_the_last_15_percent_apart():
    fs = build_frameset(make_log(n=40, cameras=("left", "right"), h=8, w=8), (8, 8), seq_len=3)
    train, val = levers.split_by_time(fs)
    t_last = fs.stamps_ns[train.index].max()
    v_first = fs.stamps_ns[val.index].min()
    assert t_last < v_first   # every training frame precedes every validation frame
    # cut at frame 33.15 of 0..39: val windows start at 34..37, train windows end at 2..33
    assert len(val) == 2 * 4 and len(train) == 2 * 32


def test_lr_follows_the_schedule_and_resume_is_exact(tmp_path, monkeypatch):
    seen = []
    real_epoch = __import__("lib.learning.train", fromlist=["_train_epoch"])._train_epoch

    def spy(model, loader, optimizer, progress, desc, lr_of=None):
        seen.extend(lr_of(i) for i in range(len(loader)))
        return real_epoch(model, loader, optimizer, progress, desc, lr_of)

    monkeypatch.setattr("lib.learning.train._train_epoch", spy)
    whole = _train(tmp_path / "w.pt", 3, augment=True, schedule="cosine", weight_decay=0.1)
    steps = len(seen) // 3
    assert seen == [levers.lr_at("cosine", 1e-2, s, 3 * steps) for s in range(3 * steps)]
    # an interrupted run (2 of 3 epochs saved) resumes bit for bit, augmentation draws included
    part = tmp_path / "p.pt"
    _train(part, 3, augment=True, schedule="cosine", weight_decay=0.1)
    state = safe_load(part.with_suffix(".last.pt"))
    a = safe_load(tmp_path / "w.last.pt")["model"]
    assert all(torch.equal(a[k], state["model"][k]) for k in a)
    assert isinstance(_opt_of(tmp_path / "w.last.pt"), dict)
    first = _train(tmp_path / "r.pt", 2, augment=True, schedule="cosine", weight_decay=0.1)
    assert first.history[-1]["epoch"] == 2
    # epochs differ -> another schedule: the state is not continued (fingerprint has epochs)
    again = _train(tmp_path / "r.pt", 3, augment=True, schedule="cosine", weight_decay=0.1)
    assert again.resumed_from == 0
    hist = lambda r: [(h["train_loss"], h["val_loss"]) for h in r.history]  # noqa: E731
    assert hist(again) == hist(whole)


def _opt_of(path):
    return safe_load(path)["optimizer"]


def test_constant_schedule_resumes_bit_for_bit_with_augmentation(tmp_path):
    _train(tmp_path / "a.pt", 1, augment=Photometric((0, 40, -40), 5.0, 0.2, 0.1))
    resumed = _train(tmp_path / "a.pt", 3, augment=Photometric((0, 40, -40), 5.0, 0.2, 0.1))
    whole = _train(tmp_path / "b.pt", 3, augment=Photometric((0, 40, -40), 5.0, 0.2, 0.1))
    assert resumed.resumed_from == 1
    a, b = safe_load(tmp_path / "a.last.pt")["model"], safe_load(tmp_path / "b.last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in b)
    plain = _train(tmp_path / "c.pt", 3)
    assert plain.history[-1]["train_loss"] != whole.history[-1]["train_loss"]  # augmentation acts


def test_adamw_and_early_stopping(tmp_path):
    from lib.learning.train import train_model

    assert isinstance(levers.make_optimizer(Net().parameters(), 1e-3, 0.1), torch.optim.AdamW)
    assert type(levers.make_optimizer(Net().parameters(), 1e-3)) is torch.optim.Adam
    config.seed_everything(0)
    train, val = _sets()
    res = train_model(Net(), train, val, epochs=40, batch_size=8, lr=0.3, seed=0,
                      out=tmp_path / "e.pt", progress=False, meta=META, patience=2)
    n = len(res.history)
    assert n < 40 and n - res.best_epoch == 2   # stopped 2 epochs after the best one
    again = train_model(Net(), train, val, epochs=40, batch_size=8, lr=0.3, seed=0,
                        out=tmp_path / "e.pt", progress=False, meta=META, patience=2)
    assert again.epochs_run == [] and len(again.history) == n  # a resumed stop stays stopped
    assert math.isfinite(res.best_val_loss)


def test_photometric_keeps_identity_and_jitters():
    fs = build_frameset(make_log(n=6, h=8, w=8), (8, 8), seq_len=1)
    mean, std = np.zeros(3, np.float32), np.ones(3, np.float32)
    ident = TorchFrames(fs, mean, std, Photometric((0,)), seed=0)
    ident.set_epoch(1)
    assert np.array_equal(ident.batch([0])[0, 0], np.moveaxis(fs.frames[0], -1, 0).astype(np.float32))
    jit = TorchFrames(fs, mean, std, Photometric((0,), 0.0, 0.5, 0.0), seed=0)
    jit.set_epoch(1)
    x = jit.batch(np.arange(6))
    assert x.min() >= 0 and x.max() <= 255 and not np.array_equal(x, ident.batch(np.arange(6)))
    jit.set_epoch(2)
    assert not np.array_equal(x, jit.batch(np.arange(6)))  # drawn anew each epoch


def test_seed_rows_mean_and_spread(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from lib.study import protocol, zoo

    p = config.PROFILES["smoke"]
    assert zoo.checkpoint_path("cnn_lstm_real", p, 0) == zoo.checkpoint_path("cnn_lstm_real", p)
    assert zoo.checkpoint_path("cnn_lstm_real", p, 2).name == "cnn_lstm_real-seed2.pt"
    calls = []
    monkeypatch.setattr(zoo, "ensure", lambda key, profile, root, progress, seed: calls.append(
        (key, seed)) or SimpleNamespace(history=[{"seconds": 10.0}]))
    scores = {0: 1e-3, 1: 2e-3, 2: 3e-3}

    true = np.array([0.0, 0.1, -0.1, 0.2])
    errors = {0: np.array([0.1, -0.1, 0.0, 0.05]), 1: np.array([-0.1, 0.1, 0.0, 0.05]),
              2: np.array([0.0, 0.0, 0.3, 0.05])}

    def fake_eval(path, data, key, camera, cap):
        seed = int(path.stem.split("seed")[-1]) if "seed" in path.stem else 0
        return {"mse": scores[seed] * (2 if key == "crossday" else 1), "within_5deg": 90.0,
                "pred": true + errors[seed], "true": true}

    monkeypatch.setattr(protocol, "evaluate_cached", fake_eval)
    rows = protocol.seed_rows({"CNN-LSTM": "cnn_lstm_real"}, tmp_path, p, seeds=(0, 1, 2))
    assert calls == [("cnn_lstm_real", s) for s in (0, 1, 2)]
    r = rows[0]
    assert r["mse_rad2 (mean)"] == pytest.approx(2e-3) and r["mse_rad2 (std)"] == pytest.approx(1e-3)
    assert r["october/test (mean)"] == pytest.approx(2.0) and r["train_s (all seeds)"] == 30.0
    # the ensemble averages the seeds' predictions: errors 0, 0, 0.1, 0.05 rad
    assert r["mse_rad2 (seed ensemble)"] == pytest.approx((0.1 ** 2 + 0.05 ** 2) / 4)
    assert r["within_5deg_% (seed ensemble)"] == pytest.approx(75.0)
    true_short = true[:3]
    monkeypatch.setattr(protocol, "evaluate_cached", lambda path, data, key, camera, cap: {
        **fake_eval(path, data, key, camera, cap),
        **({"true": true_short, "pred": true_short} if "seed2" in path.stem else {})})
    with pytest.raises(DataError, match="seed2.pt: its test samples differ from seed 0's"):
        protocol.seed_rows({"CNN-LSTM": "cnn_lstm_real"}, tmp_path, p, seeds=(0, 1, 2))


def test_zscored_labels_fold_back_into_label_units(tmp_path):
    """The z-score lever trains the output layer on (y - mu) / sigma and saves a plain model whose
    outputs are in rad: the saved layer equals the wrapped one's folded scale."""
    from lib.learning.evaluate import predict_loader

    net = Net()
    levers.zscore_output(net, 0.05, 0.2)
    assert isinstance(net.lin, levers.LabelUnits)
    x = torch.randn(4, 2, 3, *HW)
    wrapped = net(x)
    levers.fold_output(net)
    assert isinstance(net.lin, torch.nn.Linear) and torch.allclose(net(x), wrapped, atol=1e-6)
    with pytest.raises(ConfigError, match="one output layer"):
        levers.fold_output(net)     # nothing wrapped any more
    res = _train(tmp_path / "z.pt", 3, label_norm=(0.05, 0.2))
    state = safe_load(tmp_path / "z.pt")["state_dict"]
    assert set(state) == {"lin.weight", "lin.bias"}      # the model's own layout, folded
    assert isinstance(res.model.lin, torch.nn.Linear)
    train, val = _sets()
    pred, true = predict_loader(res.model, torch.utils.data.DataLoader(val, batch_size=8))
    assert float(np.mean((pred - true.reshape(-1)) ** 2)) == pytest.approx(res.best_val_loss, rel=1e-5)
    plain = _train(tmp_path / "p.pt", 3)
    assert plain.history[-1]["train_loss"] != res.history[-1]["train_loss"]   # the lever acts
    # a z-scored run is another run: its fingerprint holds (mu, sigma), so it does not resume a plain one
    again = _train(tmp_path / "p.pt", 4, label_norm=(0.05, 0.2))
    assert again.resumed_from == 0


def test_fit_warm_start_loads_the_weights_and_names_them(tmp_path):
    from helpers import make_wide_log
    from lib.errors import CheckpointError
    from lib.learning.train import fit
    from lib.models.checkpoint import read_checkpoint

    logs = [make_wide_log(30, "left", "a", seed=1), make_wide_log(30, "right", "a", seed=2)]
    kw = dict(batch_size=16, progress=False, epochs=1)
    src = fit("cnn_node", {}, logs, "smoke", tmp_path / "src.pt", **kw)
    warm = fit("cnn_node", {}, logs, "smoke", tmp_path / "warm.pt", warm_start=src.checkpoint, **kw)
    cold = fit("cnn_node", {}, logs, "smoke", tmp_path / "cold.pt", **kw)
    ck = read_checkpoint(tmp_path / "warm.pt", "cnn_node")
    assert ck["init"].startswith("warm start: src.pt sha1 ")
    assert warm.history[0]["train_loss"] < cold.history[0]["train_loss"]  # starts where src ended
    with pytest.raises(CheckpointError, match="warm start needs the configuration"):
        fit("cnn_node", {"method": "euler"}, logs, "smoke", tmp_path / "x.pt",
            warm_start=src.checkpoint, **kw)
    # the smoke profile trains on z-scored labels (cold); the paper's loss on radians (rad) saves
    # the same layout
    rad = fit("cnn_node", {}, logs, "smoke", tmp_path / "rad.pt", label_zscore=False, **kw)
    assert read_checkpoint(tmp_path / "rad.pt", "cnn_node")["state_dict"].keys() == \
        read_checkpoint(tmp_path / "cold.pt", "cnn_node")["state_dict"].keys()
    assert rad.history[0]["train_loss"] != cold.history[0]["train_loss"]


def test_study_warm_start_uses_the_zoo_model_of_the_base_profile(tmp_path, monkeypatch):
    """The sim-pretrained start is the notebooks' own checkpoint: trained with the base profile's
    threads, whatever --threads the study runs with (another thread count is another model)."""
    from types import SimpleNamespace

    from lib.study import recipe_study, zoo

    base = config.PROFILES["smoke"]
    seen = {}
    monkeypatch.setattr(zoo, "ensure", lambda key, profile, progress: seen.update(key=key, profile=profile)
                        or SimpleNamespace(checkpoint=tmp_path / "sim.pt"))

    def fake_fit(model, cfg, data, profile, out, **kw):
        seen.update(threads=profile.threads, warm=kw["warm_start"])
        return SimpleNamespace(best_val_loss=1e-3, val_metrics={"within_5deg": 90.0}, best_epoch=1,
                               history=[{"seconds": 1.0}], checkpoint=out)

    monkeypatch.setattr(recipe_study, "fit", fake_fit)
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    row = recipe_study.run_variant("cnn_lstm", "sim_pretrain", tmp_path, base, threads=1)
    assert seen["key"] == "cnn_lstm_sim" and seen["profile"] is base and base.threads == 2
    assert seen["threads"] == 1 and seen["warm"] == tmp_path / "sim.pt"   # the study's own run: 1 thread
    assert row["changes"] == {"warm_start": "cnn_lstm_sim"}
