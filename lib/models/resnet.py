"""The paper's CNN: a ResNet-18 body (torchvision layout, no torchvision) with a 128-64-32-1 head.

Module names match torchvision's ``resnet18`` (``conv1``, ``bn1``, ``layer1.0.conv1``, ...,
``layer2.0.downsample.0``/``.1``, ...), so a torchvision ImageNet state dict loads into the body
with :func:`load_imagenet_weights`; the 1000-way ``fc`` is replaced by ``head``
(Linear 512->128, ReLU, Linear 128->64, ReLU, Linear 64->32, ReLU, Linear 32->1).
Body: 11,176,512 parameters; head: 76,033; total 11,252,545.
"""
from __future__ import annotations

import os
import pickle
from pathlib import Path

import torch
from torch import nn

from lib import config
from lib.errors import CheckpointError, ConfigError
from lib.models.base import SteeringModel, hw_pair

WEIGHTS_ENV = "RACECAR_RESNET18_WEIGHTS"
"""Environment variable naming a local torchvision-format ResNet-18 ImageNet state dict."""
HEAD_SIZES = (128, 64, 32, 1)
"""Widths of the fully connected head that replaces the 1000-way FC (the paper's FC 128-64-32-1)."""
MIN_SIDE = 32
"""Smallest input side, pixels: the body downsamples by 32 before its adaptive average pool."""
_TORCHVISION_FC = ("fc.weight", "fc.bias")


class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock: two 3x3 convs with BN, identity or 1x1 downsample shortcut.

    ``table_row``: one row in ``lib.models.base.layer_table`` (its convs get none).
    """

    table_row = True

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False),
                                            nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, cin, H, W) -> (N, cout, H/stride, W/stride)."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + identity)


class ResNet18Regressor(SteeringModel):
    """ResNet-18 body + FC 128-64-32-1 head: x (B, 1, 3, H, W) -> (B,) rad; 11,252,545 parameters.

    ``input_hw`` (default 224x224, the paper's) may be any size >= 32 (adaptive average pool);
    frames must then come at exactly that size. ``pretrained``: None (train from scratch),
    ``"env"`` (load ``$RACECAR_RESNET18_WEIGHTS`` when it is set, else scratch) or a path to a
    torchvision-format state dict. ``model.init`` says which happened: ``"scratch"`` or
    ``"imagenet:<path>"``. ``model.cfg`` leaves ``pretrained`` out: a checkpoint restores the
    trained weights itself.
    """

    name = "cnn"

    def __init__(self, input_hw=(config.REAL_SIZE, config.REAL_SIZE), pretrained: str | None = None):
        super().__init__()
        self.input_hw = hw_pair(input_hw, "cnn input_hw")
        if min(self.input_hw) < MIN_SIDE:
            raise ConfigError(f"cnn input_hw={list(self.input_hw)}: ResNet-18 needs sides >= {MIN_SIDE}")
        self.seq_len = 1
        self.cfg = {"input_hw": list(self.input_hw)}
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths, cin = (64, 128, 256, 512), 64
        for i, width in enumerate(widths, start=1):
            stride = 1 if i == 1 else 2
            setattr(self, f"layer{i}", nn.Sequential(BasicBlock(cin, width, stride),
                                                     BasicBlock(width, width)))
            cin = width
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        layers, width = [], cin
        for size in HEAD_SIZES:
            layers += [nn.Linear(width, size), nn.ReLU(inplace=True)]
            width = size
        self.head = nn.Sequential(*layers[:-1])  # no ReLU after the output
        self._init_weights()
        path = _pretrained_path(pretrained)
        if path is not None:
            load_imagenet_weights(self, path)

    def _init_weights(self) -> None:
        """torchvision's initialisation: Kaiming-normal (fan_out) convs, BN weight 1 and bias 0."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def body_parameters(self):
        """Parameters of the ResNet-18 body (everything except ``head``)."""
        return (p for n, p in self.named_parameters() if not n.startswith("head."))

    def features(self, frames: torch.Tensor) -> torch.Tensor:
        """Body: (N, 3, H, W) -> (N, 512) after the global average pool."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(frames))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, 1, 3, H, W) float32 -> (B,) float32 rad."""
        self.check_input(x)
        return self.head(self.features(x[:, -1])).squeeze(-1)

    def _arch(self) -> str:
        body = sum(p.numel() for p in self.body_parameters())
        return (f"ResNet-18 regressor: torchvision-layout ResNet-18 body (7x7/2 conv 64, BN, ReLU, "
                f"3x3/2 max-pool, 4 stages of 2 BasicBlocks with 64-128-256-512 channels, global "
                f"average pool; {body:,} parameters), the 1000-way FC replaced by FC 128-64-32-1 "
                f"with ReLU between.")


def _pretrained_path(pretrained) -> Path | None:
    """The state-dict file that ``pretrained`` asks for, or None to train from scratch."""
    if pretrained in (None, "", False):
        return None
    if pretrained == "env":
        value = os.environ.get(WEIGHTS_ENV, "").strip()
        if not value:
            return None
        path = Path(value).expanduser()
        if not path.is_file():
            raise ConfigError(f"{WEIGHTS_ENV}={value}: no such file")
        return path
    if isinstance(pretrained, (str, os.PathLike)):
        return Path(pretrained).expanduser()
    raise ConfigError(f"cnn pretrained={pretrained!r}: use None, 'env' or a path to a state dict")


def load_imagenet_weights(model: ResNet18Regressor, path, bgr: bool = True) -> ResNet18Regressor:
    """Copy a torchvision-format ResNet-18 state dict at ``path`` into ``model``'s body (fc ignored).

    Every body key and shape must match (``num_batches_tracked`` may be absent, as in old
    torchvision files); otherwise CheckpointError names the file and the first mismatching keys.
    ImageNet weights expect RGB: with ``bgr=True`` (our frames are BGR) the input channels of
    ``conv1.weight`` are reversed. Sets ``model.init = "imagenet:<path>"``.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such ResNet-18 weights file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError) as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise CheckpointError(f"{path}: not a loadable torch state dict ({first})") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: not a state dict (a mapping of names to tensors)")
    given = {k: v for k, v in state.items() if k not in _TORCHVISION_FC}
    expected = {k: v for k, v in model.state_dict().items() if not k.startswith("head.")}
    missing = [k for k in expected if k not in given and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in given if k not in expected]
    wrong = [f"{k} {tuple(given[k].shape)} != {tuple(v.shape)}" for k, v in expected.items()
             if k in given and given[k].shape != v.shape]
    problems = ([f"missing {', '.join(missing[:3])}"] if missing else []) + \
               ([f"unexpected {', '.join(unexpected[:3])}"] if unexpected else []) + \
               ([f"shape {'; '.join(wrong[:3])}"] if wrong else [])
    if problems:
        raise CheckpointError(f"{path}: not a torchvision ResNet-18 state dict: {' | '.join(problems)}")
    if bgr:
        given["conv1.weight"] = given["conv1.weight"].flip(1)
    with torch.no_grad():
        for k, v in given.items():
            expected[k].copy_(v)
    model.init = f"imagenet:{path}"
    return model
