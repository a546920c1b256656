"""The checkpoint format: one ``.pt`` file per trained model, safe to open with ``weights_only``.

A checkpoint is a dict of tensors and plain python values (dict, list, str, int, float, bool,
None) written by :func:`save_checkpoint` under a temporary name and renamed when complete.
Keys: ``format`` (``"racecar-il-checkpoint"``), ``format_version``, ``model_name``,
``model_cfg`` (the keyword arguments of ``lib.models.build_model``), ``state_dict``,
``preprocess`` (``input_hw``, ``mean``, ``std``, ``crop``, ``seq_len``), ``label_saturation``
(rad), ``data_description``, ``init``, ``metrics``, ``history``, ``profile``, ``torch_version``,
``run_id`` (the training run that wrote it, or None). :func:`read_checkpoint` checks the whole
schema (:func:`validate_checkpoint`) and :func:`load_checkpoint` rebuilds the model; every
problem with the file is one :class:`~lib.errors.CheckpointError` naming it and the field.
"""
from __future__ import annotations

import math
import numbers
import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch

from lib import config
from lib.errors import CheckpointError
from lib.io import atomic_path
from lib.models import MODEL_NAMES, build_model

FORMAT = "racecar-il-checkpoint"
"""Value of the ``format`` key of every checkpoint."""
FORMAT_VERSION = 1
"""Version of the checkpoint layout; bumped on an incompatible change."""
CROP_TEXT = (f"rows {config.REAL_CROP_ROWS[0]}:{config.REAL_CROP_ROWS[1]} -> "
             f"{config.REAL_SIZE}x{config.REAL_SIZE}")
"""The crop applied to 640x360 frames before the model's own resize (``preprocess["crop"]``)."""
_REQUIRED = ("model_name", "model_cfg", "state_dict", "preprocess")
LAST_SUFFIX = ".last.pt"
"""Suffix of the resumable training state next to a checkpoint (``x.pt`` -> ``x.last.pt``)."""
TRAIN_STATE_FORMAT = "racecar-il-train-state"
"""Value of the ``format`` key of a resumable training state (:mod:`lib.learning.train`)."""
HW_RANGE = (8, 1024)
"""Allowed input height and width of a checkpoint, pixels (each side)."""
SEQ_LEN_RANGE = (1, 16)
"""Allowed sequence length of a checkpoint, frames."""
MAX_SATURATION = math.pi / 2
"""Largest allowed label saturation, rad (a steering wheel turned a quarter turn)."""
MAX_ODE_STEPS = 1000
"""Largest allowed ode_time / step_size of a CNN-NODE checkpoint (solver steps per frame)."""
MIN_STD = 1e-3
"""Smallest allowed z-score std, grey levels (below it the z-scores overflow the features)."""


def last_state_path(out) -> Path:
    """The resumable state that belongs to the checkpoint ``out`` (``x.pt`` -> ``x.last.pt``)."""
    return Path(out).with_suffix(LAST_SUFFIX)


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
                    profile: dict | None = None, run_id: str | None = None) -> Path:
    """Write ``model`` and everything needed to rebuild and feed it to ``path`` (atomically).

    ``run_id`` names the training run that wrote it (its resumable state carries the same id).
    """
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
        "run_id": None if run_id is None else str(run_id),
    }
    return atomic_torch_save(ckpt, Path(path))


def _refusal(path: Path, inner: str) -> CheckpointError:
    """The error for a file that torch's weights_only unpickler would not open."""
    what = inner.split("GLOBAL", 1)[-1].split()[0] if "GLOBAL" in inner else inner.splitlines()[0][:80]
    return CheckpointError(f"{path}: refused: not a plain tensor checkpoint (weights_only): it holds "
                           f"unsafe/pickled objects ({what}); only tensors and plain python values "
                           "are allowed")


