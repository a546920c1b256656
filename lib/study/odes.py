"""Notebook 04's worked example: what Euler and RK4 do over one 0.04 s step, on torchdiffeq.

Two right-hand sides: a damped rotation dh/dt = A h (2-D, exact solution exp(A t) h0) whose
frequency makes one frame interval matter, and the paper's ODE function f (50 -> 100 -> 100 ->
50, ELU; random or trained weights) whose reference is RK4 with many small steps. Every solve is
``torchdiffeq.odeint`` with a fixed step size; nothing here integrates by hand.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torchdiffeq import odeint

from lib import config
from lib.data.dataset import TorchFrames
from lib.errors import ConfigError
from lib.learning.evaluate import checkpoint_frameset
from lib.models.checkpoint import load_checkpoint

F_EVALS = {"euler": 1, "rk4": 4}
"""Evaluations of f per step of each solver."""


class LinearODE(nn.Module):
    """dh/dt = A h for a fixed (D, D) matrix A: h (N, D) -> (N, D)."""

    def __init__(self, a: torch.Tensor):
        super().__init__()
        self.register_buffer("a", torch.as_tensor(a, dtype=torch.float64))

    def forward(self, t: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """A h for every row of h (N, D)."""
        return h @ self.a.T

    def exact(self, h0: torch.Tensor, t: float) -> torch.Tensor:
        """exp(A t) h0, rows of h0 (N, D)."""
        return h0 @ torch.linalg.matrix_exp(self.a * t).T


def damped_rotation(freq_hz: float = 4.0, damping: float = 2.0) -> LinearODE:
    """A = [[-d, -w], [w, -d]] with w = 2 pi freq_hz (rad/s) and d = damping (1/s)."""
    w = 2 * math.pi * freq_hz
    return LinearODE(torch.tensor([[-damping, -w], [w, -damping]], dtype=torch.float64))


def solve(func: nn.Module, h0: torch.Tensor, t1: float = config.DT, method: str = "rk4",
          steps: int = 1) -> torch.Tensor:
    """h(t1) from h(0) = h0 (N, D) by torchdiffeq's fixed-step ``method`` in ``steps`` steps."""
    if method not in F_EVALS:
        raise ConfigError(f"method {method!r}: choose one of {', '.join(F_EVALS)}")
    if steps < 1 or not t1 > 0:
        raise ConfigError(f"steps={steps}, t1={t1}: need steps >= 1 and t1 > 0")
    t = torch.tensor([0.0, t1], dtype=h0.dtype)
    with torch.no_grad():
        return odeint(func, h0, t, method=method, options={"step_size": t1 / steps})[-1]


def trajectory(func: nn.Module, h0: torch.Tensor, t_end: float, dt: float = config.DT,
               method: str = "rk4") -> tuple[np.ndarray, np.ndarray]:
    """(times (K,), states (K, N, D)) of ``method`` with step ``dt`` over [0, t_end]."""
    k = int(round(t_end / dt))
    t = torch.arange(k + 1, dtype=h0.dtype) * dt
    with torch.no_grad():
        h = odeint(func, h0, t, method=method, options={"step_size": dt})
    return t.numpy(), h.numpy()


def solver_errors(func: nn.Module, h0: torch.Tensor, t1: float = config.DT,
                  steps=(1, 2, 4, 8, 16), exact: torch.Tensor | None = None,
                  ref_steps: int = 1024) -> list[dict]:
    """Error at t1 of Euler and RK4 with each number of ``steps``, against ``exact`` h(t1).

    Without ``exact`` the reference is RK4 with ``ref_steps`` steps. The error is the largest
    |h - h_ref| over the batch and components, divided by the largest |h_ref - h0| (how far the
    state moved), so 1 means "wrong by as much as the whole step".
    """
    ref = exact if exact is not None else solve(func, h0, t1, "rk4", ref_steps)
    moved = float((ref - h0).abs().max()) or 1.0
    rows = []
    for method in F_EVALS:
        for n in steps:
            err = float((solve(func, h0, t1, method, n) - ref).abs().max())
            rows.append({"method": method, "steps": int(n), "step_size_s": t1 / n,
                         "f_evals": F_EVALS[method] * int(n), "max_abs_error": err,
                         "relative_error": err / moved})
    return rows


def euler_rk4_gap(func: nn.Module, h0: torch.Tensor, t1: float = config.DT) -> dict:
    """How much one Euler step and one RK4 step over t1 differ from a fine RK4 solution on h0 (N, D).

    Returns the median over rows of |h(t1) - h0| (the ODE's move), and of each solver's error,
    all in the units of h.
    """
    with torch.no_grad():
        ref = solve(func, h0, t1, "rk4", 256)
        e = solve(func, h0, t1, "euler", 1)
        r = solve(func, h0, t1, "rk4", 1)
    norm = lambda x: x.norm(dim=-1).median().item()  # noqa: E731
    return {"move": norm(ref - h0), "euler_error": norm(e - ref), "rk4_error": norm(r - ref),
            "euler_vs_rk4": norm(e - r)}


def trained_gap(checkpoint, logs, n: int = 256) -> dict:
    """:func:`euler_rk4_gap` of a trained CNN-NODE's ODE function on the features it really
    starts from: the trunk features of the first ``n`` samples of ``logs`` (mode (a)), in float64."""
    model, ckpt = load_checkpoint(checkpoint, expect_model="cnn_node")
    model.eval()
    fs = checkpoint_frameset(ckpt, logs, "both")
    pre = ckpt["preprocess"]
    frames = TorchFrames(fs, np.float32(pre["mean"]), np.float32(pre["std"]))
    x = torch.stack([frames[i][0] for i in range(min(n, len(frames)))])
    with torch.no_grad():
        h0 = model.features(x)[:, -1].double()
    func = model.ode.func.double()
    try:
        return {**euler_rk4_gap(func, h0, model.ode.ode_time), "n": int(h0.shape[0])}
    finally:
        func.float()
