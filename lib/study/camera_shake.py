"""Probes of the camera-motion study (:mod:`lib.study.camera_motion`): the real camera's
measured shake rendered back onto simulated frames.

- :func:`shake_frame`: one frame as a camera pitched and rolled by given angles would see it;
- :func:`shake_check`: the recorded ``pd_train`` frames shaken each frame at the measured size
  (:func:`draw_angles`), and the detector's signature on them
  (:func:`lib.study.disturbance_probe.signature`) against the real PD run's;
- :func:`shaken`: inside it every :class:`lib.sim.camera.StereoCamera` of this process renders
  each new pose shaken (both lenses share the draw); :func:`label_probe` drives the simulated PD
  inside it and measures its labels' roughness.

Probes, not models: nothing in the simulator or the recorded sets changes. The per-frame σ is
the measured per-pair change (:func:`lib.study.camera_motion.lens_agreement`'s ``signal``) over
√2: independent draws whose change from frame to frame has the measured spread; a real motion
smoother than that would shake the detector less, so the probes give an upper bound.
"""
from __future__ import annotations

import contextlib
import math
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError


def per_frame_sigma(row: dict) -> tuple[float, float]:
    """(pitch, roll) σ per frame, deg, of a :func:`lib.study.camera_motion.motion_row`."""
    return tuple(row[k]["signal"] / math.sqrt(2.0) for k in ("pitch_deg", "roll_deg"))


def draw_angles(rng: np.random.Generator, pitch_deg: float, roll_deg: float) -> tuple[float, float]:
    """One frame's (pitch, roll), deg: N(0, ``pitch_deg``) and N(0, ``roll_deg``) from ``rng``."""
    return float(rng.normal(0.0, pitch_deg)), float(rng.normal(0.0, roll_deg))


