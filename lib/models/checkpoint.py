"""The checkpoint format: one ``.pt`` file per trained model, safe to open with ``weights_only``.

A checkpoint is a dict of tensors and plain python values (dict, list, str, int, float, bool,
None) written by :func:`save_checkpoint` under a temporary name and renamed when complete.
Keys: ``format`` (``"racecar-il-checkpoint"``), ``format_version``, ``model_name``,
``model_cfg`` (the keyword arguments of ``lib.models.build_model``), ``state_dict``,
``preprocess`` (``input_hw``, ``mean``, ``std``, ``crop``, ``seq_len``), ``label_saturation``
(rad), ``data_description``, ``init``, ``metrics``, ``history``, ``profile``, ``torch_version``.
:func:`load_checkpoint` rebuilds the model; every problem with the file is one
:class:`~lib.errors.CheckpointError` naming it.
"""
from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch

from lib import config
from lib.errors import CheckpointError
from lib.io import atomic_path

FORMAT = "racecar-il-checkpoint"
"""Value of the ``format`` key of every checkpoint."""
FORMAT_VERSION = 1
"""Version of the checkpoint layout; bumped on an incompatible change."""
CROP_TEXT = (f"rows {config.REAL_CROP_ROWS[0]}:{config.REAL_CROP_ROWS[1]} -> "
             f"{config.REAL_SIZE}x{config.REAL_SIZE}")
"""The crop applied to 640x360 frames before the model's own resize (``preprocess["crop"]``)."""
_REQUIRED = ("model_name", "model_cfg", "state_dict", "preprocess")


def plain(value, what: str = "value"):
    """``value`` as tensors and plain python types only (numpy -> lists, tuples -> lists, Path -> str)."""
    if value is None or isinstance(value, torch.Tensor):
        return value
    for base in (bool, int, float, str):  # subclasses (TorchVersion, IntEnum...) become the base
        if isinstance(value, base):
            return base(value)
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {str(k): plain(v, f"{what}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v, what) for v in value]
    raise TypeError(f"{what}: {type(value).__name__} cannot be stored in a weights_only checkpoint")


def atomic_torch_save(obj, path: Path) -> Path:
    """``torch.save(obj)`` to ``path`` atomically (lib.io.atomic_path)."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


def save_checkpoint(path, model: torch.nn.Module, *, model_name: str, model_cfg: dict,
                    preprocess: dict, label_saturation: float | None = config.STEER_LIMIT,
                    data_description: str = "", init: str = "scratch",
                    metrics: dict | None = None, history: list | None = None,
                    profile: dict | None = None) -> Path:
    """Write ``model`` and everything needed to rebuild and feed it to ``path`` (atomically)."""
    missing = {"input_hw", "mean", "std", "seq_len"} - set(preprocess)
    if missing:
        raise CheckpointError(f"{path}: preprocess lacks {', '.join(sorted(missing))}")
    pre = {"crop": CROP_TEXT, **preprocess}
    ckpt = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model_name": str(model_name),
        "model_cfg": plain(model_cfg, "model_cfg"),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "preprocess": plain(pre, "preprocess"),
        "label_saturation": None if label_saturation is None else float(label_saturation),
        "data_description": str(data_description),
        "init": str(init),
        "metrics": plain(metrics, "metrics"),
        "history": plain(history or [], "history"),
        "profile": plain(profile, "profile"),
        "torch_version": str(torch.__version__),
    }
    return atomic_torch_save(ckpt, Path(path))


def safe_load(path) -> object:
    """``torch.load(path, weights_only=True)`` with every failure turned into a CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path}: corrupt or not a torch checkpoint (not a torch zip archive)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        inner = str(exc.__context__ or exc)
        if "Unsupported global" in inner:
            name = inner.split("GLOBAL", 1)[-1].split()[0] if "GLOBAL" in inner else "?"
            raise CheckpointError(f"{path}: refused, it holds unsafe/pickled objects ({name}); "
                                  "only tensors and plain python values are allowed") from None
        raise CheckpointError(f"{path}: corrupt checkpoint ({inner.splitlines()[0][:120]})") from None
    except Exception as exc:  # truncated zip, bad records, EOF...
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {first})") from None


def read_checkpoint(path, expect_model: str | None = None) -> dict:
    """The checkpoint dict at ``path``, checked for format, version and (optionally) model name."""
    ckpt = safe_load(path)
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a racecar-il checkpoint (no format={FORMAT!r} key)")
    version = ckpt.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version!r} is not supported "
                              f"(this code reads up to {FORMAT_VERSION})")
    missing = [k for k in _REQUIRED if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    if expect_model is not None and ckpt["model_name"] != expect_model:
        raise CheckpointError(f"{path}: holds a {ckpt['model_name']!r} model, expected {expect_model!r}")
    return ckpt


def _build_model(name: str, cfg: dict) -> torch.nn.Module:
    """``lib.models.build_model(name, **cfg)`` for a known model name."""
    from lib.models import MODEL_NAMES, build_model

    if name not in MODEL_NAMES:
        raise CheckpointError(f"unknown model name {name!r}; known: {', '.join(MODEL_NAMES)}")
    return build_model(name, **cfg)


def load_checkpoint(path, expect_model: str | None = None) -> tuple[torch.nn.Module, dict]:
    """Rebuild the model saved at ``path``: ``(model in eval mode, checkpoint dict)``."""
    ckpt = read_checkpoint(path, expect_model)
    name, cfg = ckpt["model_name"], ckpt["model_cfg"] or {}
    try:
        model = _build_model(name, cfg)
    except Exception as exc:
        raise CheckpointError(f"{path}: cannot rebuild model {name!r} with {cfg}: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    try:
        model.load_state_dict(ckpt["state_dict"])
    except Exception as exc:
        raise CheckpointError(f"{path}: weights do not fit model {name!r}: "
                              f"{str(exc).splitlines()[0][:160]}") from None
    model.eval()
    return model, ckpt