def safe_load(path) -> object:
    """``torch.load(path, weights_only=True)`` with every failure turned into a CheckpointError."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder, not a checkpoint file")
    if not path.is_file():
        last = last_state_path(path) if path.suffix == ".pt" else None
        hint = (f"; {last.name} beside it is an unfinished training state: resume it with "
                f"`python -m lib train --out {path}` (same options)") if last and last.is_file() else ""
        raise CheckpointError(f"{path}: no such checkpoint file{hint}")
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as f:
            head = f.read(2)
        if head[:1] == b"\x80":  # a pickle stream (PROTO opcode): torch.load would unpickle it
            raise CheckpointError(f"{path}: refused: not a plain tensor checkpoint (weights_only): a "
                                  "bare pickle stream, not a torch zip archive")
        raise CheckpointError(f"{path}: corrupt or not a torch checkpoint (not a torch zip archive)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        inner = str(exc.__context__ or exc)
        if "Weights only load failed" in str(exc) or "GLOBAL" in inner or "Unsupported" in inner:
            raise _refusal(path, inner) from None
        raise CheckpointError(f"{path}: corrupt checkpoint ({inner.splitlines()[0][:120]})") from None
    except Exception as exc:  # truncated zip, bad records, EOF...
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {first})") from None


def read_checkpoint(path, expect_model: str | None = None) -> dict:
    """The checkpoint dict at ``path``, checked for format, version, schema and (optionally) model.

    The schema check (:func:`validate_checkpoint`) runs before anything is built or fed.
    """
    ckpt = safe_load(path)
    if isinstance(ckpt, dict) and ckpt.get("format") == TRAIN_STATE_FORMAT:
        raise CheckpointError(f"{path}: a resumable training state, not a checkpoint; its model is "
                              f"{Path(str(path).removesuffix(LAST_SUFFIX) + '.pt')} (resume training "
                              "with the same --out to finish it)")
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a racecar-il checkpoint (no format={FORMAT!r} key)")
    version = ckpt.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version!r} is not supported "
                              f"(this code reads up to {FORMAT_VERSION})")
    missing = [k for k in _REQUIRED if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    validate_checkpoint(path, ckpt)
    if expect_model is not None and ckpt["model_name"] != expect_model:
        raise CheckpointError(f"{path}: holds a {ckpt['model_name']!r} model, expected {expect_model!r}")
    return ckpt


def _short(value) -> str:
    """``repr(value)``, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _bad(path, field: str, problem: str) -> CheckpointError:
    return CheckpointError(f"{path}: bad checkpoint field {field}: {problem}")


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _check_int(path, field: str, value, lo: int, hi: int) -> None:
    if not _is_int(value) or not lo <= value <= hi:
        raise _bad(path, field, f"{_short(value)} is not an integer in {lo}..{hi}")


def _check_hw(path, field: str, value) -> None:
    lo, hi = HW_RANGE
    if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(map(_is_int, value))):
        raise _bad(path, field, f"{_short(value)} is not a [height, width] pair of integers")
    if not all(lo <= v <= hi for v in value):
        raise _bad(path, field, f"{list(value)}: each side must be in {lo}..{hi} px")


def _check_triple(path, field: str, value, lo: float, hi: float) -> None:
    if not (isinstance(value, (list, tuple)) and len(value) == 3):
        raise _bad(path, field, f"{_short(value)} is not a list of 3 numbers (B, G, R)")
    for v in value:
        if not _is_real(v) or not lo <= v <= hi:
            raise _bad(path, field, f"{_short(value)}: each value must be a finite number in "
                       f"[{lo:g}, {hi:g}] grey levels")


def _check_model_cfg(path, cfg) -> None:
    if cfg is None:
        return
    if not isinstance(cfg, dict) or not all(isinstance(k, str) for k in cfg):
        raise _bad(path, "model_cfg", f"{_short(cfg)} is not a dict of keyword arguments")
    if "input_hw" in cfg:
        _check_hw(path, "model_cfg.input_hw", cfg["input_hw"])
    if "seq_len" in cfg:
        _check_int(path, "model_cfg.seq_len", cfg["seq_len"], *SEQ_LEN_RANGE)
    for key in ("step_size", "ode_time"):
        if key in cfg and not (_is_real(cfg[key]) and cfg[key] > 0):
            raise _bad(path, f"model_cfg.{key}", f"{_short(cfg[key])} is not a finite time > 0 s")
    if "step_size" in cfg and "ode_time" in cfg and cfg["ode_time"] / cfg["step_size"] > MAX_ODE_STEPS:
        raise _bad(path, "model_cfg.step_size", f"ode_time / step_size = "
                   f"{cfg['ode_time'] / cfg['step_size']:.3g} solver steps (at most {MAX_ODE_STEPS})")


def _check_state_dict(path, sd) -> None:
    if not isinstance(sd, dict) or not sd:
        raise _bad(path, "state_dict", f"{type(sd).__name__} is not a non-empty dict of tensors")
    for key, t in sd.items():
        if not isinstance(key, str) or not isinstance(t, torch.Tensor):
            raise _bad(path, f"state_dict[{_short(key)}]", f"a {type(t).__name__}, not a tensor")
        if (t.is_floating_point() or t.is_complex()) and not bool(torch.isfinite(t).all()):
            raise _bad(path, f"state_dict[{key!r}]", "holds NaN or infinite values")


