"""lib.models.export: TorchScript export of every model matches eager mode; ONNX says why it cannot."""
from __future__ import annotations

import importlib.util

import pytest
import torch

from lib import config
from lib.errors import CheckpointError, ConfigError
from lib.models import build_model
from lib.models.export import check_export, export_onnx, export_torchscript, load_torchscript

CASES = [
    ("cnn", {"input_hw": [32, 32]}),
    ("cnn_lstm", {"input_hw": [64, 64]}),
    ("cnn_lstm", {"input_hw": [24, 64], "variant": "stacked"}),
    ("cnn_node", {"input_hw": [24, 64], "mode": "a", "method": "euler"}),
    ("cnn_node", {"input_hw": [24, 64], "mode": "a", "method": "rk4"}),
    ("cnn_node", {"input_hw": [64, 64], "mode": "b", "method": "rk4", "step_size": 0.02}),
]


def example(model, batch=2, seed=0):
    """Random input (batch, T, 3, H, W) for ``model``."""
    g = config.torch_generator(seed, "test_export")
    return torch.randn(batch, model.seq_len, 3, *model.input_hw, generator=g)


@pytest.mark.parametrize("name, cfg", CASES)
def test_torchscript_matches_eager(tmp_path, name, cfg):
    torch.manual_seed(0)
    model = build_model(name, **cfg).train()
    x = example(model)
    path = export_torchscript(model, x, tmp_path / "sub" / f"{name}.pt")
    assert path.is_file() and not list(path.parent.glob(".*tmp"))
    assert model.training  # the caller's mode is restored
    assert check_export(model, path, x, atol=1e-5) <= 1e-5
    module, meta = load_torchscript(path)
    assert meta["name"] == name and meta["cfg"] == model.cfg and meta["seq_len"] == model.seq_len
    other = example(model, batch=3, seed=1)  # another batch size and other values
    assert check_export(model, module, other, atol=1e-5) <= 1e-5


def test_check_export_notices_a_different_model(tmp_path):
    torch.manual_seed(0)
    model = build_model("cnn_lstm", input_hw=[64, 64])
    x = example(model)
    path = export_torchscript(model, x, tmp_path / "m.pt")
    with torch.no_grad():
        model.fc.bias += 0.1
    with pytest.raises(CheckpointError, match="differs from the eager model"):
        check_export(model, path, x)


def test_load_torchscript_refuses_junk(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"nope")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_torchscript(junk)
    with pytest.raises(CheckpointError, match="no such"):
        load_torchscript(tmp_path / "missing.pt")


@pytest.mark.skipif(importlib.util.find_spec("onnx") is not None, reason="onnx is installed here")
def test_onnx_reports_why_it_is_unavailable(tmp_path):
    model = build_model("cnn_lstm", input_hw=[64, 64])
    with pytest.raises(ConfigError, match="ONNX not available here because"):
        export_onnx(model, example(model), tmp_path / "m.onnx")
    assert not list(tmp_path.iterdir())
