"""PilotNet trunk and the two sequence models built on it: CNN-LSTM and CNN-NODE.

Trunk (:class:`PilotNetTrunk`): 5x5 stride-2 convolutions with 24, 36, 48 channels, 3x3 stride-1
convolutions with 64, 64, ELU after each, dropout 0.5, flatten, FC 100, ELU, FC 50, ELU:
(N, 3, H, W) -> (N, 50). At 66x200 the conv output is 64x1x18 (flatten 1152) and the trunk has
251,698 parameters. ``trunk="authors"`` inserts the fourth 5x5 stride-2 conv (64 channels) that
the authors' ``cnn-node/_network.py`` has (flatten 15680 on their 672x224 stacked image).

Frames of a sample are ``x (B, T, 3, H, W)``, oldest first (X(k-2), X(k-1), X(k)).
``variant="sequence"`` runs the trunk on each frame with one set of weights (B*T, 3, H, W) and
gives the sequence model T feature vectors (B, T, 50). ``variant="stacked"`` is the authors'
layout: the T frames are stacked vertically into one tall image (B, 3, T*H, W), oldest on top
(row block t holds frame t), the trunk sees that image once, and the sequence model gets one
feature vector (B, 1, 50).
"""
from __future__ import annotations

import torch
from torch import nn
from torchdiffeq import odeint

from lib import config
from lib.errors import ConfigError
from lib.models.base import SteeringModel, choice, count_params, hw_pair

FEATURES = 50
"""Width of the trunk's output feature (its FC 50)."""
LSTM_UNITS = 64
"""Hidden units of the CNN-LSTM's LSTM."""
TRUNKS = {
    "pilotnet": ((24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 3, 1), (64, 3, 1)),
    "authors": ((24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 5, 2), (64, 3, 1), (64, 3, 1)),
}
"""Conv layers (out channels, kernel, stride) of the paper's PilotNet trunk and of the authors' code."""
VARIANTS = ("sequence", "stacked")
"""How the T frames enter the trunk (see the module docstring)."""
NODE_MODES = ("a", "b")
"""CNN-NODE: (a) one feature evolved over ode_time; (b) ODE-RNN over the frame sequence."""
A_INPUTS = ("stacked", "last")
"""CNN-NODE mode (a): the initial feature from the stacked tall image or from the last frame only."""
ODE_METHODS = ("euler", "rk4")
"""Fixed-step torchdiffeq solvers offered for the ODE layer."""


def conv_output_hw(in_hw, layers) -> tuple[int, int]:
    """(H, W) after unpadded convs ``layers`` of (channels, kernel, stride): (n - k) // s + 1 each."""
    h, w = in_hw
    for _, k, s in layers:
        h, w = (h - k) // s + 1, (w - k) // s + 1
    return h, w


