"""lib.models.layer_table(_for): one row per shown layer, in call order."""
from __future__ import annotations

import torch

from lib.models import build_model, count_params, layer_table, layer_table_for


def _rows(table):
    return {r["layer"]: r for r in table}


def test_cnn_lstm_table():
    table = layer_table_for("cnn_lstm", seq_len=3)
    model = build_model("cnn_lstm", seq_len=3)
    total = table[-1]
    assert total == {"layer": "total", "type": "", "output_shape": "1",
                     "params": count_params(model), "calls": ""}
    assert total["params"] == 281459
    rows = _rows(table)
    trunk = [r for r in table if r["layer"].startswith("trunk.")]
    assert [r["type"] for r in trunk] == ["Conv2d"] * 5 + ["Dropout", "Linear", "Linear"]
    # the shared trunk runs once on the B*T = 3 frames batched together
    assert all(r["calls"] == 1 and r["output_shape"].startswith("3x") for r in trunk)
    assert rows["trunk.conv.0"]["output_shape"] == "3x24x31x98"
    assert rows["trunk.fc.3"]["output_shape"] == "3x50"
    assert rows["lstm"] == {"layer": "lstm", "type": "LSTM", "output_shape": "1x3x64",
                            "params": 29696, "calls": 1}
    assert rows["fc"]["output_shape"] == "1x1"
    assert [r["layer"] for r in table][-3:] == ["lstm", "fc", "total"]
    assert sum(r["params"] for r in table[:-1]) == total["params"]


def test_cnn_node_ode_block_is_one_row():
    for mode, ode_calls in (("a", 1), ("b", 2)):
        table = layer_table_for("cnn_node", method="rk4", mode=mode)
        rows = _rows(table)
        assert rows["ode"]["type"] == "ODEBlock"
        assert rows["ode"]["params"] == 20250
        assert rows["ode"]["calls"] == ode_calls  # mode (b): once between consecutive frames
        assert rows["ode"]["output_shape"] == "1x50"
        assert not any(r["layer"].startswith("ode.") for r in table)
        assert table[-1]["params"] == count_params(build_model("cnn_node", method="rk4", mode=mode))
        assert table[-1]["output_shape"] == "1"
        if mode == "b":
            assert rows["cell"]["calls"] == 3 and rows["cell"]["output_shape"] == "1x50"


def test_cnn_blocks_are_rows_and_train_mode_is_restored():
    model = build_model("cnn", input_hw=[64, 64])
    model.train()
    model.layer1[0].bn1.eval()  # a mixed state comes back as it was
    table = layer_table(model, torch.zeros(1, 1, 3, 64, 64))
    assert model.training and model.head.training and not model.layer1[0].bn1.training
    types = [r["type"] for r in table]
    assert types.count("BasicBlock") == 8 and "BatchNorm2d" not in types
    assert not any(r["layer"].startswith("layer1.0.") for r in table)
    rows = _rows(table)
    assert rows["layer4.1"]["output_shape"] == "1x512x2x2"
    assert rows["avgpool"]["output_shape"] == "1x512x1x1"
    assert table[-1]["params"] == count_params(model) == 11252545
    assert table[-1]["output_shape"] == "1"
    assert table == layer_table(model, torch.zeros(1, 1, 3, 64, 64))  # deterministic
    model.eval()
    layer_table(model, torch.zeros(1, 1, 3, 64, 64))
    assert not model.training
