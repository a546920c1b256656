"""lib.models: shapes, parameter counts, weight sharing, the ODE layer, ImageNet loading, cfg round trip."""
from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import torch
from torch import nn

from lib import config
from lib.errors import CheckpointError, ConfigError, DataError
from lib.models import MODEL_NAMES, build_model, count_flops, count_params, load_imagenet_weights
from lib.models.pilotnet import ODEBlock, PilotNetTrunk, conv_output_hw, stack_frames, TRUNKS
from lib.models.resnet import WEIGHTS_ENV

HW = (64, 64)       # smallest convenient PilotNet frame (the trunk needs >= 61 per side)
STACK_HW = (24, 64)  # per-frame size of the stacked variant: a 72x64 tall image


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def frames(model, batch=2, seed=1):
    """Random z-scored input (batch, T, 3, H, W) for ``model``."""
    g = config.torch_generator(seed, "test_models")
    return torch.randn(batch, model.seq_len, 3, *model.input_hw, generator=g)


def torchvision_resnet18_keys() -> list[str]:
    """State-dict keys of torchvision's resnet18 body, enumerated independently of lib.models."""
    bn = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")
    keys = ["conv1.weight"] + [f"bn1.{p}" for p in bn]
    for stage in range(1, 5):
        for block in range(2):
            pre = f"layer{stage}.{block}"
            keys += [f"{pre}.conv1.weight"] + [f"{pre}.bn1.{p}" for p in bn]
            keys += [f"{pre}.conv2.weight"] + [f"{pre}.bn2.{p}" for p in bn]
            if stage > 1 and block == 0:
                keys += [f"{pre}.downsample.0.weight"] + [f"{pre}.downsample.1.{p}" for p in bn]
    return keys


# ---------------------------------------------------------------------------------------------
# ResNet-18
# ---------------------------------------------------------------------------------------------
def test_resnet_shapes_and_parameter_counts():
    model = build_model("cnn", input_hw=[32, 32]).eval()
    assert model.seq_len == 1 and model.input_hw == (32, 32) and model.init == "scratch"
    y = model(frames(model))
    assert y.shape == (2,) and y.dtype == torch.float32
    body = sum(p.numel() for n, p in model.named_parameters() if not n.startswith("head."))
    assert body == 11_689_512 - (512 * 1000 + 1000) == 11_176_512
    assert [m.out_features for m in model.head if isinstance(m, nn.Linear)] == [128, 64, 32, 1]
    assert count_params(model) == body + 512 * 128 + 128 + 128 * 64 + 64 + 64 * 32 + 32 + 33
    assert "11,176,512" in model.describe() and f"{count_params(model):,}" in model.describe()


def test_resnet_layout_is_torchvision():
    model = build_model("cnn", input_hw=[32, 32])
    body = [k for k in model.state_dict() if not k.startswith("head.")]
    assert body == torchvision_resnet18_keys()


def test_resnet_rejects_wrong_input():
    model = build_model("cnn", input_hw=[32, 32]).eval()
    with pytest.raises(DataError, match=r"expected x of shape \(B, 1, 3, 32, 32\)"):
        model(torch.zeros(1, 1, 3, 40, 32))
    with pytest.raises(ConfigError, match="needs sides >= 32"):
        build_model("cnn", input_hw=[16, 16])


def _fake_torchvision_state(model) -> dict:
    """A torchvision-layout resnet18 state dict with random values and a 1000-way fc."""
    g = torch.Generator().manual_seed(5)
    state = {k: torch.randn(v.shape, generator=g) if v.is_floating_point() else v + 7
             for k, v in model.state_dict().items() if not k.startswith("head.")}
    state["fc.weight"] = torch.randn(1000, 512, generator=g)
    state["fc.bias"] = torch.randn(1000, generator=g)
    return state


