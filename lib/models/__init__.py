"""The three steering models of the paper, built by name from a JSON-able cfg.

``build_model(name, **cfg)`` with ``name`` in :data:`MODEL_NAMES`:

- ``"cnn"``: :class:`~lib.models.resnet.ResNet18Regressor` (cfg ``input_hw``, ``pretrained``);
- ``"cnn_lstm"``: :class:`~lib.models.pilotnet.CNNLSTM` (``input_hw``, ``seq_len``,
  ``variant`` = "sequence" | "stacked", ``trunk``);
- ``"cnn_node"``: :class:`~lib.models.pilotnet.CNNNODE` (``input_hw``, ``seq_len``, ``mode`` =
  "a" | "b", ``a_input``, ``method`` = "euler" | "rk4", ``step_size``, ``ode_time``, ``trunk``).

Every model maps x (B, T, 3, H, W) float32 z-scored BGR frames (T = ``model.seq_len``,
(H, W) = ``model.input_hw``) to (B,) float32 steering in rad, and has ``model.cfg`` (the
keyword arguments that rebuild it: ``build_model(name, **model.cfg)``), ``model.init``
("scratch" | "imagenet:<path>") and ``model.describe()``. :func:`layer_table_for` tabulates a
model's layers (see :func:`~lib.models.base.layer_table`).
"""
from __future__ import annotations

from lib.errors import ConfigError
import torch

from lib.models.base import SteeringModel, count_flops, count_params, layer_table
from lib.models.pilotnet import CNNLSTM, CNNNODE
from lib.models.resnet import ResNet18Regressor, load_imagenet_weights

MODEL_NAMES = ("cnn", "cnn_lstm", "cnn_node")
"""Names accepted by :func:`build_model`."""
_CLASSES = {"cnn": ResNet18Regressor, "cnn_lstm": CNNLSTM, "cnn_node": CNNNODE}


def build_model(name: str, **cfg) -> SteeringModel:
    """The model called ``name`` built from keyword arguments ``cfg``; ConfigError on a bad name or cfg."""
    if name not in _CLASSES:
        raise ConfigError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    try:
        return _CLASSES[name](**cfg)
    except TypeError as exc:  # an unknown or missing keyword
        raise ConfigError(f"model {name}: bad cfg {cfg}: {exc}") from None


def layer_table_for(name: str, **cfg) -> list[dict]:
    """:func:`~lib.models.base.layer_table` of ``build_model(name, **cfg)`` on a zero input.

    The input is ``torch.zeros(1, model.seq_len, 3, H, W)`` with ``(H, W) = model.input_hw``;
    the weights are the freshly initialised ones (the table does not depend on them).
    """
    model = build_model(name, **cfg)
    h, w = model.input_hw
    return layer_table(model, torch.zeros(1, model.seq_len, 3, h, w))


__all__ = ["MODEL_NAMES", "build_model", "count_flops", "count_params", "layer_table",
           "layer_table_for", "SteeringModel",
           "ResNet18Regressor", "CNNLSTM", "CNNNODE", "load_imagenet_weights"]
