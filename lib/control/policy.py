"""A trained model as a simulator controller: :class:`ModelPolicy`.

It feeds live 640x360 frames through exactly the offline preprocessing (``to_real_format`` ->
``resize_frame`` -> ``normalize`` of :mod:`lib.data.dataset`), buffers the model's ``seq_len``
frames, saturates the output to the checkpoint's steering limit and times every step. The
network runs on onnxruntime by default (``config.POLICY_ENGINE``; ``engine="eager"``: torch).
"""
from __future__ import annotations

import collections
import time
from pathlib import Path

import numpy as np
import torch

from lib import config
from lib.data.dataset import normalize, resize_frame, to_real_format
from lib.errors import ConfigError, DataError
from lib.models.checkpoint import load_checkpoint
from lib.models.export import Trunk, onnx_runner

ENGINES = ("eager", "onnxruntime")
"""How a policy runs its network: eager torch, or onnxruntime (the trunk of a model with per-frame
features, else the whole model; ≈ 3x faster for the ResNet-18, outputs equal to eager mode up to
float rounding, ``python -m lib bench engines``)."""


class ModelPolicy:
    """A trained model as a simulator controller: ``policy(obs) -> steering (rad)``.

    Sequence models see the last ``seq_len`` frames, oldest first; at the start (and after
    :meth:`reset`) the buffer is filled by repeating the first frame, so the first command
    needs no warm-up. Models with per-frame trunk features (``frame_features``) buffer those
    (T, 50) instead of frames, so each call runs the trunk once (``encode`` + ``forward_features``,
    equal to ``model(x)`` up to float rounding); the stacked layout re-runs its trunk each call.
    ``engine`` (:data:`ENGINES`) runs the trunk, or the whole model when there is no feature cache,
    on onnxruntime (one thread) or eager torch. ``timings_ms`` holds the wall time of every call
    (preprocessing and forward pass), ms.
    """

    def __init__(self, model: torch.nn.Module, preprocess: dict, lens: str = "left",
                 saturation: float | None = config.STEER_LIMIT, name: str = "model",
                 engine: str = config.POLICY_ENGINE):
        if lens not in ("left", "right"):
            raise DataError(f"ModelPolicy: lens must be 'left' or 'right', not {lens!r}")
        if engine not in ENGINES:
            raise ConfigError(f"ModelPolicy: engine must be one of {', '.join(ENGINES)}, not {engine!r}")
        self.model = model.eval()
        self.lens = lens
        self.cameras = (lens,)
        self.name = name
        self.input_hw = tuple(int(v) for v in preprocess["input_hw"])
        self.seq_len = int(preprocess["seq_len"])
        self.mean = np.asarray(preprocess["mean"], np.float32)
        self.std = np.asarray(preprocess["std"], np.float32)
        self.saturation = saturation
        self.cache_features = bool(getattr(model, "frame_features", False)) and self.seq_len > 1
        """Sequence models with per-frame features keep the last seq_len trunk features, not frames."""
        self._buffer: collections.deque = collections.deque(maxlen=self.seq_len)
        self.timings_ms: list[float] = []
        self.engine = engine
        self._run = None   # onnxruntime: the trunk (cached features) or the whole model
        if engine == "onnxruntime":
            h, w = self.input_hw
            if self.cache_features:
                self._run = onnx_runner(Trunk(self.model), torch.zeros(1, 3, h, w))
            else:
                self._run = onnx_runner(self.model, torch.zeros(1, self.seq_len, 3, h, w))

    @classmethod
    def from_checkpoint(cls, path, lens: str = "left", expect_model: str | None = None,
                        engine: str = config.POLICY_ENGINE) -> "ModelPolicy":
        """The policy of the checkpoint at ``path`` (its preprocessing and saturation)."""
        model, ckpt = load_checkpoint(path, expect_model)
        return cls(model, ckpt["preprocess"], lens=lens, saturation=ckpt.get("label_saturation"),
                   name=f"{ckpt['model_name']}:{Path(path).name}", engine=engine)

    def reset(self) -> None:
        """Forget the frame buffer and the timings (a new run)."""
        self._buffer.clear()
        self.timings_ms.clear()

    @property
    def mean_ms(self) -> float:
        """Mean wall time per call, ms (nan before the first call)."""
        return float(np.mean(self.timings_ms)) if self.timings_ms else float("nan")

    def preprocess(self, frame: np.ndarray) -> torch.Tensor:
        """A live (360, 640, 3) uint8 BGR frame (or a 224x224 one) -> the model input (3, h, w) float32."""
        small = resize_frame(to_real_format(frame), self.input_hw)
        return torch.from_numpy(np.ascontiguousarray(normalize(small, self.mean, self.std)))

    def __call__(self, obs) -> float:
        """Steering angle (rad, saturated) for an Observation (or a bare BGR frame)."""
        t0 = time.perf_counter()
        frame = obs if isinstance(obs, np.ndarray) else getattr(obs, self.lens)
        if frame is None:
            raise DataError(f"{self.name}: the observation has no {self.lens!r} frame")
        with torch.no_grad(), torch.inference_mode():
            x = self.preprocess(frame)
            if self.cache_features:           # the trunk runs on the newest frame only
                x = (self.model.encode(x[None]) if self._run is None
                     else torch.from_numpy(self._run(x[None].numpy())))[0]
            if not self._buffer:
                self._buffer.extend([x] * self.seq_len)
            else:
                self._buffer.append(x)
            batch = torch.stack(tuple(self._buffer))[None]
            if self.cache_features:
                out = self.model.forward_features(batch)
            else:
                out = self.model(batch) if self._run is None else self._run(batch.numpy())
            u = float(out.reshape(-1)[0])
        if self.saturation is not None:
            u = float(np.clip(u, -self.saturation, self.saturation))
        self.timings_ms.append((time.perf_counter() - t0) * 1e3)
        return u