def _check_preprocess(path, pre) -> None:
    if not isinstance(pre, dict):
        raise _bad(path, "preprocess", f"{_short(pre)} is not a dict")
    missing = [k for k in ("input_hw", "mean", "std", "seq_len") if k not in pre]
    if missing:
        raise _bad(path, "preprocess", f"lacks {', '.join(missing)}")
    _check_hw(path, "preprocess.input_hw", pre["input_hw"])
    _check_int(path, "preprocess.seq_len", pre["seq_len"], *SEQ_LEN_RANGE)
    _check_triple(path, "preprocess.mean", pre["mean"], 0.0, 255.0)
    _check_triple(path, "preprocess.std", pre["std"], MIN_STD, 255.0)
    if not isinstance(pre.get("crop", ""), str):
        raise _bad(path, "preprocess.crop", f"{_short(pre['crop'])} is not a text")


def validate_checkpoint(path, ckpt: dict) -> None:
    """Check every field of a checkpoint dict (types, shapes, finiteness, ranges) before use.

    A CheckpointError names ``path`` and the first bad field: input sizes in HW_RANGE, seq_len
    in SEQ_LEN_RANGE, mean in [0, 255] and std in [MIN_STD, 255] grey levels (3 finite values
    each), label_saturation finite in (0, MAX_SATURATION] or None, finite weights.
    """
    if not isinstance(ckpt["model_name"], str):
        raise _bad(path, "model_name", f"{_short(ckpt['model_name'])} is not a text")
    _check_model_cfg(path, ckpt["model_cfg"])
    _check_preprocess(path, ckpt["preprocess"])
    sat = ckpt.get("label_saturation")
    if sat is not None and not (_is_real(sat) and 0 < sat <= MAX_SATURATION):
        raise _bad(path, "label_saturation", f"{_short(sat)} is not None or a finite angle in "
                   f"(0, {MAX_SATURATION:.4f}] rad")
    for key in ("data_description", "init", "run_id", "torch_version"):
        if ckpt.get(key) is not None and not isinstance(ckpt[key], str):
            raise _bad(path, key, f"{_short(ckpt[key])} is not a text")
    for key, kind in (("metrics", dict), ("profile", dict), ("history", list)):
        if ckpt.get(key) is not None and not isinstance(ckpt[key], kind):
            raise _bad(path, key, f"{_short(ckpt[key])} is not a {kind.__name__}")
    _check_state_dict(path, ckpt["state_dict"])


def _build_model(name: str, cfg: dict) -> torch.nn.Module:
    """``lib.models.build_model(name, **cfg)`` for a known model name."""
    if name not in MODEL_NAMES:
        raise CheckpointError(f"unknown model name {name!r}; known: {', '.join(MODEL_NAMES)}")
    return build_model(name, **cfg)


def _state_dict_mismatch(model: torch.nn.Module, sd: dict) -> str | None:
    """The first missing, unexpected or mis-shaped tensor of ``sd`` for ``model``, or None."""
    want = model.state_dict()
    for key, t in want.items():
        if key not in sd:
            return f"missing tensor {key!r}"
        if tuple(sd[key].shape) != tuple(t.shape):
            return (f"tensor {key!r} has shape {list(sd[key].shape)}, the model expects "
                    f"{list(t.shape)}")
    extra = [k for k in sd if k not in want]
    return f"unexpected tensor {extra[0]!r}" if extra else None


def load_checkpoint(path, expect_model: str | None = None) -> tuple[torch.nn.Module, dict]:
    """Rebuild the model saved at ``path``: ``(model in eval mode, checkpoint dict)``."""
    ckpt = read_checkpoint(path, expect_model)
    name, cfg = ckpt["model_name"], ckpt["model_cfg"] or {}
    try:
        model = _build_model(name, cfg)
    except Exception as exc:
        raise CheckpointError(f"{path}: cannot rebuild model {name!r} with {cfg}: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    pre = ckpt["preprocess"]
    for key in ("input_hw", "seq_len"):
        have = getattr(model, key, None)
        if have is not None and (list(have) if key == "input_hw" else have) != pre[key]:
            raise _bad(path, f"preprocess.{key}", f"{pre[key]} does not match the model's {_short(have)}")
    problem = _state_dict_mismatch(model, ckpt["state_dict"])
    if problem:
        raise CheckpointError(f"{path}: weights do not fit model {name!r}: {problem}")
    try:
        model.load_state_dict(ckpt["state_dict"])
    except Exception as exc:
        raise CheckpointError(f"{path}: weights do not fit model {name!r}: "
                              f"{str(exc).splitlines()[0][:160]}") from None
    model.eval()
    return model, ckpt