class PilotNetTrunk(nn.Module):
    """PilotNet convs + FC 100-50 (ELU): (N, 3, H, W) -> (N, 50); 251,698 parameters at 66x200."""

    def __init__(self, in_hw=config.PILOTNET_HW, layout: str = "pilotnet"):
        super().__init__()
        specs = TRUNKS[choice(layout, tuple(TRUNKS), "trunk")]
        self.in_hw = hw_pair(in_hw, "trunk input")
        self.out_hw = conv_output_hw(self.in_hw, specs)
        if min(self.out_hw) < 1:
            raise ConfigError(f"trunk {layout!r}: a {self.in_hw[0]}x{self.in_hw[1]} input is too small "
                              f"for its convolutions (output {self.out_hw[0]}x{self.out_hw[1]})")
        convs, cin = [], 3
        for cout, k, s in specs:
            convs += [nn.Conv2d(cin, cout, k, s), nn.ELU()]
            cin = cout
        self.conv = nn.Sequential(*convs, nn.Dropout(0.5))
        self.flat = cin * self.out_hw[0] * self.out_hw[1]
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(self.flat, 100), nn.ELU(),
                                nn.Linear(100, FEATURES), nn.ELU())

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) -> (N, 50)."""
        return self.fc(self.conv(frames))


def stack_frames(x: torch.Tensor) -> torch.Tensor:
    """(B, T, C, H, W) -> (B, C, T*H, W): frames stacked vertically, frame 0 (oldest) on top."""
    b, t, c, h, w = x.shape
    return x.transpose(1, 2).reshape(b, c, t * h, w)


class _PilotNetModel(SteeringModel):
    """A PilotNet trunk that turns x (B, T, 3, H, W) into features (B, T or 1, 50)."""

    def __init__(self, input_hw, seq_len, stacked: bool, trunk: str):
        super().__init__()
        self.input_hw = hw_pair(input_hw, f"{self.name} input_hw")
        if not isinstance(seq_len, int) or isinstance(seq_len, bool) or seq_len < 1:
            raise ConfigError(f"{self.name} seq_len={seq_len!r}: must be an integer >= 1")
        self.seq_len = int(seq_len)
        self.stacked = stacked
        h, w = self.input_hw
        self.trunk = PilotNetTrunk((self.seq_len * h, w) if stacked else (h, w), trunk)
        self.frame_features = not stacked

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """Trunk features of single frames: (N, 3, H, W) -> (N, 50) (not for stacked inputs)."""
        if self.stacked:
            raise ConfigError(f"{self.name} with stacked frames has no per-frame features")
        return self.trunk(frames)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, 3, H, W) -> (B, T, 50), or (B, 1, 50) for the stacked image."""
        self.check_input(x)
        if self.stacked:
            return self.trunk(stack_frames(x)).unsqueeze(1)
        b, t = x.shape[:2]
        return self.trunk(x.flatten(0, 1)).reshape(b, t, FEATURES)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, 3, H, W) float32 -> (B,) float32 rad; = forward_features(encode of every frame)."""
        return self.forward_features(self.features(x))

    def _trunk_text(self) -> str:
        t = self.trunk
        groups: dict[str, list[str]] = {}
        for m in t.conv:
            if isinstance(m, nn.Conv2d):
                key = f"{m.kernel_size[0]}x{m.kernel_size[1]}/{m.stride[0]}"
                groups.setdefault(key, []).append(str(m.out_channels))
        layers = "; ".join(f"{k} {'-'.join(v)}" for k, v in groups.items())
        h, w = self.input_hw
        if self.stacked:
            where = (f"on the {self.seq_len} frames stacked vertically into one {t.in_hw[0]}x{w} "
                     "image (oldest on top)")
        elif getattr(self, "a_input", None) == "last":
            where = f"on the last {h}x{w} frame only"
        else:
            where = f"on each of the T={self.seq_len} {h}x{w} frames with shared weights"
        return (f"PilotNet trunk (convs {layers}, ELU, dropout 0.5, flatten "
                f"64x{t.out_hw[0]}x{t.out_hw[1]}={t.flat}, FC 100-50 ELU; {count_params(t):,} "
                f"parameters) {where}")


class CNNLSTM(_PilotNetModel):
    """CNN-LSTM: PilotNet features (B, T, 50) -> LSTM 64 (last state) -> FC 1 -> (B,) rad.

    281,459 parameters at 66x200 for any T (the trunk is shared across frames); the stacked
    variant's count grows with T (its flatten is computed for the (T*H, W) image).
    """

    name = "cnn_lstm"

    def __init__(self, input_hw=config.PILOTNET_HW, seq_len: int = config.SEQ_LEN,
                 variant: str = "sequence", trunk: str = "pilotnet"):
        choice(variant, VARIANTS, "cnn_lstm variant")
        super().__init__(input_hw, seq_len, variant == "stacked", trunk)
        self.variant = variant
        self.cfg = {"input_hw": list(self.input_hw), "seq_len": self.seq_len, "variant": variant,
                    "trunk": trunk}
        self.lstm = nn.LSTM(FEATURES, LSTM_UNITS, batch_first=True)
        self.fc = nn.Linear(LSTM_UNITS, 1)

    def forward_features(self, feats: torch.Tensor) -> torch.Tensor:
        """feats (B, T', 50) -> LSTM -> last state (B, 64) -> FC -> (B,) rad."""
        out, _ = self.lstm(feats)
        return self.fc(out[:, -1]).squeeze(-1)

    def _arch(self) -> str:
        steps = 1 if self.stacked else self.seq_len
        return (f"CNN-LSTM ({self.variant}): {self._trunk_text()}, then an LSTM with {LSTM_UNITS} "
                f"units over {steps} feature vector(s) of 50, its last state into FC 1.")


class ODEFunc(nn.Module):
    """Time-invariant ODE right-hand side f(t, h) = ELU(L3 ELU(L2 ELU(L1 h))): (N, 50) -> (N, 50)."""

    def __init__(self, width: int = FEATURES, hidden: int = 100):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(width, hidden), nn.ELU(), nn.Linear(hidden, hidden),
                                 nn.ELU(), nn.Linear(hidden, width), nn.ELU())

    def forward(self, t: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """dh/dt at state h (N, 50); t is ignored (time-invariant)."""
        return self.net(h)


class ODEBlock(nn.Module):
    """h(0) -> h(ode_time) by ``torchdiffeq.odeint`` with a fixed-step solver: (N, D) -> (N, D).

    The step size is passed as ``options=dict(step_size=...)``: without it a fixed-step solver
    steps only at the requested times (docs/REFERENCE.md, pitfalls). The default, ode_time = step_size =
    0.04 s (config.DT), is one step per frame interval: Euler evaluates f once, RK4 four times
    (torchdiffeq's 3/8-rule RK4). ``table_row``: one row in ``layer_table`` (its f's layers none).
    """

    table_row = True

    def __init__(self, func: nn.Module, method: str = "rk4", ode_time: float = config.DT,
                 step_size: float = config.DT):
        super().__init__()
        self.func = func
        self.method = choice(method, ODE_METHODS, "ode method")
        if not ode_time > 0 or not step_size > 0:
            raise ConfigError(f"ode_time={ode_time!r}, step_size={step_size!r}: both must be > 0 s")
        self.ode_time, self.step_size = float(ode_time), float(step_size)
        self.register_buffer("t", torch.tensor([0.0, self.ode_time]), persistent=False)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """h (N, D) at t = 0 -> h (N, D) at t = ode_time."""
        return odeint(self.func, h, self.t.to(h.dtype), method=self.method,
                      options={"step_size": self.step_size})[-1]


class CNNNODE(_PilotNetModel):
    """CNN-NODE: PilotNet features -> ODE layer (50-100-100-50, ELU) -> FC 25, ELU, FC 1 -> (B,) rad.

    ``mode="a"`` (the authors'): one feature vector h0 is evolved by the ODE over [0, ode_time]
    and read by the head; h0 is the trunk of the stacked tall image (``a_input="stacked"``, as in
    the authors' code) or of the last frame only (``a_input="last"``; earlier frames are
    ignored, so use seq_len=1 there). 273,249 parameters at 66x200 with ``a_input="last"``.
    ``mode="b"`` (ODE-RNN): h = GRUCell(feat_0, 0); for each later frame k,
    h = GRUCell(feat_k, ODE(h over one frame interval ode_time)); the head reads the final h.
    288,549 parameters at 66x200 for any T. ``method`` "euler" | "rk4", ``step_size`` in s.
    """

    name = "cnn_node"

    def __init__(self, input_hw=config.PILOTNET_HW, seq_len: int = config.SEQ_LEN,
                 mode: str = "a", a_input: str = "stacked", method: str = "rk4",
                 step_size: float = config.DT, ode_time: float = config.DT,
                 trunk: str = "pilotnet"):
        choice(mode, NODE_MODES, "cnn_node mode")
        choice(a_input, A_INPUTS, "cnn_node a_input")
        super().__init__(input_hw, seq_len, mode == "a" and a_input == "stacked", trunk)
        self.mode, self.a_input = mode, a_input
        self.cfg = {"input_hw": list(self.input_hw), "seq_len": self.seq_len, "mode": mode,
                    "a_input": a_input, "method": method, "step_size": float(step_size),
                    "ode_time": float(ode_time), "trunk": trunk}
        self.ode = ODEBlock(ODEFunc(), method, ode_time, step_size)
        self.cell = nn.GRUCell(FEATURES, FEATURES) if mode == "b" else None
        self.head = nn.Sequential(nn.Linear(FEATURES, 25), nn.ELU(), nn.Linear(25, 1))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, 3, H, W) -> (B, T, 50); (B, 1, 50) for mode (a) (stacked image or last frame)."""
        if self.mode == "a" and self.a_input == "last":
            self.check_input(x)
            return self.trunk(x[:, -1]).unsqueeze(1)
        return super().features(x)

    def forward_features(self, feats: torch.Tensor) -> torch.Tensor:
        """feats (B, T', 50) -> (B,) rad: mode (a) evolves feats[:, -1]; mode (b) runs the ODE-RNN."""
        if self.mode == "a":
            return self.head(self.ode(feats[:, -1])).squeeze(-1)
        h = self.cell(feats[:, 0], torch.zeros_like(feats[:, 0]))
        for k in range(1, feats.shape[1]):
            h = self.cell(feats[:, k], self.ode(h))
        return self.head(h).squeeze(-1)

    def _arch(self) -> str:
        solver = (f"torchdiffeq odeint, {self.ode.method}, step {self.ode.step_size:g} s over "
                  f"[0, {self.ode.ode_time:g}] s")
        if self.mode == "a":
            how = ("the stacked image's feature" if self.a_input == "stacked"
                   else "the last frame's feature")
            core = f"mode (a): {how} h0 (50) evolved by the ODE f = FC 50-100-100-50 (ELU) ({solver})"
        else:
            core = (f"mode (b), ODE-RNN: h = GRUCell(50, 50) update at each frame, the ODE f = FC "
                    f"50-100-100-50 (ELU) evolving h over each frame interval between ({solver})")
        return f"CNN-NODE: {self._trunk_text()}; {core}; head FC 25 (ELU), FC 1."