def test_load_imagenet_weights_copies_the_body(tmp_path):
    model = build_model("cnn", input_hw=[32, 32])
    state = _fake_torchvision_state(model)
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    head_before = {k: v.clone() for k, v in model.head.state_dict().items()}
    load_imagenet_weights(model, path)
    got = model.state_dict()
    assert model.init == f"imagenet:{path}"
    # BGR frames: conv1's input channels are reversed relative to the RGB ImageNet filters
    assert torch.equal(got["conv1.weight"], state["conv1.weight"].flip(1))
    for k in ("layer3.1.conv2.weight", "layer2.0.downsample.1.running_var", "bn1.num_batches_tracked"):
        assert torch.equal(got[k], state[k])
    assert all(torch.equal(model.head.state_dict()[k], v) for k, v in head_before.items())
    rgb = build_model("cnn", input_hw=[32, 32])
    load_imagenet_weights(rgb, path, bgr=False)
    assert torch.equal(rgb.state_dict()["conv1.weight"], state["conv1.weight"])
    # old torchvision files have no num_batches_tracked
    torch.save({k: v for k, v in state.items() if "num_batches" not in k}, path)
    load_imagenet_weights(build_model("cnn", input_hw=[32, 32]), path)


def test_load_imagenet_weights_refuses_a_mismatch(tmp_path):
    model = build_model("cnn", input_hw=[32, 32])
    state = _fake_torchvision_state(model)
    before = model.state_dict()["layer1.0.conv1.weight"].clone()
    bad = dict(state)
    bad["layer3.0.conv1.weight"] = torch.zeros(256, 64, 3, 3)
    del bad["layer4.1.bn2.weight"]
    path = tmp_path / "resnet34ish.pth"
    torch.save(bad, path)
    with pytest.raises(CheckpointError) as err:
        load_imagenet_weights(model, path)
    msg = str(err.value)
    assert str(path) in msg and "layer3.0.conv1.weight" in msg and "layer4.1.bn2.weight" in msg
    assert "\n" not in msg
    assert torch.equal(model.state_dict()["layer1.0.conv1.weight"], before)  # nothing copied
    assert model.init == "scratch"
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="junk.pth"):
        load_imagenet_weights(model, junk)
    torch.save([1, 2, 3], junk)
    with pytest.raises(CheckpointError, match="not a state dict"):
        load_imagenet_weights(model, junk)


def test_pretrained_env(tmp_path, monkeypatch):
    monkeypatch.delenv(WEIGHTS_ENV, raising=False)
    assert build_model("cnn", input_hw=[32, 32], pretrained="env").init == "scratch"
    path = tmp_path / "r18.pth"
    torch.save(_fake_torchvision_state(build_model("cnn", input_hw=[32, 32])), path)
    monkeypatch.setenv(WEIGHTS_ENV, str(path))
    model = build_model("cnn", input_hw=[32, 32], pretrained="env")
    assert model.init == f"imagenet:{path}" and "imagenet" in model.describe()
    assert "pretrained" not in model.cfg  # a checkpoint restores trained weights itself
    assert build_model("cnn", input_hw=[32, 32]).init == "scratch"  # not asked: not loaded
    monkeypatch.setenv(WEIGHTS_ENV, str(tmp_path / "missing.pth"))
    with pytest.raises(ConfigError, match="missing.pth"):
        build_model("cnn", input_hw=[32, 32], pretrained="env")


# ---------------------------------------------------------------------------------------------
# PilotNet trunk, CNN-LSTM
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("hw", [config.PILOTNET_HW, (64, 64), (99, 100), (3 * 66, 200)])
@pytest.mark.parametrize("layout", ["pilotnet", "authors"])
def test_trunk_flatten_arithmetic(hw, layout):
    out = conv_output_hw(hw, TRUNKS[layout])
    if min(out) < 1:
        with pytest.raises(ConfigError, match="too small"):
            PilotNetTrunk(hw, layout)
        return
    trunk = PilotNetTrunk(hw, layout).eval()
    conv_out = trunk.conv(torch.zeros(1, 3, *hw))
    assert tuple(conv_out.shape[2:]) == trunk.out_hw == out
    assert trunk.flat == conv_out[0].numel()
    assert trunk(torch.zeros(2, 3, *hw)).shape == (2, 50)


