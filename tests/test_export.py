"""lib.models.export: TorchScript and ONNX exports of every model match eager mode."""
from __future__ import annotations

import pytest
import torch

from lib import config
from lib.errors import CheckpointError
from lib.models import build_model
from lib.models.export import (check_export, check_onnx, export_onnx, export_torchscript,
                               load_torchscript, onnx_session)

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


@pytest.mark.parametrize("name, cfg", CASES)
def test_onnx_matches_eager(tmp_path, name, cfg):
    torch.manual_seed(0)
    model = build_model(name, **cfg)
    x = example(model)
    path = export_onnx(model, x, tmp_path / f"{name}.onnx")
    assert path.is_file() and not list(tmp_path.glob(".*tmp"))
    assert check_onnx(model, path, x, atol=1e-5) <= 1e-5
    assert check_onnx(model, path, example(model, batch=3, seed=1), atol=1e-5) <= 1e-5  # any batch


def test_check_onnx_notices_a_different_model_and_refuses_junk(tmp_path):
    torch.manual_seed(0)
    model = build_model("cnn_node", input_hw=[24, 64], method="rk4")
    x = example(model)
    path = export_onnx(model, x, tmp_path / "m.onnx")
    with torch.no_grad():
        model.head[-1].bias += 0.1
    with pytest.raises(CheckpointError, match="differs from the eager model"):
        check_onnx(model, path, x)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"nope")
    with pytest.raises(CheckpointError, match="junk.onnx"):
        onnx_session(junk)
