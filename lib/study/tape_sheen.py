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
:func:`fit_lens` fits the tape's own colour (V, S), ``k`` and ``g`` per lens to the real tape's
median S and V per band of crop rows (:func:`band_profile`, both training folders; the test and
October folders are for scoring and are refused); :func:`render_check` renders the simulator's
frames with the fitted values through the real files' format and measures them the same way.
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
from lib.errors import ConfigError
from lib.sim.sheen import fresnel
from lib.study.calibration_features import row640, tape_component, to_crop

BANDS = tuple((a, a + 16) for a in range(48, 224, 16))
"""Bands of 224x224 crop rows (far to near) whose tape S and V are fitted; rows above 48 hold
too few tape pixels on the real frames."""
MIN_PX = 200
"""A band enters the fit only with at least this many tape pixels over the frames."""
PARAMS = ("val", "sat", "k", "g")
"""The fitted values: the tape's own V (0-255) and S (0-1), the Fresnel scale k, the grey g."""


def mix(val, sat, r, g):
    """HSV V and S (0-1) of a colour of V ``val``, S ``sat`` mixed with grey ``g`` by share ``r``:
    every BGR channel becomes (1 - r) c + r g, so max and min move alike."""
    r = np.clip(r, 0.0, 1.0)
    v2 = (1 - r) * val + r * g
    return v2, (1 - r) * val * sat / np.maximum(v2, 1e-6)


def band_profile(crops) -> list[dict]:
    """The tape's median S and V per band of :data:`BANDS` over 224x224 BGR ``crops``: per band
    the 640x360 row of its centre, the tape component's pixels
    (:func:`lib.study.calibration_features.tape_component`) and the medians of their S and V."""
    acc = {b: [] for b in BANDS}
    for img in crops:
        comp, hsv = tape_component(img)
        if comp is None:
            continue
        for b in BANDS:
            m = comp[b[0]:b[1]] > 0
            if m.any():
                acc[b].append(hsv[b[0]:b[1]][m][:, 1:].astype(np.float32))
    out = []
    for b in BANDS:
        px = np.concatenate(acc[b]) if acc[b] else np.zeros((0, 2), np.float32)
        med = np.median(px, axis=0) if len(px) else (np.nan, np.nan)
        out.append({"band": f"{b[0]}-{b[1]}", "row640": float(row640((b[0] + b[1] - 1) / 2)),
                    "px": int(len(px)), "S": float(med[0]), "V": float(med[1])})
    return out


def fit_profile(profile: list[dict], cy: float, fy: float) -> dict:
    """Least squares of :func:`mix` over the bands of ``profile`` with at least :data:`MIN_PX`
    pixels: -> {val, sat, k, g, rms_S, rms_V, bands} (S and V residuals weighted alike, in grey
    levels)."""
    use = [b for b in profile if b["px"] >= MIN_PX and np.isfinite(b["S"])]
    if len(use) < 4:
        raise ConfigError(f"tape sheen: {len(use)} bands with >= {MIN_PX} tape pixels, need 4")
    F = fresnel([b["row640"] for b in use], cy, fy)
    S = np.array([b["S"] for b in use]) / 255.0
    V = np.array([b["V"] for b in use])

    def res(p):
        v2, s2 = mix(p[0], p[1], p[2] * F, p[3])
        return np.r_[(s2 - S) * 255.0, v2 - V]
    sol = least_squares(res, [float(V[-1]), float(S[-1]), 0.5, 180.0],
                        bounds=([0, 0, 0, 0], [255, 1, 4, 255]))
    r = sol.fun
    n = len(use)
    return {"val": float(sol.x[0]), "sat": float(sol.x[1]), "k": float(sol.x[2]), "g": float(sol.x[3]),
            "rms_S": float(np.sqrt(np.mean(r[:n] ** 2))), "rms_V": float(np.sqrt(np.mean(r[n:] ** 2))),
            "bands": len(use)}


def check_training(folder: Path) -> Path:
    """``folder`` if it is not a scoring folder (ConfigError naming it otherwise)."""
    from lib.study.calibration import check_fit_folder
    check_fit_folder(folder)
    return Path(folder)


def real_profile(folders, lens: str, stride: int = 1) -> list[dict]:
    """:func:`band_profile` of every ``stride``-th ``lens`` frame of the real ``folders`` pooled."""
    from lib.data.real import read_real_folder
    crops = []
    for f in folders:
        log = read_real_folder(check_training(Path(f)), lens)
        crops.extend(log.images[::max(1, int(stride))])
    return band_profile(crops)


def lens_geometry(lens: str, geometry=None) -> tuple[float, float]:
    """(horizon row, fy) of ``lens`` in the renderer's geometry (default the calibration's)."""
    from lib.sim.calib import load_calibration
    g = geometry or load_calibration().geometry
    return float(g.horizon_row(lens)), float(g.fy)


def fit_lens(folders, lens: str, stride: int = 1, geometry=None) -> dict:
    """The sheen of ``lens`` fitted on the real ``folders`` (:func:`fit_profile` of
    :func:`real_profile`, in the renderer's geometry) with the profile it was fitted to."""
    prof = real_profile(folders, lens, stride)
    cy, fy = lens_geometry(lens, geometry)
    return {**fit_profile(prof, cy, fy), "horizon_row": cy, "fy": fy, "profile": prof}


