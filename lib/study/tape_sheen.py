"""The red tape's sheen: why the real tape pales with distance, fitted on the training folders.

On the authors' frames the tape's saturation falls and its brightness rises from the near rows
to the far ones (docs/studies/detector_view.json: S 85 -> 52, V 114 -> 131 from the bottom band
of the 224x224 crop to crop rows 80-120, left lens, PD run); far away only a few of its pixels
are still red enough for a loose red mask, and the authors' detector loses it. The simulated
tape kept one colour at every distance. A glossy surface does this: the share of light it
mirrors rises steeply at grazing angles (Fresnel), and what the tape mirrors is the bright,
grey room. With Schlick's approximation the mirrored share seen at image row v is

    R(v) = k (1 - sin a)^5,   sin a = (v - cy) / sqrt((v - cy)^2 + fy^2)

(a the ray's angle below the horizon, cy the lens's horizon row, fy the focal length), and a tape
pixel of colour c shows ``(1 - R) c + R g`` for a grey ``g`` (the room's mirrored brightness).
:func:`fit_lens` fits the tape's own colour (V, S) and ``g`` per lens (``k`` held) to the real
tape's median S and V per band of crop rows (:func:`band_profile`, both training folders; the
test and October folders are for scoring and are refused); :func:`render_check` renders the
simulator's frames through the real files' format and measures them the same way, and
:func:`refine` fits through the renderer.
The calibration file keeps the result under ``tape_sheen`` (:func:`calibration_section`) and the
renderer (:mod:`lib.sim.camera`) mixes every tape pixel with ``g`` by ``R(v)``.

The floor is glossy too, but its real brightness does not rise towards the horizon (the far
floor mirrors dark furniture as much as bright windows), so only the tape is mixed.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from lib import config
from lib.data.real import read_real_folder
from lib.errors import ConfigError
from lib.sim.calib import load_calibration
from lib.sim.camera import StereoCamera
from lib.sim.sheen import fresnel
from lib.study.calibration_features import band_pixels, check_fit_folder, row640, to_crop

BANDS = tuple((a, a + 16) for a in range(48, 224, 16))
"""Bands of 224x224 crop rows (far to near) whose tape S and V are fitted; rows above 48 hold
too few tape pixels on the real frames."""
MIN_PX = 200
"""A band enters the fit only with at least this many tape pixels over the frames."""


def mix(val, sat, r, g):
    """HSV V and S (0-1) of a colour of V ``val``, S ``sat`` mixed with grey ``g`` by share ``r``:
    every BGR channel becomes (1 - r) c + r g, so max and min move alike."""
    r = np.clip(r, 0.0, 1.0)
    v2 = (1 - r) * val + r * g
    return v2, (1 - r) * val * sat / np.maximum(v2, 1e-6)


def band_profile(crops, extent: str = "loose") -> list[dict]:
    """The tape's median S and V per band of :data:`BANDS` over 224x224 BGR ``crops``: per band
    the 640x360 row of its centre, the tape component's pixels
    (:func:`lib.study.calibration_features.tape_component`; ``extent`` "connected": grown
    through the faintly red pixels connected to it, ``connected_tape``) and the medians of their
    S and V."""
    acc = {b: [] for b in BANDS}
    for bands in band_pixels(crops, BANDS, extent):
        for b, m, hsv in bands:
            if m.any():
                acc[b].append(hsv[m][:, 1:].astype(np.float32))
    out = []
    for b in BANDS:
        px = np.concatenate(acc[b]) if acc[b] else np.zeros((0, 2), np.float32)
        med = np.median(px, axis=0) if len(px) else (np.nan, np.nan)
        out.append({"band": f"{b[0]}-{b[1]}", "row640": float(row640((b[0] + b[1] - 1) / 2)),
                    "px": int(len(px)), "S": float(med[0]), "V": float(med[1])})
    return out


K_SCHLICK = 1.0
"""The Fresnel scale the renderer uses: Schlick's formula as it is (a glossy dielectric's
reflectance at normal incidence, a few per cent, is absorbed by the tape's own colour). Fitted
free, the real tape gives 1.01 (left lens) and 0.86 (right); k and g are nearly exchangeable in
the profiles (a higher k with a darker g fits as well), so k is held and g fitted."""


def fit_profile(profile: list[dict], cy: float, fy: float, k: float | None = K_SCHLICK) -> dict:
    """Least squares of :func:`mix` over the bands of ``profile`` with at least :data:`MIN_PX`
    pixels: -> {val, sat, k, g, rms_S, rms_V, bands} (S and V residuals weighted alike, in grey
    levels); ``k`` held at the given value (None: fitted too)."""
    use = [b for b in profile if b["px"] >= MIN_PX and np.isfinite(b["S"])]
    if len(use) < 4:
        raise ConfigError(f"tape sheen: {len(use)} bands with >= {MIN_PX} tape pixels, need 4")
    F = fresnel([b["row640"] for b in use], cy, fy)
    S = np.array([b["S"] for b in use]) / 255.0
    V = np.array([b["V"] for b in use])

    def full(p):
        return p if k is None else np.r_[p[:2], k, p[2]]

    def res(p):
        val, sat, kk, g = full(p)
        v2, s2 = mix(val, sat, kk * F, g)
        return np.r_[(s2 - S) * 255.0, v2 - V]
    x0 = [float(V[-1]), float(S[-1]), 0.5, 180.0] if k is None else [float(V[-1]), float(S[-1]), 180.0]
    lo = [0, 0, 0, 0] if k is None else [0, 0, 0]
    hi = [255, 1, 4, 255] if k is None else [255, 1, 255]
    sol = least_squares(res, x0, bounds=(lo, hi))
    r = sol.fun
    n = len(use)
    val, sat, kk, g = full(sol.x)
    return {"val": float(val), "sat": float(sat), "k": float(kk), "g": float(g),
            "rms_S": float(np.sqrt(np.mean(r[:n] ** 2))), "rms_V": float(np.sqrt(np.mean(r[n:] ** 2))),
            "bands": len(use)}


def real_profile(folders, lens: str, stride: int = 1, extent: str = "loose") -> list[dict]:
    """:func:`band_profile` of every ``stride``-th ``lens`` frame of the real ``folders`` pooled."""
    crops = []
    for f in folders:
        check_fit_folder(f)            # the test and October folders are for scoring only
        log = read_real_folder(Path(f), lens)
        crops.extend(log.images[::max(1, int(stride))])
    return band_profile(crops, extent)


def lens_geometry(lens: str, geometry=None) -> tuple[float, float]:
    """(horizon row, fy) of ``lens`` in the renderer's geometry (default the calibration's)."""
    g = geometry or load_calibration().geometry
    return float(g.horizon_row(lens)), float(g.fy)


def fit_lens(folders, lens: str, stride: int = 1, geometry=None, extent: str = "loose") -> dict:
    """The sheen of ``lens`` fitted on the real ``folders`` (:func:`fit_profile` of
    :func:`real_profile`, in the renderer's geometry) with the profile it was fitted to."""
    prof = real_profile(folders, lens, stride, extent)
    cy, fy = lens_geometry(lens, geometry)
    free = fit_profile(prof, cy, fy, k=None)
    return {**fit_profile(prof, cy, fy), "horizon_row": cy, "fy": fy, "profile": prof, "extent": extent,
            "free_k": {key: free[key] for key in ("k", "g", "val", "sat", "rms_S", "rms_V")}}


def calibration_section(folders, stride: int = 1, calibration=None, iterations: int = 4,
                        extent: str = "loose", free_k: bool = False) -> dict:
    """The calibration file's ``tape_sheen`` section: per lens :func:`fit_lens` on ``folders``
    (the two training folders) in the geometry of ``calibration`` (a lib.sim.calib.Calibration,
    default the file's) as the start, then fitted through the renderer (:func:`refine`), with the
    evidence: the real profile, the rendered one and the analytic start. ``extent``: how the
    tape's pixels are found (:func:`band_profile`); ``free_k``: Schlick's scale k taken from the
    analytic fit with k free (held there through the renderer) instead of :data:`K_SCHLICK`."""
    cal = calibration or load_calibration()
    out = {}
    for lens in ("left", "right"):
        start = fit_lens(folders, lens, stride, cal.geometry, extent)
        if free_k:
            start = {**start, **{k: start["free_k"][k] for k in ("k", "g", "val", "sat")}}
        fit = refine(start, lens, iterations, calibration=cal)
        out[lens] = {"k": fit["k"], "g": fit["g"], "base_val": fit["val"], "base_sat": 255.0 * fit["sat"],
                     "analytic": {k: start[k] for k in ("k", "g", "val", "sat", "rms_S", "rms_V")},
                     "analytic_free_k": start["free_k"],
                     "rms_rendered": fit["rms_rendered"], "horizon_row": fit["horizon_row"],
                     "fy": fit["fy"], "profile": fit["profile"], "rendered_profile": fit["check"],
                     "evidence": {"folders": [Path(f).name for f in folders], "stride": int(stride),
                                  "extent": extent, "free_k": bool(free_k),
                                  "method": "lib.study.tape_sheen.fit_lens (Schlick mix with a grey), "
                                            f"then fitted through the renderer ({iterations} Gauss-Newton rounds, lib.study.tape_sheen.refine)"}}
    return out


def sim_crops(n: int = 120, seed: int = 0, lens: str = "left", track: str = "paper", camera=None) -> list:
    """``n`` simulated ``lens`` frames of a car near the line at random places of ``track``
    (lateral offset sd 6 cm, heading sd 0.04 rad), each through the real files' format
    (:func:`lib.study.calibration_features.to_crop`: crop, squash, JPEG)."""
    cam = camera or StereoCamera(track, seed=seed)
    trk = cam.track
    rng = config.make_rng(seed, "tape-sheen-check")
    crops = []
    for _ in range(int(n)):
        x, y, yaw = trk.pose(float(rng.uniform(0, trk.length)), float(rng.normal(0, 0.06)))
        crops.append(to_crop(cam.render(x, y, yaw + float(rng.normal(0, 0.04)), lens=lens)))
    return crops


STEPS = {"sat": 4.0, "val": 4.0, "g": 8.0}
"""Finite-difference steps of :func:`refine` (S, V, g: 0-255)."""
LIMITS = {"sat": (0.0, 255.0), "val": (0.0, 255.0), "g": (0.0, 255.0)}


def with_sheen(calibration, lens: str, sat: float, val: float, k: float, g: float):
    """``calibration`` (a lib.sim.calib.Calibration) with ``lens``'s tape painted at S ``sat``,
    V ``val`` (0-255) and mixed by ``k``, ``g``."""
    look = dict(calibration.look)
    look[lens] = replace(look[lens], tape_sat=float(sat), tape_val=float(val), sheen_k=float(k), sheen_g=float(g))
    return replace(calibration, look=look, source=f"{calibration.source} (tape sheen candidate)")


def profile_residuals(real: list[dict], sim: list[dict], min_px: int = MIN_PX) -> np.ndarray:
    """S and V of ``sim`` minus ``real`` over the bands where ``real`` has ``min_px`` pixels
    (a fixed length for one real profile); where ``sim`` has fewer there, its tape counts as
    S 0 and V as the real one's (the tape lost in the floor)."""
    out = []
    for r, s_ in zip(real, sim):
        if r["px"] >= min_px:
            out += [s_["S"] - r["S"], s_["V"] - r["V"]] if s_["px"] >= min_px else [-r["S"], 0.0]
    return np.asarray(out, float)


def refine(fit: dict, lens: str, iterations: int = 4, n: int = 120, seed: int = 0, calibration=None,
           real: list[dict] | None = None) -> dict:
    """Fit the sheen through the renderer: S, V and g of ``fit`` (:func:`fit_lens`, the
    analytic start; its k held) are moved by damped Gauss-Newton steps (finite differences of
    :data:`STEPS`, the same ``seed``'s frames every time) until the simulated tape's profile
    (:func:`render_check` of ``n`` frames) matches ``real`` (default ``fit["profile"]``) band by
    band. The analytic fit cannot know what the renderer and the real files' format do to the
    tape on its way to a 224x224 JPEG (texel noise, blur, resampling, chroma subsampling), nor
    that the palest far pixels drop out of the tape mask on both sides; measuring both the same
    way removes both. -> ``fit`` with ``sat`` (0-1), ``val``, ``g`` updated, ``check``:
    the last rendered profile, ``rms_rendered``: its rms residual (S and V, grey levels)."""
    base = calibration or load_calibration()
    real = fit["profile"] if real is None else real
    names = ("sat", "val", "g")
    k = float(fit["k"])
    p = np.array([255.0 * fit["sat"], fit["val"], fit["g"]])
    lo, hi = np.array([LIMITS[n_][0] for n_ in names]), np.array([LIMITS[n_][1] for n_ in names])
    cam = {}

    def profile(q):
        cal = with_sheen(base, lens, q[0], q[1], k, q[2])
        key = tuple(np.round(q, 6))
        if key not in cam:
            cam[key] = render_check(lens, n, seed, camera=StereoCamera("paper", seed=seed, calibration=cal),
                                    extent=fit.get("extent", "loose"))
        return cam[key]

    def res(q):
        return profile_residuals(real, profile(q))
    r = res(p)
    lam = 1e-2
    for _ in range(int(iterations)):
        scale = np.array([STEPS[n_] for n_ in names])
        J = np.stack([(res(p + d) - r) / d[i] for i, d in enumerate(np.diag(scale))], axis=1)
        Js = J * scale
        A = Js.T @ Js
        step = -np.linalg.solve(A + lam * np.eye(len(names)) * np.trace(A) / len(names), Js.T @ r) * scale
        q = np.clip(p + step, lo, hi)
        rq = res(q)
        if np.sum(rq ** 2) < np.sum(r ** 2):
            p, r, lam = q, rq, lam / 3
        else:
            lam *= 10
    sim = profile(p)
    return {**fit, "sat": p[0] / 255.0, "val": float(p[1]), "k": k, "g": float(p[2]), "check": sim,
            "rms_rendered": float(np.sqrt(np.mean(r ** 2)))}


def render_check(lens: str = "left", n: int = 120, seed: int = 0, camera=None, extent: str = "loose") -> list[dict]:
    """:func:`band_profile` of :func:`sim_crops`: the simulator's tape measured as the real one."""
    return band_profile(sim_crops(n, seed, lens, camera=camera), extent)


def profile_rows(real: list[dict], sim: list[dict]) -> list[dict]:
    """Real against simulated tape per band: S, V and pixels per band side by side."""
    return [{"crop rows": r["band"], "real S": round(r["S"], 1), "sim S": round(s["S"], 1),
             "real V": round(r["V"], 1), "sim V": round(s["V"], 1), "real px": r["px"], "sim px": s["px"]}
            for r, s in zip(real, sim)]
