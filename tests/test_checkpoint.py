"""lib.models.checkpoint: round trip, weights_only safety, corrupt / foreign / wrong-model files refused."""
from __future__ import annotations

import collections
import pickle
import zipfile

import numpy as np
import pytest
import torch

from lib.models import checkpoint
from lib.models.checkpoint import FORMAT_VERSION, load_checkpoint, read_checkpoint, save_checkpoint
from lib.errors import CheckpointError
from helpers import HW, TinyNet

PRE = {"input_hw": list(HW), "mean": np.float32([0.1, 0.2, 0.3]), "std": np.float32([1, 2, 3]),
       "seq_len": 2}


@pytest.fixture
def tiny_builder(monkeypatch):
    """Let load_checkpoint rebuild the test's TinyNet under the name "tiny"."""
    real = checkpoint._build_model

    def build(name, cfg):
        return TinyNet(**cfg) if name == "tiny" else real(name, cfg)

    monkeypatch.setattr(checkpoint, "_build_model", build)


def save_tiny(path, **kw):
    torch.manual_seed(0)
    model = TinyNet().eval()
    save_checkpoint(path, model, model_name="tiny", model_cfg={"seq_len": 2}, preprocess=PRE,
                    data_description="tiny test set", metrics={"val": {"mse": np.float64(0.5)}},
                    history=[{"epoch": 1, "train_loss": 1.0, "val_loss": 0.5, "seconds": 0.1}],
                    profile={"name": "smoke", "starts": (0.0, 0.5)}, **kw)
    return model


def test_round_trip_same_outputs(tmp_path, tiny_builder):
    path = tmp_path / "m.pt"
    model = save_tiny(path)
    raw = torch.load(path, weights_only=True)  # plain torch can open it safely
    assert raw["format_version"] == FORMAT_VERSION and raw["model_name"] == "tiny"
    loaded, ckpt = load_checkpoint(path, expect_model="tiny")
    assert not loaded.training
    x = torch.randn(5, 2, 3, *HW)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
    pre = ckpt["preprocess"]
    assert pre["mean"] == pytest.approx([0.1, 0.2, 0.3]) and pre["input_hw"] == list(HW)
    assert pre["crop"] == "rows 180:360 -> 224x224" and pre["seq_len"] == 2
    assert ckpt["label_saturation"] == 0.34 and ckpt["init"] == "scratch"
    assert ckpt["profile"]["starts"] == [0.0, 0.5] and ckpt["metrics"]["val"]["mse"] == 0.5
    assert ckpt["history"][0]["epoch"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary file left


def test_unstorable_value_leaves_no_file(tmp_path):
    with pytest.raises(TypeError, match="metrics"):
        save_checkpoint(tmp_path / "m.pt", TinyNet(), model_name="tiny", model_cfg={},
                        preprocess=PRE, metrics={"bad": object()})
    assert list(tmp_path.iterdir()) == []


class Pickled(collections.OrderedDict):
    """An OrderedDict subclass: torch.save pickles it by class reference."""


@pytest.mark.parametrize("payload", [
    {"format": checkpoint.FORMAT, "state_dict": Pickled(w=torch.zeros(1))},
    {"format": checkpoint.FORMAT, "extra": Pickled()},
])
def test_pickle_bearing_file_refused(tmp_path, payload):
    path = tmp_path / "evil.pt"
    torch.save(payload, path)
    refusal = r"(?s)Weights only load failed.*Unsupported global"  # weights_only really refuses it
    with pytest.raises(pickle.UnpicklingError, match=refusal):
        torch.load(path, weights_only=True)
    with pytest.raises(CheckpointError, match=r"evil\.pt.*unsafe/pickled objects.*Pickled"):
        read_checkpoint(path)


def test_corrupt_missing_and_foreign_files_refused(tmp_path, tiny_builder):
    good = tmp_path / "good.pt"
    save_tiny(good)
    data = good.read_bytes()
    cases = {
        "truncated.pt": (data[: len(data) // 2], "corrupt"),
        "cut_tail.pt": (data[:-30], "corrupt"),
        "random.pt": (np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes(), "corrupt"),
        "empty.pt": (b"", "corrupt"),
        "text.pt": (b"hello, not a checkpoint\n", "corrupt"),
    }
    for name, (blob, word) in cases.items():
        (tmp_path / name).write_bytes(blob)
        with pytest.raises(CheckpointError, match=rf"{name}.*{word}"):
            load_checkpoint(tmp_path / name)
    # a valid torch file that is not ours
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"foreign\.pt.*not a racecar-il checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"nowhere\.pt.*no such checkpoint file"):
        load_checkpoint(tmp_path / "nowhere.pt")
    # a newer format version
    raw = torch.load(good, weights_only=True)
    torch.save({**raw, "format_version": FORMAT_VERSION + 1}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match=r"future\.pt.*version"):
        load_checkpoint(tmp_path / "future.pt")
    # weights of another shape
    raw["state_dict"]["head.weight"] = torch.zeros(1, 3)
    torch.save(raw, tmp_path / "shape.pt")
    with pytest.raises(CheckpointError, match=r"shape\.pt.*do not fit"):
        load_checkpoint(tmp_path / "shape.pt")
    assert zipfile.is_zipfile(good)


def test_wrong_or_unknown_model_name_refused(tmp_path, tiny_builder):
    path = tmp_path / "m.pt"
    save_tiny(path)
    with pytest.raises(CheckpointError, match=r"m\.pt.*'tiny'.*expected 'cnn'"):
        load_checkpoint(path, expect_model="cnn")
    raw = torch.load(path, weights_only=True)
    torch.save({**raw, "model_name": "transformer"}, tmp_path / "unknown.pt")
    with pytest.raises(CheckpointError, match=r"unknown\.pt.*unknown model name 'transformer'"):
        load_checkpoint(tmp_path / "unknown.pt")


@pytest.mark.parametrize("name,cfg", [
    ("cnn", {"input_hw": [32, 32]}),
    ("cnn_lstm", {"input_hw": [66, 200], "variant": "stacked", "seq_len": 2}),
    ("cnn_node", {"input_hw": [66, 200], "mode": "b", "method": "euler"}),
])
def test_real_models_round_trip(tmp_path, name, cfg):
    from lib.models import build_model

    torch.manual_seed(0)
    model = build_model(name, **cfg).eval()
    path = tmp_path / f"{name}.pt"
    pre = {"input_hw": list(model.input_hw), "mean": [100.0] * 3, "std": [50.0] * 3,
           "seq_len": model.seq_len}
    save_checkpoint(path, model, model_name=name, model_cfg=model.cfg, preprocess=pre,
                    init=model.init)
    loaded, ckpt = load_checkpoint(path, expect_model=name)
    assert type(loaded) is type(model) and ckpt["model_cfg"] == model.cfg
    x = torch.randn(2, model.seq_len, 3, *model.input_hw)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
    other = "cnn_node" if name != "cnn_node" else "cnn_lstm"
    with pytest.raises(CheckpointError, match=rf"{name}\.pt.*'{name}'.*expected '{other}'"):
        load_checkpoint(path, expect_model=other)