def test_trunk_sizes_at_66x200():
    trunk = PilotNetTrunk(config.PILOTNET_HW)
    assert trunk.out_hw == (1, 18) and trunk.flat == 1152
    assert count_params(trunk) == 251_698
    assert [m.out_channels for m in trunk.conv if isinstance(m, nn.Conv2d)] == [24, 36, 48, 64, 64]
    authors = PilotNetTrunk((3 * 224, 224), "authors")
    assert authors.flat == 15680  # the authors' nn.Linear(15680, 100) on their 672x224 image


@pytest.mark.parametrize("seq_len", [1, 3])
def test_cnn_lstm_shapes(seq_len):
    model = build_model("cnn_lstm", input_hw=list(HW), seq_len=seq_len).eval()
    assert model.seq_len == seq_len and model.frame_features
    y = model(frames(model))
    assert y.shape == (2,) and y.dtype == torch.float32
    with pytest.raises(DataError, match=f"expected x of shape \\(B, {seq_len}, 3, 64, 64\\)"):
        model(torch.zeros(2, seq_len + 1, 3, *HW))


def test_cnn_lstm_parameter_count_does_not_depend_on_t():
    counts = {t: count_params(build_model("cnn_lstm", seq_len=t)) for t in (1, 3, 5)}
    assert set(counts.values()) == {281_459}
    trunk = build_model("cnn_lstm").trunk
    assert count_params(build_model("cnn_lstm")) == count_params(trunk) + 4 * 64 * (50 + 64 + 2) + 65


@pytest.mark.parametrize("name, cfg", [("cnn_lstm", {}), ("cnn_lstm", {"variant": "stacked"}),
                                       ("cnn_node", {"mode": "b"}), ("cnn_node", {"mode": "a"})])
def test_gradient_reaches_every_frame(name, cfg):
    hw = STACK_HW if cfg.get("mode", cfg.get("variant")) in ("stacked", "a") else HW
    model = build_model(name, input_hw=list(hw), **cfg).eval()
    x = frames(model).requires_grad_(True)
    model(x).sum().backward()
    per_frame = x.grad.abs().sum(dim=(0, 2, 3, 4))
    assert per_frame.shape == (3,) and bool((per_frame > 0).all())
    for p in model.trunk.parameters():
        assert p.grad is not None


def test_trunk_weights_are_shared_across_frames():
    model = build_model("cnn_lstm", input_hw=list(HW)).eval()
    x = frames(model)
    # one trunk applied to each frame separately gives the features the model feeds its LSTM
    per_frame = torch.stack([model.encode(x[:, t]) for t in range(3)], dim=1)
    assert torch.allclose(model.features(x), per_frame, atol=1e-6)
    assert all("trunk" in n or n.startswith(("lstm", "fc")) for n, _ in model.named_parameters())


def test_stacked_variant_arithmetic():
    h, w = STACK_HW
    model = build_model("cnn_lstm", input_hw=[h, w], variant="stacked").eval()
    assert model.trunk.in_hw == (3 * h, w) and not model.frame_features
    x = frames(model)
    tall = stack_frames(x)
    assert tall.shape == (2, 3, 3 * h, w)
    assert torch.equal(tall[:, :, :h], x[:, 0]) and torch.equal(tall[:, :, 2 * h:], x[:, 2])  # oldest on top
    assert model.features(x).shape == (2, 1, 50)  # the LSTM sees a sequence of length 1
    assert model(x).shape == (2,)
    expected = conv_output_hw((3 * h, w), TRUNKS["pilotnet"])
    assert model.trunk.flat == 64 * expected[0] * expected[1]
    big = build_model("cnn_lstm", variant="stacked")  # 66x200 frames -> 198x200
    assert big.trunk.out_hw == (18, 18) and big.trunk.fc[1].in_features == 20736
    with pytest.raises(ConfigError, match="no per-frame features"):
        model.encode(x[:, 0])
    with pytest.raises(ConfigError, match="too small"):
        build_model("cnn_lstm", input_hw=[33, 100])  # one 33-row frame is below the trunk's 61


