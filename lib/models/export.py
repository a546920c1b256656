"""Export a trained model to TorchScript (``torch.jit.trace``) and check it against eager mode.

Tracing covers all three models, CNN-NODE included: torchdiffeq's fixed-step solver loop is
unrolled into the graph (its time grid is a constant of the model's cfg). The traced module
takes x (B, T, 3, H, W) of the example's T, H, W (any batch size) and skips the eager input
check. ``torch.jit`` is deprecated in torch 2.13 (in favour of ``torch.export``) but still
works; its deprecation and tracer warnings are silenced here (the tracer warns about shape
checks and the solver's grid comparisons, which are constant by construction).

ONNX: :func:`export_onnx` uses torch's TorchScript-based exporter (``dynamo=False``; the
torch.export-based default would need ``onnxscript`` too). The fixed-step ODE solvers unroll
into plain MatMul/Elu/Add nodes, so CNN-NODE exports like the others; :func:`check_onnx` runs
the file on onnxruntime's CPU provider and compares it with eager mode. The batch axis is
dynamic; T, H and W are those of the example.
"""
from __future__ import annotations

import io

import json
import os
import warnings
from contextlib import contextmanager
from pathlib import Path

import torch

from lib.errors import CheckpointError, ConfigError
from lib.io import atomic_path

META_FILE = "racecar.json"
"""Name of the extra file in the TorchScript archive holding name, cfg, seq_len, input_hw, init."""


@contextmanager
def _quiet_eval(model: torch.nn.Module):
    """``model`` in eval mode with no grad and tracer/deprecation warnings off; mode restored after."""
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            yield model
    finally:
        model.train(was_training)


def export_torchscript(model: torch.nn.Module, example: torch.Tensor, path) -> Path:
    """Trace ``model`` (eval mode) on ``example`` (B, T, 3, H, W) and save it atomically to ``path``.

    The archive carries ``racecar.json`` (model name, cfg, seq_len, input_hw, init), read back
    by :func:`load_torchscript`. Returns ``path``.
    """
    path = Path(path)
    meta = {"name": getattr(model, "name", ""), "cfg": getattr(model, "cfg", {}),
            "seq_len": getattr(model, "seq_len", int(example.shape[1])),
            "input_hw": list(getattr(model, "input_hw", example.shape[-2:])),
            "init": getattr(model, "init", "")}
    with atomic_path(path) as tmp, _quiet_eval(model):
        traced = torch.jit.trace(model, example, check_trace=False)
        torch.jit.save(traced, str(tmp), _extra_files={META_FILE: json.dumps(meta)})
    return path


def load_torchscript(path) -> tuple[torch.jit.ScriptModule, dict]:
    """A TorchScript file written by :func:`export_torchscript`: ``(module in eval mode, meta dict)``."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such TorchScript file")
    extra = {META_FILE: ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError / ValueError for foreign or broken files
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise CheckpointError(f"{path}: not a TorchScript archive ({first})") from None
    try:
        meta = json.loads(extra[META_FILE] or "{}")
    except json.JSONDecodeError:
        raise CheckpointError(f"{path}: its {META_FILE} is not valid JSON") from None
    return module.eval(), meta


def check_export(model: torch.nn.Module, exported, example: torch.Tensor, atol: float = 1e-5) -> float:
    """Max |eager - exported| on ``example``; CheckpointError when it exceeds ``atol``.

    ``exported`` is a ScriptModule or the path of one.
    """
    where = exported if isinstance(exported, (str, os.PathLike)) else "exported module"
    if isinstance(exported, (str, os.PathLike)):
        exported, _ = load_torchscript(exported)
    with _quiet_eval(model):
        diff = float((model(example) - exported(example)).abs().max())
    if not diff <= atol:
        raise CheckpointError(f"{where}: differs from the eager model by {diff:.3g} > {atol:g}")
    return diff


def export_onnx(model: torch.nn.Module, example: torch.Tensor, path) -> Path:
    """Export ``model`` (eval mode) to ONNX at ``path`` (atomic); input ``x`` (B, T, 3, H, W), output (B,)."""
    try:
        import onnx  # noqa: F401  (torch.onnx needs it to write the file)
    except ImportError:
        raise ConfigError("ONNX not available here because the 'onnx' package is not installed "
                          "(torch.onnx needs it to serialise the graph); use export_torchscript") from None
    path = Path(path)
    with atomic_path(path, ".onnx") as tmp, _quiet_eval(model), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)     # the LSTM's batch-first note
        torch.onnx.export(model, (example,), str(tmp), dynamo=False, input_names=["x"],
                          output_names=["steering"], dynamic_axes={"x": {0: "batch"},
                                                                   "steering": {0: "batch"}})
    return path


class Trunk(torch.nn.Module):
    """A sequence model's per-frame trunk (``encode``: (B, 3, H, W) -> (B, F)) as a module, so
    that it can be exported and run on its own."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model
        self.train(model.training)   # the wrapper's mode is the model's (a later .train() sets both)

    def forward(self, x):
        return self.model.encode(x)


def onnx_runner(module: torch.nn.Module, example: torch.Tensor, threads: int = 1):
    """``f(x: ndarray float32) -> ndarray``: ``module`` (eval mode) exported to ONNX in memory
    (batch axis dynamic) and run on onnxruntime's CPU provider with ``threads`` intra-op threads.
    Its outputs differ from eager mode by float rounding only (``python -m lib bench engines``:
    at most ≈ 1e-7), not bit for bit."""
    try:
        import onnx  # noqa: F401  (torch.onnx needs it to write the graph)
        import onnxruntime as ort
    except ImportError:
        raise ConfigError("onnxruntime or onnx is not installed: use the eager engine") from None
    buf = io.BytesIO()
    with torch.no_grad(), _quiet_eval(module), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (example,), buf, dynamo=False, input_names=["x"], output_names=["y"],
                          dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}})
    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = int(threads), 1
    session = ort.InferenceSession(buf.getvalue(), opts, providers=["CPUExecutionProvider"])
    return lambda x: session.run(None, {"x": x})[0]


def onnx_session(path):
    """An onnxruntime CPU session (1 intra-op thread) for the ONNX file at ``path``."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise ConfigError("onnxruntime is not installed: cannot run ONNX files here") from None
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such ONNX file")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Fail / InvalidProtobuf types
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise CheckpointError(f"{path}: not a valid ONNX model ({first})") from None


def check_onnx(model: torch.nn.Module, path, example: torch.Tensor, atol: float = 1e-5) -> float:
    """Max |eager - onnxruntime| on ``example``; CheckpointError when it exceeds ``atol``."""
    session = onnx_session(path)
    with _quiet_eval(model):
        eager = model(example).numpy().reshape(-1)
    out = session.run(None, {"x": example.numpy()})[0].reshape(-1)
    diff = float(abs(eager - out).max())
    if not diff <= atol:
        raise CheckpointError(f"{path}: differs from the eager model by {diff:.3g} > {atol:g}")
    return diff
