"""Inference engines for the closed loop: ms per frame of one model under eager torch, eager torch
with channels-last weights, and onnxruntime, and how far each output is from eager mode.

Run ``python -m lib bench engines [--threads 1] [--frames N]``. In the closed loop a controller
predicts one steering angle per frame, batch 1, on one thread per worker; the ResNet-18 CNN is
the costly one (it runs its whole net on every frame), the cached CNN-LSTM runs only its PilotNet
trunk (``encode``) on the new frame. Every row is a seeded, untrained model of the input size
the notebooks drive (``cnn`` at the default profile's ``cnn_input``; the trunk at PilotNet's
66x200): the cost does not depend on the weights. ``max abs diff`` is the largest difference from
eager mode over 8 seeded inputs (rad for the CNN, feature units for the trunk): not zero for any
other engine, so a closed loop run on another engine is not bit-identical to one on eager torch.
``x eager`` is the speed-up of the median over eager's.
"""
from __future__ import annotations

import copy
import statistics

import numpy as np
import torch

from lib import config
from lib.bench.models import DEFAULT_FRAMES, _time_ms
from lib.models import build_model
from lib.models.export import Trunk, onnx_runner
from lib.study.report import markdown_table

ENGINES = ("eager", "channels-last", "onnxruntime")
"""The engines timed, in table order."""


def add_arguments(parser) -> None:
    """No options beyond the shared ``--frames`` and ``--threads`` of ``python -m lib bench``."""


def _cases(cnn_input: int):
    """(label, module, example input) of every model timed."""
    cases = []
    for hw in sorted({cnn_input, 224}):
        model = build_model("cnn", input_hw=[hw, hw]).eval()
        x = torch.randn(1, 1, 3, hw, hw, generator=config.torch_generator(0, "bench-engines", hw))
        cases.append((f"cnn (ResNet-18) {hw}x{hw}", model, x))
    lstm = build_model("cnn_lstm", input_hw=config.PILOTNET_HW).eval()
    x = torch.randn(1, 3, *config.PILOTNET_HW, generator=config.torch_generator(0, "bench-engines", "trunk"))
    cases.append(("cnn_lstm trunk (encode) 66x200", Trunk(lstm).eval(), x))
    return cases


def _runners(module, x, threads: int) -> dict:
    """{engine: f(x) -> ndarray} for one module."""
    eager = lambda inp: module(inp).numpy()                               # noqa: E731
    last = _channels_last(module)
    return {"eager": eager, "channels-last": lambda inp: last(inp).numpy(),
            "onnxruntime": _torch_in(onnx_runner(module, x, threads))}


def _torch_in(run):
    """``run`` (ndarray -> ndarray) taking a tensor."""
    return lambda inp: run(inp.numpy())


def _channels_last(module):
    """A copy of ``module`` whose 4-d weights are stored channels-last (the convolutions then
    run in that layout)."""
    return copy.deepcopy(module).to(memory_format=torch.channels_last)


def main(args) -> int:
    """Print the table of ms/frame per model and engine; return 0."""
    threads = int(getattr(args, "threads", 1) or 1)
    frames = int(getattr(args, "frames", None) or DEFAULT_FRAMES)
    torch.set_num_threads(threads)
    config.seed_everything(0)
    cnn_input = config.get_profile("default").cnn_input
    rows = []
    for label, module, x in _cases(cnn_input):
        runners = _runners(module, x, threads)
        g = config.torch_generator(0, "bench-engines-check", label)
        checks = [torch.randn(x.shape, generator=g) for _ in range(8)]
        with torch.inference_mode():
            ref = [runners["eager"](c) for c in checks]
        base = None
        for engine in ENGINES:
            fn = runners[engine]
            with torch.inference_mode():
                diff = max(float(np.abs(fn(c) - r).max()) for c, r in zip(checks, ref))
            med = statistics.median(_time_ms(fn, x, frames))
            base = med if engine == "eager" else base
            rows.append({"model": label, "engine": engine, "ms/frame (median)": med,
                         "x eager": base / med, "max abs diff vs eager": diff})
    print(f"Inference engines, batch 1, {threads} thread(s), {frames} timed frames each "
          "(after 5 warm-up calls); max abs diff over 8 seeded inputs")
    print(markdown_table(rows))
    return 0