@pytest.mark.parametrize("name, cfg", [("cnn_lstm", {}), ("cnn_node", {"mode": "b"})])
def test_forward_equals_forward_features_of_encode(name, cfg):
    model = build_model(name, input_hw=list(HW), **cfg).eval()
    x = frames(model, batch=3)
    with torch.no_grad():
        feats = model.encode(x.flatten(0, 1)).reshape(3, model.seq_len, 50)
        assert torch.equal(model(x), model.forward_features(feats))
        cached = torch.stack([model.encode(x[:, t]) for t in range(model.seq_len)], dim=1)
        assert torch.allclose(model(x), model.forward_features(cached), atol=1e-6)


# ---------------------------------------------------------------------------------------------
# CNN-NODE and its ODE layer
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cfg, hw", [({"mode": "a"}, STACK_HW), ({"mode": "a", "a_input": "last"}, HW),
                                     ({"mode": "b"}, HW), ({"mode": "b", "seq_len": 1}, HW),
                                     ({"mode": "a", "method": "euler"}, STACK_HW)])
def test_cnn_node_shapes(cfg, hw):
    model = build_model("cnn_node", input_hw=list(hw), **cfg).eval()
    y = model(frames(model))
    assert y.shape == (2,) and y.dtype == torch.float32
    assert model.ode.method == cfg.get("method", "rk4") and model.ode.step_size == config.DT


def test_cnn_node_parameter_counts():
    counts = {t: count_params(build_model("cnn_node", mode="b", seq_len=t)) for t in (1, 3, 5)}
    assert set(counts.values()) == {288_549}
    ode = 50 * 100 + 100 + 100 * 100 + 100 + 100 * 50 + 50
    head = 50 * 25 + 25 + 26
    assert count_params(build_model("cnn_node", mode="a", a_input="last")) == 251_698 + ode + head
    gru = 3 * 50 * (50 + 50) + 2 * 3 * 50
    assert 288_549 == 251_698 + ode + head + gru


def test_cnn_node_last_frame_only():
    model = build_model("cnn_node", input_hw=list(HW), a_input="last").eval()
    x = frames(model)
    changed = x.clone()
    changed[:, :2] = 0.0  # the older frames do not matter
    with torch.no_grad():
        assert torch.equal(model(x), model(changed))


def test_ode_layer_euler_one_step_is_exact():
    model = build_model("cnn_node", input_hw=list(STACK_HW), method="euler").eval()
    h = torch.randn(4, 50, generator=config.torch_generator(0, "h"))
    with torch.no_grad():
        expected = h + 0.04 * model.ode.func(torch.tensor(0.0), h)
        assert torch.equal(model.ode(h), expected)


class LinearField(nn.Module):
    """f(t, h) = A h, for h (N, D): a linear ODE with solution expm(A t) h0."""

    def __init__(self, a: torch.Tensor):
        super().__init__()
        self.a = a

    def forward(self, t, h):
        return h @ self.a.T


def test_ode_layer_rk4_matches_matrix_exponential():
    rng = config.make_rng(0, "linear-ode")
    a = rng.normal(scale=0.5, size=(6, 6))
    h0 = rng.normal(size=(3, 6))
    exact = h0 @ scipy.linalg.expm(a * config.DT).T
    at = torch.tensor(a)
    rk4 = ODEBlock(LinearField(at), "rk4").double()(torch.tensor(h0)).numpy()
    euler = ODEBlock(LinearField(at), "euler").double()(torch.tensor(h0)).numpy()
    assert np.abs(rk4 - exact).max() < 1e-6
    assert np.abs(euler - exact).max() > 1e-4  # the test can tell a first-order step apart
    # a stiffer field: 4 steps of DT/4 cut RK4's error by ~4**4 (fourth order) against one step
    stiff = h0 @ scipy.linalg.expm(4 * a * config.DT).T
    one = ODEBlock(LinearField(at * 4), "rk4").double()(torch.tensor(h0)).numpy()
    four = ODEBlock(LinearField(at * 4), "rk4", step_size=config.DT / 4).double()(torch.tensor(h0))
    err_one, err_four = np.abs(one - stiff).max(), np.abs(four.numpy() - stiff).max()
    assert err_four < 1e-6 and err_four < err_one / 100


