"""How the camera moves from one frame to the next, measured on the floor: does the real camera
shake? (a side study of issue 12's label roughness).

The real PD's labels are rougher than the simulated PD's because the authors' detector's error e
jitters more on the real frames (3.7 px against 0.74, docs/DECISIONS.md "What the detector
sees"). The disturbance probe (:mod:`lib.study.disturbance_probe`) found that only a camera
roll of 0.6-1.0° per frame, rendered, brings the simulated e jitter to the real one, and read
from the real contour's signature that the real camera does not shake. This study measures the
camera's motion itself, on the real and the simulated frames alike:

- :func:`pair_motion`: floor corners of one crop tracked into the next crop of the same lens
  (:func:`lib.study.stereo_geometry.floor_matches` in crop rows :data:`TRACK_ROWS`, columns
  :data:`TRACK_COLS`: below the far wall, clear of the bumper and the image's edges), each
  back-projected onto the floor through the renderer's level camera at the first frame, then
  the exact rigid motion fitted by Gauss-Newton with robust (Huber) weights
  (:func:`fit_motion`): the lens moves ``forward_m`` and ``lateral_m`` (left) on the floor and
  turns ``yaw_rad`` (left), and the camera pitches ``pitch_rad`` (down) and rolls ``roll_rad``
  (about its optical axis; + turns the image content counter-clockwise) between the two
  frames. The residual spread ``sigma_px`` is in 640x360 pixels;
- :func:`run_motion`: that for every consecutive pair of a run's frames of one lens at most
  :data:`MAX_STEP_S` apart;
- :func:`lens_agreement`: both lenses of the same pairs measured apart. The two lenses sit on
  one rigid bar, so their rotations are one rotation: the correlation of the two lenses'
  values says how much of a measured change is the camera's motion and how much the
  measurement's noise (``noise`` = sd of the lenses' difference over √2, ``signal`` = the
  square root of their covariance);
- :func:`lib.study.camera_shake.shake_check`: the measured real shake rendered back: the
  recorded ``pd_train`` frames pitched and rolled each frame by independent normal draws whose
  change from frame to frame has the real run's measured spread, and the detector's signature
  on them (:func:`lib.study.disturbance_probe.signature`) against the real run's;
- :func:`lib.study.camera_shake.label_probe`: the simulated PD driven with that shake rendered
  (a probe that post-processes every frame in this process): its labels' roughness.

On the simulated frames the truth is known: the renderer's camera neither pitches nor rolls, so
the simulated rows are the measurement's own floor. On frames rendered at known poses the fit
recovers the yaw and the pitch (tests/test_camera_motion.py): a rotation moves every image point
alike, whatever its depth. The forward step is not recovered there: it reads 0.4-0.9 of the
truth, also with the floor's mirror images switched off (the cause was not isolated; the near
floor holds few corners off the lines, which slide along themselves). It is fitted and reported,
not used.

``python -m lib.study.camera_motion [--frames 800] [--export]`` prints one JSON row per run,
shake check and label probe (``--export`` writes ``docs/studies/camera_motion.json``). Real rows
come from the two training folders only (``config.REAL_TRAIN_DIRS``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.io import atomic_write
from lib.study.calibration_features import nearest_pairs
from lib.study.stereo_geometry import MAX_PAIR_DT_S, floor_matches

TRACK_ROWS = (20, 200)
"""Crop rows whose corners are tracked (the bumper covers the rows below 200 at the centre)."""
TRACK_COLS = (10, 214)
"""Crop columns whose corners are tracked (clear of the image's edges)."""
MAX_STEP_S = 0.15
"""Consecutive frames at most this far apart (s) form a pair."""
FLOOR_RANGE_M = (0.25, 2.5)
"""Back-projected corners kept this far ahead of the lens (m); farther rows carry little."""
HUBER_SIGMAS = 2.5
"""Points beyond this many robust sigmas (1.4826 MAD, at least :data:`MIN_SIGMA_PX`) are
down-weighted in proportion."""
MIN_SIGMA_PX = 0.3
"""Floor of the robust sigma, px (the trackers' own precision)."""
MIN_POINTS = 10
"""Fewest floor points for a pair to count."""
ROLL_ARM_PX = 150.0
"""Pixels between the principal point and the detector's rows (frame row 330): a roll of φ moves
the tape there by about this times φ."""
PARAMS = ("forward_m", "lateral_m", "yaw_rad", "pitch_rad", "roll_rad")
"""The fitted motion's parameters, in order."""
EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "camera_motion.json"


def _geometry(geometry):
    """``geometry``, or the renderer's (:data:`lib.sim.camera.GEOMETRY`) when None."""
    if geometry is None:
        from lib.sim.camera import GEOMETRY as geometry
    return geometry


def _lens_cy(geometry, lens: str) -> float:
    """The principal point's row of ``lens`` in ``geometry``; ConfigError for another lens name."""
    if lens not in ("left", "right"):
        raise ConfigError(f"lens must be 'left' or 'right', not {lens!r}")
    return geometry.cy_left if lens == "left" else geometry.cy_right


def project(params, X, Y, geometry, cy: float):
    """Floor points (X forward, Y left, m; the lens's first position) -> pixels (u, v) in the
    second frame after the motion ``params`` (:data:`PARAMS`' order)."""
    d, s, yaw, pitch, roll = params
    xr, yr = X - d, Y - s
    c, sn = math.cos(yaw), math.sin(yaw)
    fwd, left = c * xr + sn * yr, -sn * xr + c * yr
    x, y, z = -left, geometry.height, fwd                     # camera: right, down, forward
    cp, sp = math.cos(pitch), math.sin(pitch)
    y, z = y * cp - z * sp, y * sp + z * cp
    cr, sr = math.cos(roll), math.sin(roll)
    x, y = x * cr + y * sr, -x * sr + y * cr
    return geometry.cx + geometry.fx * x / z, cy + geometry.fy * y / z


def lens_step(arc_m: float, yaw: float, lens: str = "left") -> tuple[float, float]:
    """The lens's (forward, left) displacement, m, in its first position's axes, when the rear
    axle moves ``arc_m`` along a circular arc while the car turns ``yaw`` rad (left): a car does
    not slide sideways, so the lens's sideways step follows from its turn (the lens sits
    ``CAM_X`` ahead of the rear axle and ``LENS_Y`` to its side, :mod:`lib.sim.camera`)."""
    from lib.sim.camera import CAM_X, LENS_Y
    ly = LENS_Y[lens]
    c, s, h = math.cos(yaw), math.sin(yaw), yaw / 2.0
    return (arc_m * math.cos(h) + CAM_X * (c - 1.0) - ly * s,
            arc_m * math.sin(h) + CAM_X * s + ly * (c - 1.0))


def fit_motion(uv0: np.ndarray, uv1: np.ndarray, geometry=None, lens: str = "left",
               iterations: int = 8) -> dict | None:
    """The camera's motion between two frames from matched pixels ((K, 2) each, 640x360 px, the
    first frame's on the floor) -> {:data:`PARAMS`..., ``sigma_px``, ``points``}, or None when
    fewer than :data:`MIN_POINTS` lie within :data:`FLOOR_RANGE_M`.

    Four unknowns: the rear axle's arc, the yaw, the pitch and the roll; the lens's sideways step
    follows from the yaw (:func:`lens_step`; a free sideways step would trade against the roll,
    which moves far and near rows' columns alike)."""
    geometry = _geometry(geometry)
    cy = _lens_cy(geometry, lens)
    uv0, uv1 = np.asarray(uv0, float), np.asarray(uv1, float)
    if uv0.shape != uv1.shape or uv0.ndim != 2 or uv0.shape[1] != 2:
        raise ConfigError(f"fit_motion: expected two (K, 2) arrays, got {uv0.shape} and {uv1.shape}")
    with np.errstate(divide="ignore", invalid="ignore"):
        X = np.where(uv0[:, 1] > cy + 1.0, geometry.height * geometry.fy / (uv0[:, 1] - cy), np.nan)
    keep = np.isfinite(X) & (X >= FLOOR_RANGE_M[0]) & (X <= FLOOR_RANGE_M[1])
    if keep.sum() < MIN_POINTS:
        return None
    X = X[keep]
    Y = -(uv0[keep, 0] - geometry.cx) * X / geometry.fx
    target = uv1[keep].T.ravel()                                # (2K,) u then v
    p, w, sigma = np.zeros(4), np.ones(len(X)), MIN_SIGMA_PX     # arc, yaw, pitch, roll
    steps = np.array([1e-4, 1e-5, 1e-5, 1e-5])

    def motion(q):
        return (*lens_step(q[0], q[1], lens), q[1], q[2], q[3])

    def residual(q):
        return np.concatenate(project(motion(q), X, Y, geometry, cy)) - target

    for _ in range(iterations):
        r = residual(p)
        J = np.stack([(residual(p + np.eye(4)[i] * steps[i]) - r) / steps[i] for i in range(4)], 1)
        ww = np.tile(w, 2)
        p = p - np.linalg.solve(J.T @ (J * ww[:, None]) + 1e-9 * np.eye(4), J.T @ (ww * r))
        rr = residual(p).reshape(2, -1)
        norm = np.hypot(rr[0], rr[1])
        sigma = max(float(1.4826 * np.median(norm)), MIN_SIGMA_PX)
        w = 1.0 / np.maximum(1.0, norm / (HUBER_SIGMAS * sigma))
    return {**dict(zip(PARAMS, (float(v) for v in motion(p)))), "sigma_px": sigma, "points": int(len(X))}


def pair_motion(a: np.ndarray, b: np.ndarray, lens: str = "left", geometry=None) -> dict | None:
    """:func:`fit_motion` between two consecutive (224, 224, 3) BGR crops of one lens, or None
    when too few floor corners are tracked."""
    m = floor_matches(a, b, rows=TRACK_ROWS, cols=TRACK_COLS)
    return None if m is None else fit_motion(m[:, :2], m[:, 2:], geometry, lens)


def run_motion(crops, stamps_s, lens: str = "left", geometry=None) -> dict:
    """:func:`pair_motion` for every consecutive pair of ``crops`` ((N, 224, 224, 3), stamps s in
    time order) at most :data:`MAX_STEP_S` apart -> arrays (N - 1,) ``t_s`` (the pair's first
    stamp), ``dt_s`` and each of :data:`PARAMS` and ``sigma_px`` (nan where a pair is skipped)."""
    stamps = np.asarray(stamps_s, float)
    if len(crops) != len(stamps) or len(stamps) < 2:
        raise ConfigError(f"run_motion: {len(crops)} crops and {len(stamps)} stamps: need at least 2, one stamp each")
    if np.any(np.diff(stamps) < 0):
        raise ConfigError("run_motion: stamps are not in time order")
    out = {k: np.full(len(stamps) - 1, np.nan) for k in (*PARAMS, "sigma_px")}
    for k in range(len(stamps) - 1):
        if 0.0 < stamps[k + 1] - stamps[k] <= MAX_STEP_S:
            m = pair_motion(crops[k], crops[k + 1], lens, geometry)
            for key in out if m else ():
                out[key][k] = m[key]
    return {"t_s": stamps[:-1], "dt_s": np.diff(stamps), **out}


def stereo_sequence(log, frames: int = 800, to_crops=None):
    """The first ``frames`` stereo pairs of a DriveLog in time order (the two lenses at most
    :data:`lib.study.stereo_geometry.MAX_PAIR_DT_S` apart) -> (left crops, right crops, left
    stamps s); ``to_crops`` turns its images into 224x224 crops (None: they are)."""
    stamps = np.asarray(log.stamps_ns, np.int64) / 1e9
    pairs = sorted(nearest_pairs(stamps, log.camera, MAX_PAIR_DT_S), key=lambda p: stamps[p[0]])
    pairs = pairs[:frames] if frames else pairs
    if len(pairs) < 3:
        raise ConfigError(f"{log.source}: {len(pairs)} stereo pairs, need at least 3")
    left = np.stack([log.images[i] for i, _ in pairs])
    right = np.stack([log.images[j] for _, j in pairs])
    if to_crops is not None:
        left, right = to_crops(left), to_crops(right)
    return left, right, np.array([stamps[i] for i, _ in pairs])


def lens_agreement(left: dict, right: dict) -> dict:
    """Per parameter of :data:`PARAMS`, the two lenses' :func:`run_motion` of the same pairs:
    ``r`` (correlation), ``signal`` (√ covariance) and ``noise`` (sd of the difference / √2), in
    m or deg; rotations also as ``*_px``: the image motion at the detector's rows (pitch: fy·θ;
    roll: :data:`ROLL_ARM_PX` times φ)."""
    from lib.sim.camera import GEOMETRY
    ok = np.ones(len(left["dt_s"]), bool)
    for k in PARAMS:
        ok &= np.isfinite(left[k]) & np.isfinite(right[k])
    out = {"pairs": int(ok.sum())}
    for k in PARAMS:
        scale = math.degrees(1.0) if k.endswith("_rad") else 1.0
        a, b = left[k][ok] * scale, right[k][ok] * scale
        name = k.replace("_rad", "_deg")
        cov = float(np.cov(a, b)[0, 1]) if ok.sum() > 2 else float("nan")
        out[name] = {"r": float(np.corrcoef(a, b)[0, 1]) if ok.sum() > 2 else float("nan"),
                     "signal": math.sqrt(max(cov, 0.0)), "noise": float(np.std(a - b) / math.sqrt(2)),
                     "sd_left": float(np.std(a))}
    out["pitch_px"] = math.radians(out["pitch_deg"]["signal"]) * GEOMETRY.fy
    out["roll_px"] = math.radians(out["roll_deg"]["signal"]) * ROLL_ARM_PX
    return out


def motion_row(source: str, log, frames: int = 800, to_crops=None) -> dict:
    """One run's row: both lenses' :func:`run_motion` over its first ``frames`` stereo pairs and
    their :func:`lens_agreement`, with each lens's per-pair pitch and roll (``series``, deg) for
    the figure, and the median residual spread of the left lens's fits (``sigma_px_median``)."""
    left, right, stamps = stereo_sequence(log, frames, to_crops)
    ml, mr = run_motion(left, stamps, "left"), run_motion(right, stamps, "right")
    return {"source": source, "frames": int(len(stamps)), **lens_agreement(ml, mr),
            "sigma_px_median": float(np.nanmedian(ml["sigma_px"])),
            "series": {f"{k}{tag}": np.round(np.degrees(m[f"{k}_rad"]), 4).tolist()
                       for k in ("pitch", "roll") for tag, m in (("", ml), ("_right", mr))}}


def real_rows(real_root, frames: int = 800) -> list[dict]:
    """One :func:`motion_row` per real training folder."""
    from lib.data.real import read_real_folder
    return [motion_row(name, read_real_folder(Path(real_root) / folder, "both"), frames)
            for name, folder in zip(("real PD run", "real person run"), config.REAL_TRAIN_DIRS)]


def set_rows(profile=None, frames: int = 800, names=("pd_train", "human_ccw")) -> list[dict]:
    """One :func:`motion_row` per recorded set of ``names`` (its first bag, in the real files'
    format; recorded if missing)."""
    from lib.data.sources import load_logs
    from lib.study.format_study import real_format
    from lib.study.recording import ensure_datasets
    sets = ensure_datasets(profile or config.get_profile())
    return [motion_row(f"sim {name} (recorded set)", load_logs(sets[name][:1], camera="both")[0], frames,
                       real_format) for name in names]


def table(rows: list[dict]) -> list[dict]:
    """The motion rows as the notebook's table: per-pair rotations (√ of the lenses' covariance),
    the lenses' correlation, the measurement's noise, and the image motion at the detector's rows."""
    out = []
    for r in rows:
        p, q, y = r["pitch_deg"], r["roll_deg"], r["yaw_deg"]
        out.append({"run": r["source"], "pairs": r["pairs"], "yaw: lenses' r": f"{y['r']:.2f}",
                    "pitch per pair deg (lenses' r)": f"{p['signal']:.3f} ({p['r']:.2f})",
                    "roll per pair deg (lenses' r)": f"{q['signal']:.3f} ({q['r']:.2f})",
                    "noise deg, pitch / roll": f"{p['noise']:.3f} / {q['noise']:.3f}",
                    "at the detector's rows px, pitch / roll": f"{r['pitch_px']:.2f} / {r['roll_px']:.2f}"})
    return out


def figure(rows: list[dict], real: str = "real PD run", sim: str = "sim pd_train (recorded set)"):
    """Three panels: the pitch and the roll change per pair in the left lens against the right
    (the real run and the recorded set), and every run's per-pair rotations."""
    import matplotlib.pyplot as plt
    by = {r["source"]: r for r in rows}
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.4))
    for i, k in enumerate(("pitch", "roll")):
        for name, colour in ((real, "tab:red"), (sim, "tab:blue")):
            if name in by:
                s = by[name]["series"]
                ax[i].scatter(s[k], s[f"{k}_right"], s=5, alpha=0.5, color=colour,
                              label=f"{name}: r {by[name][f'{k}_deg']['r']:.2f}")
        ax[i].set(xlabel=f"{k} change per pair, left lens (deg)", ylabel=f"{k} change per pair, right lens (deg)",
                  title=f"{k.capitalize()}: the two lenses measure one rotation")
    x = np.arange(len(rows))
    ax[2].bar(x - 0.2, [r["pitch_deg"]["signal"] for r in rows], 0.4, label="pitch")
    ax[2].bar(x + 0.2, [r["roll_deg"]["signal"] for r in rows], 0.4, label="roll")
    ax[2].set_xticks(x, [r["source"].replace(" (recorded set)", "") for r in rows], rotation=20, fontsize=8)
    ax[2].set(ylabel="rotation per frame pair, √ lens covariance (deg)", title="How much the camera turns per frame")
    for a in ax:
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def export(rows: list[dict], shake: list[dict], labels: list[dict], path: Path = EXPORT_PATH,
           command: str = "") -> Path:
    """Write the motion ``rows``, the ``shake`` rows and the ``labels`` probe (with the command,
    the profile and the data version) as JSON, atomically."""
    from lib.study.recording import data_version
    atomic_write(path, json.dumps({"command": command, "profile": config.get_profile().name,
                                   "data_version": data_version(), "rows": rows, "shake": shake,
                                   "labels": labels}) + "\n")
    return path


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path``; DataError naming the file when it is missing or malformed."""
    from lib.study.calibration_ablation import recorded_rows
    doc = recorded_rows(path, "python -m lib.study.camera_motion --export", ("source", "pitch_deg", "roll_deg"))
    for key in ("shake", "labels"):
        if not isinstance(doc.get(key), list) or not doc[key]:
            raise DataError(f"{path}: no {key} rows; run python -m lib.study.camera_motion --export")
    return doc


def main(argv=None) -> int:
    """``python -m lib.study.camera_motion [--frames N] [--export]``: one JSON row per run."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.camera_motion", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=800, help="stereo pairs per run, from its start (default 800)")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.name} under docs/studies/")
    args = ap.parse_args(argv)
    if not 50 <= args.frames <= 5000:
        raise ConfigError(f"--frames {args.frames}: expected 50-5000")
    real_root = config.real_data_root()
    if args.export and not real_root:
        raise ConfigError("--export needs the real rows: set RACECAR_REAL_DATA")
    rows = real_rows(real_root, args.frames) if real_root else []
    if not real_root:
        print("RACECAR_REAL_DATA is not set: simulated rows only", file=sys.stderr)
    rows += set_rows(frames=args.frames)
    for row in rows:
        print(json.dumps({k: v for k, v in row.items() if k != "series"}))
    real = next((r for r in rows if r["source"] == "real PD run"), None)
    from lib.study.camera_shake import label_probe, shake_check
    shake = shake_check(real, real_root=real_root) if real else []
    labels = label_probe(real) if real else []
    for row in shake + labels:
        print(json.dumps(row))
    if args.export:
        cmd = "python -m lib.study.camera_motion " + " ".join(sys.argv[1:] if argv is None else argv)
        print(export(rows, shake, labels, command=cmd.strip()))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())
