"""Camera calibration from the real frames (issue 12): a flat-floor pinhole fit to the red tape.

Measurements (lib.study.calibration_features): per crop row of straight frames, the tape's FWHM
centre and width in 640x360 coordinates (the 224x224 crop mapping is modelled there), and the
black border lines.

Model, per lens (rows v, columns u of the 640x360 frame, f = fx = fy, cx = 320, cy = 180, pitch
set by the horizon row v_h: θ = atan((cy − v_h)/f), height h)::

    b = (v − cy)/f,  den = sin θ + b cos θ,  c2 = cos θ − b sin θ
    tape of a straight, X = x0 + Z tan ψ (x0 lateral offset from the lens, ψ its heading):
    centre  u_c(v) = cx + f den x0 / h + f c2 tan ψ
    width   w(v)   = f den W / (h cos ψ) + c_w          (W tape width, c_w the blur's widening, px)
    right lens: x0_R = x0_L − B, same ψ, its own horizon row v_hR

Per frame (x0, tan ψ) are solved in closed form for given globals (variable projection); the
globals (h, v_h, v_hR, W, c_w) by ``scipy.optimize.least_squares`` on the centre residuals plus
0.5 × the width residuals (rows with a width >= 11 px). The baseline is fixed to
``config.ZED_BASELINE`` (the one metric length known well); uncertainties are a frame bootstrap
(statistical only; the spread between model variants is larger, see docs/DECISIONS.md).

Not identifiable here, and so reported, not fitted:

- **fx**: for a near-level camera f enters straight floor lines only as f·tan ψ (absorbed per
  frame) and through tan θ = (cy − v_h)/f. On frames rendered at known parameters, refitting with
  f = 280 or 420 changes the cost by < 0.01 % (:attr:`CameraFit.fx_check`). On the real frames
  the cost does fall with f, and a free f runs off to ≈ 900 px (a 39° field of view, impossible
  for the ZED's ≈ 85°): the model's misfit on the real frames, not a measurement. fx stays the
  ZED-spec prior (lib.sim.camera.FX), and the file says so;
- the lenses' absolute lateral offsets (only their difference, the baseline, is observable) and
  the camera's yaw (confounded with each frame's heading);
- the absolute pitch is weakly determined on the real frames (the stereo fit and the border
  vanishing points disagree by 20-30 px), see :func:`border_horizon`.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from lib import config
from lib.data.real import scan_real_folder
from lib.errors import ConfigError
from lib.io import atomic_write
from lib.sim import camera
from lib.sim.calib import SCHEMA, geometry_from, parse_calibration, without_sheen
from lib.sim.track import load_track
from lib.study.calibration_features import (JPEG_QUALITY, MIN_WIDTH_PX, border_vanishing_rows,
                                            check_fit_folder, frame_features, stereo_pairs, to_crop)
from lib.study import tape_sheen
from lib.study.realstats import calibration_sections, folder_latency, folder_stats

CX, CY = 320.0, 180.0
"""Principal point assumed by the fit (the ZED's rectified centre at 640x360), px."""
GLOBALS = ("h", "vh", "vhR", "W", "cw")
"""The fitted globals: height m, horizon row left / right px, tape width m, FWHM offset px."""
START = {"h": 0.22, "vh": 180.0, "vhR": 180.0, "W": 0.05, "cw": 0.0}
"""Start values of the fit."""
WIDTH_WEIGHT = 0.5
"""Weight of the width residuals against the centre residuals."""


class StereoTapeModel:
    """The flat-floor model over stereo observations [(rows_L, rows_R)], rows (n, 3) = v, u, w.

    ``fixed`` holds the fixed values (B baseline m, f px, and any global not in ``free``)."""

    def __init__(self, pairs: list, fixed: dict):
        if not pairs:
            raise ConfigError("no straight stereo pairs to fit")
        self.pairs, self.fixed = pairs, dict(fixed)

    def params(self, g, free) -> dict:
        p = dict(START)
        p.update(self.fixed)
        p.update(zip(free, g))
        return p

    @staticmethod
    def geometry(v: np.ndarray, vh: float, f: float):
        th = math.atan((CY - vh) / f)
        b = (v - CY) / f
        return math.sin(th) + b * math.cos(th), math.cos(th) - b * math.sin(th)

    def frame(self, p: dict, pair) -> tuple:
        """One pair: (centre residuals, width residuals, x0 m, ψ rad)."""
        h, f, B = p["h"], p["f"], p["B"]
        A, y, parts = [], [], []
        for rows, shift, vh in ((pair[0], 0.0, p["vh"]), (pair[1], -B, p["vhR"])):
            v, u, w = rows.T
            den, c2 = self.geometry(v, vh, f)
            A.append(np.c_[f * den / h, f * c2])
            y.append(u - CX - f * den * shift / h)
            parts.append((w, den))
        A, y = np.vstack(A), np.concatenate(y)
        sol = np.linalg.lstsq(A, y, rcond=None)[0]
        cpsi = 1.0 / math.sqrt(1.0 + sol[1] ** 2)
        rw = np.concatenate([w[w >= MIN_WIDTH_PX] - p["cw"] - f * den[w >= MIN_WIDTH_PX] * p["W"] / (h * cpsi)
                             for w, den in parts])
        return y - A @ sol, rw, float(sol[0]), math.atan(sol[1])

    def residuals(self, g, free) -> np.ndarray:
        p = self.params(g, free)
        out = []
        for pair in self.pairs:
            rc, rw, _, _ = self.frame(p, pair)
            out += [rc, WIDTH_WEIGHT * rw]
        return np.concatenate(out)

    def solve(self, free=GLOBALS, x0=None):
        """least_squares over ``free`` -> (result, params dict, per-pair [(rms_c, rms_w, x0, ψ)])."""
        x0 = [START[k] if k not in self.fixed else self.fixed[k] for k in free] if x0 is None else x0
        r = least_squares(self.residuals, x0, args=(tuple(free),), x_scale="jac", method="trf")
        p = self.params(r.x, free)
        per = []
        for pair in self.pairs:
            rc, rw, x, psi = self.frame(p, pair)
            rms_w = float(np.sqrt(np.mean(rw ** 2))) if len(rw) else np.nan
            per.append((float(np.sqrt(np.mean(rc ** 2))), rms_w, x, psi))
        return r, p, np.array(per)


@dataclass
class CameraFit:
    """The fitted camera and its evidence (every length in m, every row/column in 640x360 px)."""

    values: dict
    """height_m, horizon_row_left/right, pitch_deg_left/right, tape_width_m, width_offset_px."""
    sd: dict
    """Bootstrap standard deviations of ``values`` (over frames, statistical only)."""
    fixed: dict
    """Values not fitted: baseline_m (config.ZED_BASELINE), fx_px (prior, not identifiable), cx, cy."""
    rms_centre_px: float
    """Rms of the centre residuals over all rows, px."""
    rms_width_px: float
    """Rms of the width residuals, px."""
    n_pairs: int
    """Straight stereo pairs fitted."""
    folders: list
    """The folders the fit used (names)."""
    n_frames: dict = field(default_factory=dict)
    """Frames read, with tape features, straight, per folder."""
    border_horizon: dict = field(default_factory=dict)
    """The independent horizon estimate per lens from the border lines (:func:`border_horizon`)."""
    fx_check: dict = field(default_factory=dict)
    """Refits with fx fixed at other values: cost and height (fx is not identifiable)."""
    width_anchor: dict = field(default_factory=dict)
    """The alternative scale anchor: tape width fixed, baseline fitted."""
    heading_deg: list = field(default_factory=list)
    """Mean and sd of the per-pair tape heading ψ (deg)."""
    renderer_width: dict = field(default_factory=dict)
    """The tape width refitted in the renderer's geometry (:func:`renderer_width`)."""

    def to_json(self) -> str:
        """The fit as a JSON string."""
        return json.dumps(asdict(self), indent=1, default=float)


def _values(p: dict) -> dict:
    f = p["f"]
    return {"height_m": float(p["h"]), "horizon_row_left": float(p["vh"]), "horizon_row_right": float(p["vhR"]),
            "pitch_deg_left": math.degrees(math.atan((CY - p["vh"]) / f)),
            "pitch_deg_right": math.degrees(math.atan((CY - p["vhR"]) / f)),
            "tape_width_m": float(p["W"]), "width_offset_px": float(p["cw"])}


def fit_pairs(pairs: list, baseline: float = config.ZED_BASELINE, fx: float = camera.FX, boot: int = 12,
              seed: int = 0, checks: bool = True) -> CameraFit:
    """Fit the globals to stereo pairs [(rows_L, rows_R)] with the baseline and fx fixed.

    ``boot`` bootstrap replicates over pairs (0: none); ``checks`` adds the fx refits and the
    tape-width-anchored variant."""
    fixed = {"B": float(baseline), "f": float(fx)}
    model = StereoTapeModel(pairs, fixed)
    r, p, per = model.solve()
    rng = config.make_rng(seed, "calibration-bootstrap")
    reps = []
    for _ in range(boot):
        idx = rng.integers(0, len(pairs), len(pairs))
        rb = StereoTapeModel([pairs[i] for i in idx], fixed).solve(x0=r.x)[1]
        reps.append(_values(rb))
    sd = {k: float(np.std([v[k] for v in reps])) for k in reps[0]} if reps else {}
    fit = CameraFit(values=_values(p), sd=sd,
                    fixed={"baseline_m": float(baseline), "fx_px": float(fx), "fx_is_prior": True, "cx": CX, "cy": CY},
                    rms_centre_px=float(np.sqrt(np.mean(per[:, 0] ** 2))),
                    rms_width_px=float(np.sqrt(np.nanmean(per[:, 1] ** 2))), n_pairs=len(pairs), folders=[],
                    heading_deg=[float(np.degrees(per[:, 3]).mean()), float(np.degrees(per[:, 3]).std())])
    if checks:
        rms = math.sqrt(2 * r.cost / len(r.fun))
        for f in (0.8 * fx, 1.2 * fx):
            rf, pf, _ = StereoTapeModel(pairs, {"B": float(baseline), "f": f}).solve(x0=r.x)
            fit.fx_check[f"{f:.0f}"] = {"cost_ratio": float(rf.cost / r.cost),
                                        "rms_change_px": float(math.sqrt(2 * rf.cost / len(rf.fun)) - rms),
                                        "height_m": float(pf["h"]),
                                        "tape_width_m": float(pf["W"])}
        rf, pf, _ = StereoTapeModel(pairs, {"B": float(baseline)}).solve(free=GLOBALS + ("f",), x0=list(r.x) + [fx])
        fit.fx_check["free"] = {"fx_px": float(pf["f"]), "cost_ratio": float(rf.cost / r.cost),
                                "height_m": float(pf["h"]), "used": False}
        rw_, pw, _ = StereoTapeModel(pairs, {"W": 0.05, "f": float(fx)}).solve(
            free=("h", "vh", "vhR", "B", "cw"), x0=[p["h"], p["vh"], p["vhR"], baseline, p["cw"]])
        fit.width_anchor = {"tape_width_m_fixed": 0.05, "baseline_m_fitted": float(pw["B"]), "height_m": float(pw["h"]),
                            "cost_ratio": float(rw_.cost / r.cost)}
    return fit


def border_horizon(feats: list, cameras: np.ndarray) -> dict:
    """Horizon row per lens from the vanishing points of the border lines with the tape line.

    A second, independent measurement: it uses neither the tape's widths nor the stereo pair.
    -> {lens: {"median": row, "iqr": [p25, p75], "n": frames}}."""
    out = {}
    cameras = np.asarray(cameras)
    for lens in ("left", "right"):
        vp = border_vanishing_rows([f for f, c in zip(feats, cameras) if c == lens])
        out[lens] = {"median": float(np.median(vp)) if len(vp) else None,
                     "iqr": np.percentile(vp, [25, 75]).tolist() if len(vp) else None, "n": int(len(vp))}
    return out


def folder_features(folder, stride: int = 1, max_frames: int = 0) -> tuple:
    """Features of every ``stride``-th frame per lens of a real folder -> (stamps s, cameras, feats)."""
    rows = scan_real_folder(folder, "both", max_frames)
    keep = np.zeros(len(rows.files), bool)
    for cam in ("left", "right"):
        keep[np.nonzero(rows.camera == cam)[0][::max(1, stride)]] = True
    idx = np.nonzero(keep)[0]
    feats = [frame_features(cv2.imread(str(rows.files[i]))) for i in idx]
    return rows.stamps_ns[idx] / 1e9, rows.camera[idx], feats


def fit_camera(folders=None, boot: int = 12, seed: int = 0, stride: int = 1, max_frames: int = 0) -> CameraFit:
    """Calibrate on real folders (default: the two training folders under RACECAR_REAL_DATA).

    The test and October folders are refused (they are for scoring). Stereo pairs are frames of
    the two lenses <= 4 ms apart, both straight; ``stride`` > 1 keeps every stride-th frame per
    lens (then few pairs survive: use it for quick looks only)."""
    if folders is None:
        root = config.real_data_root()
        if root is None:
            raise ConfigError("RACECAR_REAL_DATA is unset: name the folders or set it")
        folders = [root / d for d in config.REAL_TRAIN_DIRS]
    pairs, all_feats, all_cams, counts = [], [], [], {}
    for folder in folders:
        check_fit_folder(folder)
        t, cams, feats = folder_features(folder, stride, max_frames)
        p = stereo_pairs(t, cams, feats)
        pairs += p
        all_feats += feats
        all_cams += list(cams)
        counts[Path(folder).name] = {"frames": len(feats), "with_tape": sum(f is not None for f in feats),
                                     "straight_pairs": len(p)}
    fit = fit_pairs(pairs, boot=boot, seed=seed)
    fit.folders = [Path(f).name for f in folders]
    fit.n_frames = counts
    fit.border_horizon = border_horizon(all_feats, np.array(all_cams))
    fit.renderer_width = renderer_width(pairs, geometry_from({"camera": camera_section(fit)}))
    return fit


def renderer_width(pairs: list, geometry) -> dict:
    """The tape width (and FWHM offset) that the real widths per row imply in the renderer's
    ``geometry`` (a lib.sim.calib.CameraGeometry: its height and horizon rows held fixed).

    The full fit's width (``tape_width_m_implied``) belongs to its own horizons, the left one
    ≈ 28 px above the renderer's level lens; a pixel width is W (v - horizon) / h, so in the
    renderer's geometry the same real widths need a wider tape. This is the width the floor
    texture should draw (the ``paper`` track's ``line_width``)."""
    fixed = {"B": config.ZED_BASELINE, "f": float(geometry.fx), "h": float(geometry.height),
             "vh": float(geometry.horizon_row("left")), "vhR": float(geometry.horizon_row("right"))}
    r, p, per = StereoTapeModel(pairs, fixed).solve(free=("W", "cw"))
    return {"tape_width_m": float(p["W"]), "width_offset_px": float(p["cw"]),
            "rms_width_px": float(np.sqrt(np.nanmean(per[:, 1] ** 2))),
            "rms_centre_px": float(np.sqrt(np.mean(per[:, 0] ** 2))), "n_pairs": len(pairs),
            "held": {k: v for k, v in fixed.items()}}


def sim_truth(geometry=None) -> dict:
    """The simulator camera's parameters (``geometry``, default lib.sim.camera's), in the fit's terms."""
    g = geometry or camera.GEOMETRY
    return {"height_m": float(g.height), "horizon_row_left": float(g.horizon_row("left")),
            "horizon_row_right": float(g.horizon_row("right")), "fx_px": float(g.fx),
            "baseline_m": float(camera.LENS_Y["left"] - camera.LENS_Y["right"])}


def synthetic_check(n: int = 60, seed: int = 1, boot: int = 0, track: str = "paper", geometry=None,
                    sheen: bool = True) -> dict:
    """Render ``n`` stereo pairs on the first straight of ``track`` with the simulator's camera at
    known parameters (``geometry``, a lib.sim.calib.CameraGeometry; default the renderer's own),
    run them through the real-frame pipeline (224 crop, JPEG q85, features, fit) and compare
    -> {"truth", "fit" (CameraFit as a dict), "error"}. ``sheen=False`` renders the tape without
    its sheen (lib.sim.sheen). The sheen pales the far tape, and the fitted 0.038 m tape is
    narrow: both leave fewer far rows for the width residuals, and the fit's horizons come out
    higher in the image (docs/DECISIONS.md). ``track`` may be a Track. Nothing is monkeypatched."""
    cal = camera.CALIBRATION if sheen else without_sheen(camera.CALIBRATION)
    cam = camera.StereoCamera(track, seed=seed, geometry=geometry, calibration=cal)
    trk = cam.track
    rng = config.make_rng(seed, "calibration-synthetic")
    stamps, cams, feats = [], [], []
    for k in range(n):
        s = float(rng.uniform(0.0, 3.2))        # the first straight of 'paper' (x 0..4.75 m)
        x, y, yaw = trk.pose(s, float(rng.normal(0, 0.06)))
        yaw += float(rng.normal(0, 0.04))
        for lens in ("left", "right"):
            feats.append(frame_features(to_crop(cam.render(x, y, yaw, lens=lens))))
            stamps.append(0.04 * k)
            cams.append(lens)
    pairs = stereo_pairs(np.array(stamps), np.array(cams), feats)
    truth = sim_truth(cam.geometry)
    fit = fit_pairs(pairs, baseline=truth["baseline_m"], fx=truth["fx_px"], boot=boot, seed=seed, checks=False)
    fit.folders = [f"sim:{trk.name}"]
    fit.border_horizon = border_horizon(feats, np.array(cams))
    err = {k: float(fit.values[k] - truth[k]) for k in ("height_m", "horizon_row_left", "horizon_row_right")}
    err["tape_width_m"] = float(fit.values["tape_width_m"] - trk.line_width)
    return {"truth": dict(truth, tape_width_m=trk.line_width), "fit": asdict(fit), "error": err}


def write_calibration(fit: CameraFit, stats: dict, path) -> Path:
    """Write the renderer's calibration file: the camera from ``fit`` plus the appearance and
    timing sections of ``stats`` (:func:`lib.study.realstats.calibration_sections`) -> path."""
    doc = {"schema": "racecar-il calibration 1", "camera": camera_section(fit), **stats}
    return atomic_write(path, json.dumps(doc, indent=1, default=float) + "\n")


def camera_section(fit: CameraFit) -> dict:
    """The calibration file's ``camera`` section from ``fit``."""
    v, sd = fit.values, fit.sd
    cam = {"height_m": {"value": v["height_m"], "sd": sd.get("height_m")},
           "horizon_row": {lens: {"value": v[f"horizon_row_{lens}"], "sd": sd.get(f"horizon_row_{lens}"),
                                  "pitch_deg": v[f"pitch_deg_{lens}"],
                                  "border_vanishing_row": fit.border_horizon.get(lens)} for lens in ("left", "right")},
           "fx_px": {"value": fit.fixed["fx_px"], "prior": True,
                     "note": "not identifiable from floor lines (fx_check); the ZED-spec prior"},
           "baseline_m": {"value": fit.fixed["baseline_m"], "fixed": True,
                          "note": "config.ZED_BASELINE, the scale anchor"},
           "tape_width_m_implied": v["tape_width_m"], "tape_width_m_renderer": fit.renderer_width,
           "width_anchor_alternative": fit.width_anchor,
           "fx_check": fit.fx_check,
           "evidence": {"folders": fit.folders, "n_pairs": fit.n_pairs, "n_frames": fit.n_frames,
                        "rms_centre_px": fit.rms_centre_px, "rms_width_px": fit.rms_width_px,
                        "method": "lib.study.calibration.fit_camera (flat-floor pinhole, stereo, variable projection)"}}
    return cam


def lighting_section(stats: dict) -> dict:
    """Per lens, the spread over frames of the floor band's mean V and within-frame V std
    (percentiles averaged over the folders of ``stats``): the ranges of Lighting.sample."""
    out = {}
    for lens in ("left", "right"):
        sec = {}
        for key in ("per_frame_mean_val", "within_frame_std_val"):
            per = [s[lens]["floor"][key] for s in stats.values()]
            sec[key] = {p: float(np.mean([d[p] for d in per])) for p in ("p5", "p25", "p50", "p75", "p95")}
        sec["evidence"] = {"folders": [s["folder"] for s in stats.values()], "method": "lib.study.realstats.folder_stats"}
        out[lens] = sec
    return out


def build_calibration(path, root=None, boot: int = 12, stride: int = 2, seed: int = 0) -> Path:
    """Fit on the two training folders only (config.REAL_TRAIN_DIRS under ``root``, default
    RACECAR_REAL_DATA) and write the calibration file: camera (:func:`fit_camera`), appearance
    and timing (:func:`lib.study.realstats.folder_stats`, image statistics of every
    ``stride``-th frame), the tape's sheen (:func:`lib.study.tape_sheen.calibration_section`, in
    the fitted geometry) and the PD latency (:func:`lib.study.realstats.folder_latency`, PD run)."""
    root = Path(root) if root is not None else config.real_data_root()
    if root is None:
        raise ConfigError("RACECAR_REAL_DATA is unset: pass root")
    folders = [root / d for d in config.REAL_TRAIN_DIRS]
    fit = fit_camera(folders, boot=boot, seed=seed)
    stats = {kind: folder_stats(f, stride, seed=seed) for kind, f in zip(("pd", "person"), folders)}
    sections = calibration_sections(stats, folder_latency(folders[0], seed=seed))
    sections["lighting"] = lighting_section(stats)
    sections["jpeg"] = {"quality": JPEG_QUALITY, "evidence": "the real files' luminance quantisation tables "
                        "(lib.study.calibration_features.JPEG_QUALITY); the renderer's jpeg_roundtrip"}
    draft = parse_calibration({"schema": SCHEMA, "camera": camera_section(fit), **sections}, "draft")
    sections["tape_sheen"] = tape_sheen.calibration_section(folders, calibration=draft)
    return write_calibration(fit, sections, path)