@pytest.mark.parametrize("method, step, evals", [("euler", config.DT, 1), ("rk4", config.DT, 4),
                                                 ("euler", config.DT / 4, 4), ("rk4", 0.01, 16)])
def test_ode_layer_takes_the_asked_steps(method, step, evals):
    calls = []
    block = ODEBlock(LinearField(torch.eye(3)), method, step_size=step)
    block.func.register_forward_hook(lambda *args: calls.append(1))
    block(torch.ones(2, 3))
    assert len(calls) == evals


def test_mode_b_runs_the_ode_between_frames():
    model = build_model("cnn_node", input_hw=list(HW), mode="b", method="euler").eval()
    x = frames(model)
    calls = []
    model.ode.func.register_forward_hook(lambda *args: calls.append(1))
    with torch.no_grad():
        model(x)
    assert len(calls) == 2  # one Euler step over each of the 2 intervals between 3 frames


# ---------------------------------------------------------------------------------------------
# build_model, cfg round trip, FLOPs
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, cfg", [
    ("cnn", {"input_hw": [32, 32]}),
    ("cnn_lstm", {"input_hw": list(HW), "seq_len": 1}),
    ("cnn_lstm", {"input_hw": list(STACK_HW), "variant": "stacked"}),
    ("cnn_node", {"input_hw": list(STACK_HW), "mode": "a", "method": "euler"}),
    ("cnn_node", {"input_hw": list(HW), "mode": "b", "step_size": 0.02}),
])
def test_build_model_round_trip(name, cfg):
    model = build_model(name, **cfg).eval()
    cfg2 = json.loads(json.dumps(model.cfg))
    rebuilt = build_model(name, **cfg2).eval()
    assert rebuilt.cfg == model.cfg and rebuilt.describe() == model.describe()
    rebuilt.load_state_dict(model.state_dict())  # strict: same keys and shapes
    x = frames(model)
    with torch.no_grad():
        assert torch.equal(model(x), rebuilt(x))
    assert model.name == name and name in MODEL_NAMES


def test_build_model_refuses_bad_cfg():
    with pytest.raises(ConfigError, match="unknown model"):
        build_model("transformer")
    with pytest.raises(ConfigError, match="bad cfg"):
        build_model("cnn_lstm", hidden=3)
    with pytest.raises(ConfigError, match="variant"):
        build_model("cnn_lstm", variant="tall")
    with pytest.raises(ConfigError, match="mode"):
        build_model("cnn_node", mode="c")
    with pytest.raises(ConfigError, match="ode method"):
        build_model("cnn_node", method="dopri5")
    with pytest.raises(ConfigError, match="seq_len"):
        build_model("cnn_lstm", seq_len=0)
    with pytest.raises(ConfigError, match="step_size"):
        build_model("cnn_node", step_size=0)


def test_count_flops():
    conv = nn.Conv2d(3, 8, 3)
    assert count_flops(conv, torch.zeros(2, 3, 10, 10)) == 2 * 8 * 8 * 8 * 27
    lin = nn.Sequential(nn.Linear(5, 7), nn.ReLU(), nn.Linear(7, 2))
    assert count_flops(lin, torch.zeros(4, 5)) == 4 * (35 + 14)
    lstm = nn.LSTM(50, 64, batch_first=True)
    assert count_flops(lstm, torch.zeros(2, 3, 50)) == 2 * 3 * 4 * 64 * 114
    one = build_model("cnn_lstm", seq_len=1)
    three = build_model("cnn_lstm", seq_len=3)
    trunk = count_flops(one.trunk, torch.zeros(1, 3, *config.PILOTNET_HW))
    assert count_flops(three, frames(three, 1)) == 3 * trunk + 3 * 4 * 64 * 114 + 64
    rk4 = build_model("cnn_node", a_input="last", seq_len=1)
    euler = build_model("cnn_node", a_input="last", seq_len=1, method="euler")
    f = 50 * 100 + 100 * 100 + 100 * 50
    assert count_flops(rk4, frames(rk4, 1)) - count_flops(euler, frames(euler, 1)) == 3 * f
