"""What every steering model shares: input checks, rebuild cfg, parameter and FLOP counts, layer table."""
from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from lib.errors import ConfigError, DataError


def count_params(module: nn.Module) -> int:
    """Number of parameters (trainable or not) of ``module``."""
    return sum(p.numel() for p in module.parameters())


def hw_pair(value, what: str) -> tuple[int, int]:
    """``value`` as an ``(H, W)`` pair of positive ints (a JSON list is fine); ConfigError otherwise."""
    try:
        h, w = (int(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what}: expected (height, width), got {value!r}") from None
    if h < 1 or w < 1:
        raise ConfigError(f"{what}: sizes must be positive, got {value!r}")
    return h, w


def choice(value, options: tuple, what: str):
    """``value`` if it is one of ``options``; ConfigError naming them otherwise."""
    if value not in options:
        raise ConfigError(f"{what}={value!r}: choose one of {', '.join(map(repr, options))}")
    return value


class SteeringModel(nn.Module):
    """Base of the three models: ``x (B, T, 3, H, W)`` float32 -> steering ``(B,)`` float32 rad.

    Subclasses set ``name`` (one of ``lib.models.MODEL_NAMES``), ``seq_len`` (T), ``input_hw``
    (H, W of one frame), ``cfg`` (JSON-able keyword arguments that rebuild the architecture with
    ``build_model(name, **cfg)``), ``init`` (how the weights were initialised) and ``_arch()``
    (the architecture in words). ``frame_features`` says whether the model offers
    ``encode(frames (B, 3, H, W)) -> (B, 50)`` and ``forward_features(feats (B, T, 50)) -> (B,)``,
    so a live policy can cache the trunk features of earlier frames.
    """

    name: str = ""
    frame_features: bool = False

    def __init__(self):
        super().__init__()
        self.seq_len = 1
        self.input_hw = (1, 1)
        self.cfg: dict = {}
        self.init = "scratch"

    def check_input(self, x: torch.Tensor) -> None:
        """Raise DataError unless ``x`` has shape ``(B, seq_len, 3, H, W)`` with (H, W) = input_hw."""
        h, w = self.input_hw
        if x.dim() != 5 or tuple(x.shape[1:]) != (self.seq_len, 3, h, w):
            raise DataError(f"model {self.name}: expected x of shape (B, {self.seq_len}, 3, {h}, {w}),"
                            f" got {tuple(x.shape)}")

    def _arch(self) -> str:
        raise NotImplementedError  # every subclass describes itself

    def describe(self) -> str:
        """One paragraph: the architecture, its input and its parameter count."""
        h, w = self.input_hw
        return (f"{self._arch()} Input (B, T={self.seq_len}, 3, {h}, {w}) z-scored BGR frames, "
                f"output (B,) steering in rad. {count_params(self):,} parameters; "
                f"weights: {self.init}.")


def count_flops(model: nn.Module, x, fn: Callable | None = None) -> int:
    """Multiply-accumulates of one call ``fn(x)`` (default ``model(x)``), counted by forward hooks.

    Counted: every ``Conv2d``, ``Linear``, ``LSTM``, ``LSTMCell`` and ``GRUCell`` inside ``model``
    (each call, so an ODE function evaluated 4 times per RK4 step counts 4 times); not counted:
    biases, normalisation, activations, pooling, element-wise ODE-solver arithmetic. FLOPs are
    about twice this number. The total is for the whole batch of ``x``.
    """
    total = [0]

    def hook(module, inputs, output):
        if isinstance(module, nn.Conv2d):
            k = module.kernel_size[0] * module.kernel_size[1] * module.in_channels // module.groups
            total[0] += output.numel() * k
        elif isinstance(module, nn.Linear):
            total[0] += output.numel() * module.in_features
        elif isinstance(module, nn.LSTM):
            seq = inputs[0]  # (B, T, I) / (T, B, I): B*T steps either way; (T, I) unbatched
            steps = seq.shape[0] * (seq.shape[1] if seq.dim() == 3 else 1)
            size_in, hid = module.input_size, module.hidden_size
            dirs = 2 if module.bidirectional else 1
            for layer in range(module.num_layers):
                total[0] += steps * dirs * 4 * hid * (size_in + hid)
                size_in = hid * dirs
        elif isinstance(module, (nn.LSTMCell, nn.GRUCell)):
            gates = 4 if isinstance(module, nn.LSTMCell) else 3
            batch = inputs[0].shape[0] if inputs[0].dim() > 1 else 1
            total[0] += batch * gates * module.hidden_size * (module.input_size + module.hidden_size)

    kinds = (nn.Conv2d, nn.Linear, nn.LSTM, nn.LSTMCell, nn.GRUCell)
    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, kinds)]
    try:
        with torch.no_grad():
            (fn or model)(x)
    finally:
        for handle in handles:
            handle.remove()
    return total[0]


