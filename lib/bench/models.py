"""Model inference cost: ms per frame (batch 1, eval mode) and multiply-accumulates per frame.

Run ``python -m lib bench models [--threads 1] [--frames N]``. One control frame means one
steering prediction at 25 Hz. A sequence model that recomputes runs its trunk on all T frames
each time; one that caches runs the trunk on the new frame only and reuses the features of the
previous T-1 frames (``encode`` + ``forward_features``). Goals: CNN-LSTM <= 3 ms/frame and
CNN-NODE RK4 <= 4 ms/frame on 1 thread.
"""
from __future__ import annotations

import statistics
import time

import torch

from lib import config
from lib.models import build_model, count_flops
from lib.study.report import markdown_table

DEFAULT_FRAMES = 40
"""Timed calls per row when ``--frames`` is not given (after 5 warm-up calls)."""
GOALS_MS = {"cnn_lstm": 3.0, "cnn_node rk4": 4.0}
"""Per-frame time goals, ms on 1 thread."""


def add_arguments(parser) -> None:
    """No options beyond the shared ``--frames`` and ``--threads`` of ``python -m lib bench``."""


def _cases():
    """(label, model, input, per-frame callable) for every row of the table."""
    hw = config.PILOTNET_HW
    rows = []

    def add(label, name, cached=False, **cfg):
        model = build_model(name, **cfg).eval()
        g = config.torch_generator(0, "bench-models", label)
        x = torch.randn(1, model.seq_len, 3, *model.input_hw, generator=g)
        if not cached:
            rows.append((label, model, x, model))
            return
        state = {"feats": model.encode(x.flatten(0, 1)).reshape(1, model.seq_len, -1)}

        def step(inp, model=model, state=state):
            new = model.encode(inp[:, -1]).unsqueeze(1)  # the trunk on the newest frame only
            state["feats"] = torch.cat([state["feats"][:, 1:], new], dim=1)
            return model.forward_features(state["feats"])

        rows.append((label, model, x, step))

    add("cnn 224x224", "cnn", input_hw=[224, 224])
    add("cnn 96x96", "cnn", input_hw=[96, 96])
    add("cnn_lstm 66x200 T=3 recompute", "cnn_lstm", input_hw=hw)
    add("cnn_lstm 66x200 T=3 cached", "cnn_lstm", cached=True, input_hw=hw)
    add("cnn_lstm stacked 3x66x200", "cnn_lstm", input_hw=hw, variant="stacked")
    for method in ("euler", "rk4"):
        add(f"cnn_node (a) stacked {method}", "cnn_node", input_hw=hw, mode="a", method=method)
    for method in ("euler", "rk4"):
        add(f"cnn_node (b) T=3 {method} recompute", "cnn_node", input_hw=hw, mode="b", method=method)
        add(f"cnn_node (b) T=3 {method} cached", "cnn_node", cached=True, input_hw=hw, mode="b",
            method=method)
    return rows


def _time_ms(fn, x, frames: int) -> list[float]:
    """Wall time of ``frames`` calls ``fn(x)`` after 5 warm-up calls, ms each."""
    times = []
    with torch.inference_mode():
        for _ in range(5):
            fn(x)
        for _ in range(frames):
            t0 = time.perf_counter()
            fn(x)
            times.append((time.perf_counter() - t0) * 1e3)
    return times


def main(args) -> int:
    """Print the table of ms/frame and MMAC/frame; return 0."""
    threads = int(getattr(args, "threads", 1) or 1)
    frames = int(getattr(args, "frames", None) or DEFAULT_FRAMES)
    torch.set_num_threads(threads)
    config.seed_everything(0)
    rows = []
    for label, model, x, fn in _cases():
        macs = count_flops(model, x, fn)
        times = _time_ms(fn, x, frames)
        rows.append({"model": label, "ms/frame (median)": statistics.median(times),
                     "ms/frame (min)": min(times), "MMAC/frame": macs / 1e6,
                     "params": sum(p.numel() for p in model.parameters())})
    print(f"Model inference, batch 1, eval mode, {threads} thread(s), {frames} timed frames each; "
          "MMAC = million multiply-accumulates (FLOPs ~ 2x)")
    print(markdown_table(rows))
    for key, goal in GOALS_MS.items():
        for row in rows:
            parts = key.split()
            if row["model"].startswith(parts[0]) and all(p in row["model"] for p in parts[1:]):
                verdict = "meets" if row["ms/frame (median)"] <= goal else "misses"
                print(f"{row['model']}: {row['ms/frame (median)']:.2f} ms {verdict} the "
                      f"{goal:g} ms goal")
    return 0