def shake_frame(frame: np.ndarray, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """A (360, 640, 3) frame as the camera pitched ``pitch_deg`` (down: the content moves up by
    fy·tan) and rolled ``roll_deg`` (content turned counter-clockwise about the principal point)
    would see it, to first order: one affine warp, edges replicated."""
    from lib.sim.camera import GEOMETRY
    M = cv2.getRotationMatrix2D((GEOMETRY.cx, GEOMETRY.cy_left), float(roll_deg), 1.0)
    M[1, 2] -= GEOMETRY.fy * math.tan(math.radians(float(pitch_deg)))
    return cv2.warpAffine(frame, M, frame.shape[1::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


@contextlib.contextmanager
def shaken(pitch_deg: float, roll_deg: float, seed: int = 0):
    """A probe: inside the block every :class:`lib.sim.camera.StereoCamera` of this process
    renders each new pose pitched and rolled by N(0, ``pitch_deg``) and N(0, ``roll_deg``) degrees
    (``make_rng(seed, "camera-shake")``; both lenses of one pose share the draw: the rig is
    rigid), after the frame is drawn (the bumper moves with it). Restored on exit."""
    from lib.sim import camera as cam
    for name, v in (("pitch", pitch_deg), ("roll", roll_deg)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 5.0):
            raise ConfigError(f"shaken: {name} {v!r} deg outside 0..5")
    original, rng, last = cam.StereoCamera.render, config.make_rng(seed, "camera-shake"), {}

    def render(self, x, y, yaw, *args, **kwargs):
        frame = original(self, x, y, yaw, *args, **kwargs)
        if last.get("pose") != (x, y, yaw):
            last["pose"], last["angles"] = (x, y, yaw), draw_angles(rng, pitch_deg, roll_deg)
        return shake_frame(frame, *last["angles"])

    cam.StereoCamera.render = render
    try:
        yield
    finally:
        cam.StereoCamera.render = original


def label_probe(row: dict, frames: int = 400, seeds=(0, 1, 2), record_seed: int = 0) -> list[dict]:
    """What the measured shake of ``row`` (a real run's
    :func:`lib.study.camera_motion.motion_row`; σ per frame = the per-pair change over √2) does to
    the simulated PD's labels: the probes' PD sets (:func:`lib.study.tape_ahead.pd_probe_runs`,
    ``frames`` per direction, recording seed ``record_seed``) recorded as calibrated, then inside :func:`shaken` once per shake seed of
    ``seeds`` -> per run the pooled label statistics (:func:`lib.study.realstats.label_stats`)
    and the detector's e jitter on the left frames in the real files' format
    (:func:`lib.study.timing_study.detector_jitter`)."""
    import tempfile
    from lib.study.experts import pool_stats
    from lib.study.format_study import real_format
    from lib.study.realstats import label_stats
    from lib.study.tape_ahead import pd_probe_runs
    from lib.study.timing_study import detector_jitter
    pitch, roll = per_frame_sigma(row)
    runs = [("as calibrated", None, 0.0, 0.0)] + [(f"the shake of the {row['source']}, draw {k}", k, pitch, roll)
                                                  for k in seeds]
    out = []
    for name, seed, p, r in runs:
        stats, jit = [], []
        with tempfile.TemporaryDirectory(prefix="camera-shake-") as tmp, shaken(p, r, seed or 0):
            for _, stamps, labels, images in pd_probe_runs(Path(tmp), frames, record_seed):
                stats.append(label_stats(stamps, labels))
                jit.append(detector_jitter(real_format(images), stamps, real=True)["robust_sd_d2_px"])
        pooled = pool_stats(stats)
        out.append({"probe": name, "seed": seed, "pitch_deg": p, "roll_deg": r, "mean_abs_rate": pooled["mean_abs_rate"],
                    "ac_0.2s": pooled["ac_0.2s"], "std": pooled["std"], "e_jitter_px": float(np.mean(jit))})
    return out


def shake_check(row: dict, frames: int = 600, seeds=(0, 1, 2), real_root=None) -> list[dict]:
    """The detector's signature (:func:`lib.study.disturbance_probe.signature`) on the first
    ``frames`` left frames of the recorded ``pd_train``: as they are, and once per seed of
    ``seeds`` pitched and rolled each frame (:func:`shake_frame`, ``make_rng(seed,
    "camera-shake")`` as :func:`shaken`) by N(0, σ) with σ = the measured per-pair change of
    ``row`` (a real run's :func:`lib.study.camera_motion.motion_row`) over √2 — independent draws
    whose change from frame to frame has the measured spread (smoother real motion would shake
    the detector less: an upper bound); first the real PD run's left lens (with ``real_root``).
    The signature's jitters move in steps (e is found to half a pixel), so one draw can land a
    step either way: the draws show how far."""
    from lib.data.real import read_real_folder
    from lib.data.sources import load_logs
    from lib.study.disturbance_probe import signature
    from lib.study.format_study import real_format
    from lib.study.recording import ensure_datasets
    pitch, roll = per_frame_sigma(row)
    log = load_logs(ensure_datasets(config.get_profile())["pd_train"][:1], "left")[0]
    order = np.argsort(log.stamps_ns, kind="stable")[:frames]
    images, stamps = log.images[order], log.stamps_ns[order] / 1e9
    rows = [{"source": "sim pd_train", "seed": None, "pitch_deg": 0.0, "roll_deg": 0.0,
             **signature(real_format(images), stamps)}]
    for seed in seeds:
        rng = config.make_rng(seed, "camera-shake")
        moved = real_format(np.stack([shake_frame(im, *draw_angles(rng, pitch, roll)) for im in images]))
        rows.append({"source": f"sim pd_train + the shake of the {row['source']}, draw {seed}", "seed": seed,
                     "pitch_deg": pitch, "roll_deg": roll, **signature(moved, stamps)})
    if real_root:
        real = read_real_folder(Path(real_root) / config.REAL_TRAIN_DIRS[0], "left")
        o = np.argsort(real.stamps_ns, kind="stable")
        rows.insert(0, {"source": "real PD run", "seed": None, "pitch_deg": None, "roll_deg": None,
                        **signature(real.images[o], real.stamps_ns[o] / 1e9)})
    return rows


def shake_table(rows: list[dict]) -> list[dict]:
    """:func:`shake_check`'s rows as the notebook's table."""
    f = lambda v, d=2: "" if v is None else f"{v:.{d}f}"   # noqa: E731
    return [{"frames": r["source"], "pitch σ deg": f(r["pitch_deg"], 3), "roll σ deg": f(r["roll_deg"], 3),
             "e jitter px": f(r["e_jitter_px"]), "top row": f(r["top_row"], 0),
             "top-row jitter px": f(r["top_row_jitter_px"]), "tape S jitter": f(r["tape_s_jitter"]),
             "r e ~ top row": f(r["r_e_top"]), "r centre 310 ~ 350": f(r["r_centre310_350"])}
            for r in rows]


def label_table(rows: list[dict], real: dict | None = None, shake: list[dict] | None = None) -> list[dict]:
    """:func:`label_probe`'s rows as the notebook's table, after the real PD run's label
    statistics ``real`` (:func:`lib.study.realstats.label_stats`; None: no real row) with its e
    jitter from the ``shake`` rows (:func:`shake_check`'s, when they hold the real PD run)."""
    jit = next((f"{r['e_jitter_px']:.2f}" for r in shake or () if r["source"] == "real PD run"), "")
    out = [{"labels": "real PD run", "pitch σ deg": "", "roll σ deg": "", "rate rad/s": f"{real['mean_abs_rate']:.2f}",
            "ac 0.2 s": f"{real['ac_0.2s']:.2f}", "e jitter px (stored format)": jit}] if real else []
    return out + [{"labels": f"sim PD, {r['probe']}", "pitch σ deg": f"{r['pitch_deg']:.3f}",
                   "roll σ deg": f"{r['roll_deg']:.3f}", "rate rad/s": f"{r['mean_abs_rate']:.2f}",
                   "ac 0.2 s": f"{r['ac_0.2s']:.2f}", "e jitter px (stored format)": f"{r['e_jitter_px']:.2f}"}
                  for r in rows]