TABLE_KINDS = (nn.Conv2d, nn.Linear, nn.LSTM, nn.LSTMCell, nn.GRU, nn.GRUCell, nn.MaxPool2d,
               nn.AdaptiveAvgPool2d, nn.Dropout)
"""Module classes that get a row in :func:`layer_table` (plus any module with ``table_row = True``)."""


def _first_tensor(value):
    """The first tensor in ``value`` (a tensor, or nested tuples/lists such as an LSTM's output)."""
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, (tuple, list)):
        for item in value:
            found = _first_tensor(item)
            if found is not None:
                return found
    return None


def _shape_text(value) -> str:
    """``"1x24x31x98"`` for the first tensor in ``value``; ``""`` when there is none (or a scalar)."""
    t = _first_tensor(value)
    return "" if t is None else "x".join(str(n) for n in t.shape)


def layer_table(model: nn.Module, x: torch.Tensor) -> list[dict]:
    """One forward pass ``model(x)`` in eval mode without gradients, tabulated per layer.

    ``x`` is the example input, e.g. ``(1, T, 3, H, W)`` for a steering model. Rows, in the
    order of first call, for every ``Conv2d``, ``Linear``, ``LSTM``, ``LSTMCell``, ``GRU``,
    ``GRUCell``, ``MaxPool2d``, ``AdaptiveAvgPool2d`` and ``Dropout`` in ``model``, and for every
    module whose class sets ``table_row = True`` (an ODE block, a ResNet BasicBlock): such a
    module is one row and the modules inside it get none. Each row is ``{"layer": dotted name,
    "type": class name, "output_shape": "1x24x31x98"-style shape of the first output tensor of
    the first call (an LSTM's: the output sequence (B, T, hidden)), "params": parameters of the
    module (recursive), "calls": times it was called}``; a module run several times (an ODE
    function per solver stage, a GRUCell per frame) is one row with ``calls`` > 1. Modules not
    called are left out. A last row ``{"layer": "total", "type": "", "output_shape": shape of
    the model's output, "params": count_params(model), "calls": ""}``. The train/eval mode of
    every module is restored afterwards. Deterministic: no addresses, no timings.
    """
    mods = dict(model.named_modules())
    blocks = [n for n, m in mods.items() if n and getattr(type(m), "table_row", False)]
    inside = lambda n: any(n.startswith(b + ".") for b in blocks)  # noqa: E731
    chosen = {n: m for n, m in mods.items() if n and not inside(n)
              and (n in blocks or isinstance(m, TABLE_KINDS))}
    rows: dict[str, dict] = {}

    def pre_hook(name):
        def hook(module, inputs):
            if name not in rows:  # first call fixes the row's place
                rows[name] = {"layer": name, "type": type(module).__name__, "output_shape": "",
                              "params": count_params(module), "calls": 0}
        return hook

    def post_hook(name):
        def hook(module, inputs, output):
            row = rows[name]
            if row["calls"] == 0:
                row["output_shape"] = _shape_text(output)
            row["calls"] += 1
        return hook

    modes = {m: m.training for m in model.modules()}
    handles = []
    try:
        for name, m in chosen.items():
            handles += [m.register_forward_pre_hook(pre_hook(name)),
                        m.register_forward_hook(post_hook(name))]
        model.eval()
        with torch.no_grad():
            out = model(x)
    finally:
        for handle in handles:
            handle.remove()
        for m, training in modes.items():
            m.training = training
    return list(rows.values()) + [{"layer": "total", "type": "", "output_shape": _shape_text(out),
                                   "params": count_params(model), "calls": ""}]
