"""What a controller costs: policy latency per frame, and export timings (TorchScript, ONNX)."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from lib import cache, config
from lib.control.policy import ModelPolicy
from lib.io import file_digest
from lib.models.checkpoint import load_checkpoint
from lib.models.export import (check_export, check_onnx, export_onnx, export_torchscript,
                               load_torchscript, onnx_session)
from lib.sim.camera import camera_views
from lib.sim.world import CarState, Observation


def policy_latency_ms(checkpoint, n: int = 60, track: str = "paper", threads: int = 1,
                      use_cache: bool = True) -> dict:
    """Inference time per frame of a checkpoint's policy on rendered frames, 1 thread, on the
    closed loop's engine (``config.POLICY_ENGINE``).

    Returns mean, median and p95 in ms over ``n`` calls (after 5 warm-up calls), buffering and
    preprocessing included: what the controller costs inside the 40 ms frame period. The first
    measurement of a checkpoint is kept in ``<checkpoint>.latency.json`` under its content hash
    and read back afterwards, so every notebook drives a model with the same delay (and finds
    its cached closed-loop runs); a retrained checkpoint is measured again.
    """
    path = Path(checkpoint)
    store = cache.JsonCache(path.with_name(path.name + ".latency.json"), tag=file_digest(path))
    key = cache.content_key(n, track, threads, config.POLICY_ENGINE)
    if use_cache:
        hit = store.get(key)
        cache.count("latency", hit=hit is not None)
        if hit is not None:
            return hit
    with config.torch_threads(threads):
        policy = ModelPolicy.from_checkpoint(checkpoint)
        views = [camera_views(track, s_frac=f) for f in np.linspace(0, 1, 8, endpoint=False)]
        state = CarState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1)
        for i in range(n + 5):
            v = views[i % len(views)]
            policy(Observation(i * config.DT, v["left"], v["right"], state))
        ms = np.asarray(policy.timings_ms[5:])
    result = {"mean_ms": float(ms.mean()), "median_ms": float(np.median(ms)),
              "p95_ms": float(np.percentile(ms, 95)), "budget_ms": 1000 * config.DT,
              "threads": threads, "engine": config.POLICY_ENGINE}
    if use_cache:
        store.put({key: result})
    return result


def drive_latency_ms(checkpoint) -> float:
    """The latency a checkpoint's policy drives the closed loop with, ms: the median of
    :func:`policy_latency_ms` (robust to a busy machine's slow calls, unlike the mean), to 0.1 ms.
    The World applies a command at the first physics step at or after publication + actuation,
    so a latency well inside one 5 ms step gives the same runs on a faster or slower CPU."""
    return round(policy_latency_ms(checkpoint)["median_ms"], 1)


def _median_ms(fn, n: int, warmup: int = 5) -> float:
    """Median wall time of ``fn()`` over ``n`` calls after ``warmup`` calls, ms."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def export_timings(checkpoint, folder: Path, n: int = 50, threads: int = 1,
                   atol: float = 1e-5) -> dict:
    """Export a checkpoint to TorchScript and ONNX in ``folder``, check both against eager mode
    (max |difference| <= ``atol`` on 4 random inputs, else CheckpointError), and time one
    forward pass on (1, T, 3, H, W) of each — eager, TorchScript, onnxruntime — in ms on
    ``threads`` thread(s): the full input, every frame through the trunk (the policy's feature
    cache is timed by :func:`policy_latency_ms`)."""
    folder = Path(folder)
    model, ckpt = load_checkpoint(checkpoint)
    model.eval()
    pre = ckpt["preprocess"]
    x = torch.randn(4, int(pre["seq_len"]), 3, *pre["input_hw"],
                    generator=config.torch_generator(0, "export-check"))
    one = x[:1]
    stem = Path(checkpoint).stem
    with config.torch_threads(threads):
        ts_path = export_torchscript(model, one, folder / f"{stem}.torchscript.pt")
        ts_diff = check_export(model, ts_path, x, atol)
        onnx_path = export_onnx(model, one, folder / f"{stem}.onnx")
        onnx_diff = check_onnx(model, onnx_path, x, atol)
        ts, _ = load_torchscript(ts_path)
        session = onnx_session(onnx_path)
        feed = {"x": one.numpy()}
        with torch.inference_mode():
            eager_ms = _median_ms(lambda: model(one), n)
            ts_ms = _median_ms(lambda: ts(one), n)
        onnx_ms = _median_ms(lambda: session.run(None, feed), n)
    return {"checkpoint": Path(checkpoint).name, "eager_ms": eager_ms, "torchscript_ms": ts_ms,
            "onnx_ms": onnx_ms, "torchscript_max_diff": ts_diff, "onnx_max_diff": onnx_diff,
            "budget_ms": 1000 * config.DT, "threads": threads}