def calibration_section(folders, stride: int = 1, calibration=None, iterations: int = 2) -> dict:
    """The calibration file's ``tape_sheen`` section: per lens :func:`fit_lens` on ``folders``
    (the two training folders) in the geometry of ``calibration`` (a lib.sim.calib.Calibration,
    default the file's), the tape's own colour refined through the renderer (:func:`refine`),
    with the evidence: the real profile and the rendered one."""
    from lib.sim.calib import load_calibration
    cal = calibration or load_calibration()
    out = {}
    for lens in ("left", "right"):
        fit = refine(fit_lens(folders, lens, stride, cal.geometry), lens, iterations, calibration=cal)
        out[lens] = {"k": fit["k"], "g": fit["g"], "base_val": fit["val"], "base_sat": 255.0 * fit["sat"],
                     "rms_S": fit["rms_S"], "rms_V": fit["rms_V"], "horizon_row": fit["horizon_row"],
                     "fy": fit["fy"], "profile": fit["profile"], "rendered_profile": fit["check"],
                     "evidence": {"folders": [Path(f).name for f in folders], "stride": int(stride),
                                  "method": "lib.study.tape_sheen.fit_lens (Schlick mix with a grey), "
                                            f"own colour refined through the renderer ({iterations} rounds)"}}
    return out


def sim_crops(n: int = 120, seed: int = 0, lens: str = "left", track: str = "paper", camera=None) -> list:
    """``n`` simulated ``lens`` frames of a car near the line at random places of ``track``
    (lateral offset sd 6 cm, heading sd 0.04 rad), each through the real files' format
    (:func:`lib.study.calibration_features.to_crop`: crop, squash, JPEG)."""
    from lib.sim.camera import StereoCamera
    cam = camera or StereoCamera(track, seed=seed)
    trk = cam.track
    rng = config.make_rng(seed, "tape-sheen-check")
    crops = []
    for _ in range(int(n)):
        x, y, yaw = trk.pose(float(rng.uniform(0, trk.length)), float(rng.normal(0, 0.06)))
        crops.append(to_crop(cam.render(x, y, yaw + float(rng.normal(0, 0.04)), lens=lens)))
    return crops


NEAR_BANDS = 4
"""The nearest bands, where the sheen is smallest: they set the tape's own colour in :func:`refine`."""


def with_sheen(calibration, lens: str, sat: float, val: float, k: float, g: float):
    """``calibration`` (a lib.sim.calib.Calibration) with ``lens``'s tape painted at S ``sat``,
    V ``val`` (0-255) and mixed by ``k``, ``g``."""
    look = dict(calibration.look)
    look[lens] = replace(look[lens], tape_sat=float(sat), tape_val=float(val), sheen_k=float(k), sheen_g=float(g))
    return replace(calibration, look=look, source=f"{calibration.source} (tape sheen candidate)")


def refine(fit: dict, lens: str, iterations: int = 2, n: int = 120, seed: int = 0, calibration=None) -> dict:
    """The tape's own colour of ``fit`` (:func:`fit_lens`) corrected through the renderer: the
    simulated tape loses saturation on its way to a 224x224 JPEG (texel noise, blur, resampling,
    chroma subsampling) that the analytic fit cannot know, so ``iterations`` times the frames of
    :func:`render_check` are compared with the real profile in the :data:`NEAR_BANDS` nearest
    bands and S is scaled, V shifted by the difference. -> ``fit`` with ``sat``, ``val`` updated
    and ``check``: the last rendered profile."""
    from lib.sim.calib import load_calibration
    from lib.sim.camera import StereoCamera
    base = calibration or load_calibration()
    real = fit["profile"][-NEAR_BANDS:]
    sat, val = 255.0 * fit["sat"], fit["val"]
    for _ in range(int(iterations) + 1):
        cal = with_sheen(base, lens, sat, val, fit["k"], fit["g"])
        sim = render_check(lens, n, seed, camera=StereoCamera("paper", seed=seed, calibration=cal))
        near = sim[-NEAR_BANDS:]
        ratio = float(np.mean([r["S"] / max(s["S"], 1.0) for r, s in zip(real, near)]))
        shift = float(np.mean([r["V"] - s["V"] for r, s in zip(real, near)]))
        if _ == int(iterations):
            break
        sat, val = float(np.clip(sat * ratio, 0, 255)), float(np.clip(val + shift, 0, 255))
    return {**fit, "sat": sat / 255.0, "val": val, "check": sim, "check_near_S_ratio": ratio,
            "check_near_V_shift": shift}


def render_check(lens: str = "left", n: int = 120, seed: int = 0, camera=None) -> list[dict]:
    """:func:`band_profile` of :func:`sim_crops`: the simulator's tape measured as the real one."""
    return band_profile(sim_crops(n, seed, lens, camera=camera))


def profile_rows(real: list[dict], sim: list[dict]) -> list[dict]:
    """Real against simulated tape per band: S, V and pixels per band side by side."""
    return [{"crop rows": r["band"], "real S": round(r["S"], 1), "sim S": round(s["S"], 1),
             "real V": round(r["V"], 1), "sim V": round(s["V"], 1), "real px": r["px"], "sim px": s["px"]}
            for r, s in zip(real, sim)]
