"""The real track as the real car drove it: its layout from the camera's own motion (a side study
of issue 12).

The simulator's paper track was drawn from the paper's figure of the test environment: a 21.3 m
lap with a 5 m straight and 1.4 m bends. The real frames say how the real car turned. Per pair
of consecutive frames of one lens, :func:`lib.study.camera_motion.pair_motion` measures the
camera's yaw from the floor (a rotation moves every floor point alike, whatever its depth, so the
yaw does not depend on the assumed camera height); the real PD drives the same loop again and
again, so its labels repeat with the lap:

- :func:`lap_period`: the lap time, the lag of the labels' autocorrelation peak between
  :data:`LAP_RANGE_S` (the labels of a PD repeat lap after lap);
- :func:`lap_profiles`: the yaw rate on a :data:`GRID_S` grid, smoothed over :data:`SMOOTH_S`,
  cut into whole laps; each lap's yaw is scaled to turn exactly once (the loop closes; on the
  recorded sets the floor-measured yaw reads 5-20 % low), and divided by the speed it is the
  path's curvature per metre;
- the speed is the paper's 0.6 m/s (``config.SPEED_LOW``), the commanded one, and the frames
  confirm it independently of the camera model: at full lock (labels at +0.34 rad) the car turns
  on its smallest circle, :data:`lib.sim.track.CAR_MIN_RADIUS`, so the yaw rate there times
  that radius is the speed (:func:`full_lock_speed`);
- :func:`centreline`: the laps' mean curvature profile integrated into a closed centreline, the
  curvature capped at :data:`MAX_CURVATURE` (the simulator's tracks keep a radius of at least
  :data:`lib.sim.track.MIN_RADIUS`), the small closing gap spread along the lap;
- :func:`steering_response`: the yaw rate regressed on the lagged label, whose zero is the
  command on which the car drives straight (a steering trim);
- :func:`sim_check`: the method on rendered frames of the reconstructed track, where the truth
  is known (:func:`check_agreement`);
- :func:`layout_rows` / :func:`table`: the laps of the two real training runs against the paper
  track and the reconstructed one; :func:`figure`.

``python -m lib.study.real_track [--export]`` prints one JSON row per run (``--export`` writes
``docs/studies/real_track.json`` with the reconstructed track; the probes that record training
sets on it belong to :mod:`lib.study.track_variety`, which adds their rows to the same file).
The layout is fitted on the real PD training run only (``config.REAL_TRAIN_DIRS[0]``; the test
folder continues that drive and only scores); the person run, recorded a week later, is the
check.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, TrackError, one_line
from lib.io import atomic_write

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "real_track.json"
"""Where ``--export`` writes the study."""
LAP_RANGE_S = (10.0, 30.0)
"""Lap times :func:`lap_period` searches, s."""
GRID_S = 0.02
"""Time step of the resampled label and yaw-rate series, s."""
SMOOTH_S = 0.3
"""Width of the moving mean over the yaw rate, s (the per-pair yaw's noise is white)."""
TURN_RANGE = (0.6, 1.4)
"""Turns per lap the measured yaw may read (it reads 5-20 % low on the recorded sets); outside
it the lap time is not one lap."""
PROFILE_POINTS = 400
"""Points of a lap's curvature profile on the normalised arc."""
MAX_CURVATURE = 0.95
"""Largest curvature of the reconstructed centreline, 1/m (a radius of 1.05 m; the track loader's
spline then stays above its 1.0 m minimum)."""
SMOOTH_ARC_M = 0.5
"""Width of the periodic moving mean over the laps' mean curvature profile, m of arc."""
STEP_M = 0.25
"""Spacing of the reconstructed centreline's control points, m (as the paper track's)."""


def _grid(stamps_s, values, grid_s: float = GRID_S) -> tuple[np.ndarray, np.ndarray]:
    """Finite ``values`` at ``stamps_s`` linearly interpolated onto a ``grid_s`` grid."""
    t, v = np.asarray(stamps_s, float), np.asarray(values, float)
    ok = np.isfinite(t) & np.isfinite(v)
    if ok.sum() < 3:
        raise ConfigError(f"real_track: {int(ok.sum())} finite samples, need at least 3")
    t, v = t[ok], v[ok]
    if np.any(np.diff(t) <= 0):
        raise ConfigError("real_track: stamps are not strictly increasing")
    g = np.arange(t[0], t[-1], grid_s)
    return g, np.interp(g, t, v)


def lap_period(stamps_s, labels_rad, lo_s: float = LAP_RANGE_S[0], hi_s: float = LAP_RANGE_S[1]) -> dict:
    """The lap time: the lag in ``lo_s``..``hi_s`` at which the labels (clipped to ±0.34 rad, on
    the :data:`GRID_S` grid) correlate best with themselves -> ``period_s`` and ``r``. ConfigError
    when the run is shorter than twice ``lo_s`` (fewer than two laps cannot show a repeat)."""
    g, u = _grid(stamps_s, np.clip(np.asarray(labels_rad, float), -config.STEER_LIMIT, config.STEER_LIMIT))
    u = u - u.mean()
    span = g[-1] - g[0]
    if span < 2 * lo_s:
        raise ConfigError(f"real_track: a run of {span:.1f} s is too short to show a lap of at "
                          f"least {lo_s:g} s twice")
    best = (float("nan"), -2.0)
    for k in range(int(round(lo_s / GRID_S)), min(int(round(hi_s / GRID_S)), len(u) - 10) + 1):
        r = float(np.corrcoef(u[:-k], u[k:])[0, 1])
        if r > best[1]:
            best = (k * GRID_S, r)
    return {"period_s": best[0], "r": best[1]}


def yaw_rate(motion: dict) -> tuple[np.ndarray, np.ndarray]:
    """Pair mid-times (s) and yaw rates (rad/s, + left) of a :func:`lib.study.camera_motion.run_motion`
    result (pairs without a fit dropped)."""
    t = np.asarray(motion["t_s"], float) + np.asarray(motion["dt_s"], float) / 2
    w = np.asarray(motion["yaw_rad"], float) / np.asarray(motion["dt_s"], float)
    ok = np.isfinite(w)
    return t[ok], w[ok]


def lap_profiles(t_s, w_rad_s, period_s: float, speed_m_s: float = config.SPEED_LOW,
                 smooth_s: float = SMOOTH_S) -> list[dict]:
    """The whole laps of a yaw-rate series: per lap the measured turn (``yaw_deg``), the factor
    that makes it one turn (``scale``, its sign kept: a clockwise lap turns -360°), the
    ``kappa`` profile (1/m, :data:`PROFILE_POINTS` points on the normalised arc) and the gap
    between the lap's end and its start when integrated at ``speed_m_s`` (``closure_m``)."""
    if not (math.isfinite(period_s) and period_s > 0 and speed_m_s > 0):
        raise ConfigError(f"real_track: lap time {period_s!r} s and speed {speed_m_s!r} m/s must be positive")
    g, w = _grid(t_s, w_rad_s)
    k = max(1, int(round(smooth_s / GRID_S)))
    w = np.convolve(w, np.ones(k) / k, mode="same")
    n = int(round(period_s / GRID_S))
    laps = []
    for i in range(len(w) // n):
        seg = w[i * n:(i + 1) * n]
        turn = float(seg.sum() * GRID_S)
        scale = 2 * math.pi / abs(turn) if abs(turn) > 1e-6 else float("nan")
        psi = np.cumsum(seg * scale) * GRID_S
        x, y = (np.cumsum(speed_m_s * np.cos(psi)) * GRID_S, np.cumsum(speed_m_s * np.sin(psi)) * GRID_S)
        kappa = seg * scale / speed_m_s
        u = np.linspace(0.0, 1.0, PROFILE_POINTS, endpoint=False)
        laps.append({"lap": i, "start_s": float(g[i * n] - g[0]), "yaw_deg": math.degrees(turn),
                     "scale": scale, "closure_m": float(math.hypot(x[-1], y[-1])),
                     "kappa": np.interp(u, np.arange(n) / n, kappa)})
    if not laps:
        raise ConfigError(f"real_track: the series ({g[-1] - g[0]:.1f} s) holds no whole lap of {period_s:.1f} s")
    turns = np.array([abs(lap["yaw_deg"]) / 360.0 for lap in laps])
    if np.any((turns < TURN_RANGE[0]) | (turns > TURN_RANGE[1])):
        raise ConfigError(f"real_track: a lap of {period_s:.1f} s turns {', '.join(f'{x:.2f}' for x in turns)} "
                          f"times, not once (a track that repeats every half lap, or not a loop?)")
    return laps


def full_lock_speed(t_s, w_rad_s, stamps_s, labels_rad, scale: float, lag_s: float = 0.2) -> float:
    """The speed the frames imply, m/s: the median scaled yaw rate while the label ``lag_s``
    before was at full lock (within 0.01 rad of +0.34 or -0.34), times the car's smallest
    turning radius (:data:`lib.sim.track.CAR_MIN_RADIUS`); nan when the car never reached full lock."""
    from lib.sim.track import CAR_MIN_RADIUS
    u = np.interp(np.asarray(t_s, float) - lag_s, np.asarray(stamps_s, float),
                  np.clip(np.asarray(labels_rad, float), -config.STEER_LIMIT, config.STEER_LIMIT))
    lock = np.abs(u) >= config.STEER_LIMIT - 0.01
    if lock.sum() < 5:
        return float("nan")
    return float(np.median(np.abs(np.asarray(w_rad_s, float)[lock])) * abs(scale) * CAR_MIN_RADIUS)


def steering_response(t_s, w_rad_s, stamps_s, labels_rad, max_lag_s: float = 0.6) -> dict:
    """How the car turns for its command: the yaw rate regressed on the label ``lag_s`` before
    (the lag in 0..``max_lag_s`` of the best correlation) -> ``lag_s``, ``r``, ``slope`` (rad/s
    per rad), ``intercept`` (rad/s) and ``zero_yaw_command_rad`` (-intercept / slope: the command
    on which the car drives straight; a steering trim, + to the left). The slope carries the
    floor yaw's scale error; the zero-yaw command does not."""
    t, w = np.asarray(t_s, float), np.asarray(w_rad_s, float)
    stamps = np.asarray(stamps_s, float)
    u = np.clip(np.asarray(labels_rad, float), -config.STEER_LIMIT, config.STEER_LIMIT)
    best = None
    for lag in np.arange(0.0, max_lag_s + 1e-9, GRID_S):
        r = float(np.corrcoef(np.interp(t - lag, stamps, u), w)[0, 1])
        if best is None or r > best[1]:
            best = (float(lag), r)
    ul = np.interp(t - best[0], stamps, u)
    slope, intercept = np.polyfit(ul, w, 1)
    return {"lag_s": best[0], "r": best[1], "slope": float(slope), "intercept": float(intercept),
            "zero_yaw_command_rad": float(-intercept / slope)}


def centreline(kappa, length_m: float, step_m: float = STEP_M,
               max_curvature: float = MAX_CURVATURE) -> np.ndarray:
    """A closed centreline ((K, 2) m, counter-clockwise for a left-turning lap) from a curvature
    profile on the normalised arc of a ``length_m`` lap: the curvature capped at ``max_curvature``,
    the heading made to close on one turn, positions integrated and their closing gap spread
    linearly along the lap, resampled every ``step_m``."""
    kappa = np.clip(np.asarray(kappa, float), -max_curvature, max_curvature)
    n = len(kappa)
    ds = length_m / n
    dpsi = kappa * ds
    dpsi = dpsi + (math.copysign(2 * math.pi, dpsi.sum()) - dpsi.sum()) / n   # one whole turn
    psi = np.concatenate([[0.0], np.cumsum(dpsi)[:-1]])
    xy = np.cumsum(np.stack([np.cos(psi), np.sin(psi)], axis=1) * ds, axis=0)
    xy = np.vstack([[0.0, 0.0], xy[:-1]])
    gap = xy[-1] + np.array([math.cos(psi[-1]), math.sin(psi[-1])]) * ds
    xy = xy - np.outer(np.arange(n) / n, gap)
    k = max(8, int(round(length_m / step_m)))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1))])
    si = np.arange(k) * s[-1] / k
    closed = np.vstack([xy, xy[:1]])
    return np.stack([np.interp(si, s, closed[:, 0]), np.interp(si, s, closed[:, 1])], axis=1)


def run_laps(log, lens: str = "left", frames: int = 0) -> dict:
    """One run's layout: its lap time, the floor-measured yaw rate, its whole laps and the speed
    at full lock, from a DriveLog's ``lens`` frames (224x224 crops) in time order."""
    from lib.study.camera_motion import run_motion
    sel = np.flatnonzero(np.asarray(log.camera) == lens)
    order = sel[np.argsort(log.stamps_ns[sel], kind="stable")]
    if frames:
        order = order[:frames]
    stamps = log.stamps_ns[order] / 1e9
    labels = log.steering[order]
    period = lap_period(stamps, labels)
    t, w = yaw_rate(run_motion(log.images[order], stamps, lens))
    laps = lap_profiles(t, w, period["period_s"])
    scale = float(np.mean([lap["scale"] for lap in laps]))
    return {"lap_s": period["period_s"], "lap_r": period["r"], "laps": laps, "scale": scale,
            "full_lock_speed_m_s": full_lock_speed(t, w, stamps, labels, scale),
            "speed_m_s": config.SPEED_LOW, "steering": steering_response(t, w, stamps, labels)}


def mean_profile(run: dict) -> np.ndarray:
    """The mean of a run's laps' curvature profiles (1/m, :data:`PROFILE_POINTS` points)."""
    return np.mean([lap["kappa"] for lap in run["laps"]], axis=0)


def profile_stats(kappa, length_m: float) -> dict:
    """Lap length and the shares of its arc that are straight (|κ| < 0.15 1/m), bent right
    (κ < -0.15) and tighter than a 1.4 m radius (|κ| > 1/1.4), with the median and 95th
    percentile of |κ|."""
    k = np.asarray(kappa, float)
    a = np.abs(k)
    return {"length_m": float(length_m), "straight_%": 100 * float(np.mean(a < 0.15)),
            "right_%": 100 * float(np.mean(k < -0.15)), "tighter_than_1.4m_%": 100 * float(np.mean(a > 1 / 1.4)),
            "kappa_abs_median_1_m": float(np.median(a)), "kappa_abs_p95_1_m": float(np.percentile(a, 95))}


def track_profile(track) -> np.ndarray:
    """A :class:`lib.sim.track.Track`'s curvature on :data:`PROFILE_POINTS` points of its normalised arc."""
    u = np.linspace(0.0, 1.0, PROFILE_POINTS, endpoint=False)
    return np.interp(u * track.length, track.s, track.curvatures)


def reconstruct(run: dict, name: str = "real_feb") -> dict:
    """The track file (a dict of the simulator's format) of a :func:`run_laps` result: the mean
    of its laps' profiles as :func:`centreline`, the paper track's widths; validated by loading."""
    from lib.sim.track import MIN_RADIUS, load_track, track_from_dict
    paper = load_track("paper")
    kappa = mean_profile(run)
    length = run["lap_s"] * run["speed_m_s"]
    k = max(1, int(round(SMOOTH_ARC_M / (length / len(kappa)))))
    kappa = np.convolve(np.concatenate([kappa[-k:], kappa, kappa[:k]]), np.ones(k) / k, "same")[k:-k]
    cap = MAX_CURVATURE
    while True:
        doc = {"name": name, "centerline": np.round(centreline(kappa, length, max_curvature=cap), 4).tolist(),
               "lane_width": paper.lane_width, "line_width": paper.line_width,
               "border_width": paper.border_width,
               "design": {"tool": "lib.study.real_track.reconstruct", "lap_s": run["lap_s"],
                          "speed_m_s": run["speed_m_s"], "laps": len(run["laps"]),
                          "smooth_arc_m": SMOOTH_ARC_M, "max_curvature_1_m": round(cap, 3)}}
        try:
            track_from_dict(doc, source=f"the reconstructed track {name}")
            return doc
        except TrackError as exc:
            if "curvature radius" not in str(exc) or cap < 1.0 / (2 * MIN_RADIUS):
                raise
            cap -= 0.025   # the spline through the points overshoots the cap: lower it


def layout_rows(runs: dict, track_doc: dict) -> list[dict]:
    """One row per real run of ``runs`` ({name: :func:`run_laps`}), the paper track and the
    reconstructed track: lap time, turn measured per lap, closing gap, full-lock speed and
    :func:`profile_stats`."""
    from lib.sim.track import load_track, track_from_dict
    rows = []
    for name, run in runs.items():
        rows.append({"source": name, "lap_s": run["lap_s"], "lap_r": run["lap_r"], "laps": len(run["laps"]),
                     "yaw_per_lap_deg": float(np.mean([lap["yaw_deg"] for lap in run["laps"]])),
                     "closure_m": float(np.mean([lap["closure_m"] for lap in run["laps"]])),
                     "full_lock_speed_m_s": run["full_lock_speed_m_s"],
                     "zero_yaw_command_rad": run["steering"]["zero_yaw_command_rad"],
                     "yaw_per_command": run["steering"]["slope"] * run["scale"],
                     **profile_stats(mean_profile(run), run["lap_s"] * run["speed_m_s"])})
    for name, trk in (("sim paper track", load_track("paper")),
                      ("reconstructed track", track_from_dict(track_doc, "reconstructed"))):
        rows.append({"source": name, "lap_s": trk.length / config.SPEED_LOW,
                     **profile_stats(track_profile(trk), trk.length), "min_radius_m": trk.min_radius})
    return rows


def real_runs(real_root, frames: int = 0) -> dict:
    """{name: :func:`run_laps`} of the two real training folders (left lens): the PD run fits the
    layout, the person run checks it."""
    from lib.data.real import read_real_folder
    return {name: run_laps(read_real_folder(Path(real_root) / folder, "left"), "left", frames)
            for name, folder in zip(("real PD run", "real person run"), config.REAL_TRAIN_DIRS)}


def sim_check(track_doc: dict, frames: int = 1100, folder: Path | None = None) -> dict:
    """The method where the truth is known: the simulated PD driven ``frames`` paired frames
    (about 2.3 laps) on the reconstructed track (real timing, 0.6 m/s, recording seed 0, under
    ``folder``, default ``<data dir>/tracks/check``), its left frames in the real files' format
    through :func:`run_laps` -> {name: run} for :func:`layout_rows` and the track rebuilt from it."""
    from lib.data.sources import load_logs
    from lib.study.format_study import real_format
    from lib.study.recording import RecordSpec, record_set
    folder = Path(folder) if folder is not None else config.data_dir() / "tracks" / "check"
    shutil.rmtree(folder, ignore_errors=True)   # this study's scratch recording: made anew
    bags = record_set(RecordSpec("pd_check", "pd", frames, "ccw", 0.0, 0), folder, track=str(track_file(track_doc)))
    log = load_logs(bags[:1], camera="left")[0]
    return {"sim PD on the reconstructed track": run_laps(replace(log, images=real_format(log.images)), "left")}


def check_agreement(run: dict, track_doc: dict) -> dict:
    """How well :func:`sim_check`'s run gives back the track it drove: the true lap time at
    0.6 m/s and length, and the correlation of the measured curvature profile with the true one
    (both start at the track's start)."""
    from lib.sim.track import track_from_dict
    trk = track_from_dict(track_doc, "reconstructed")
    return {"true_lap_s": trk.length / config.SPEED_LOW, "true_length_m": trk.length,
            "profile_r_vs_truth": float(np.corrcoef(mean_profile(run), track_profile(trk))[0, 1])}


def export(rows: list[dict], runs: dict, track_doc: dict, probes: list[dict] | None = None,
           path: Path = EXPORT_PATH, command: str = "", extra: dict | None = None) -> Path:
    """Write the layout ``rows`` (:func:`layout_rows`), each real run's lap profiles, the
    reconstructed track and the ``probes`` rows (:func:`lib.study.track_variety.real_track_probe`,
    :func:`lib.study.track_variety.run_probe`) and any ``extra`` keys (the probes' ``follow``
    rows) to ``path`` atomically."""
    from lib.study.recording import data_version
    profile = config.get_profile()
    doc = {"command": command, "profile": profile.name, "data_version": data_version(profile),
           "rows": rows, "track": track_doc,
           "profiles": {name: [np.round(lap["kappa"], 4).tolist() for lap in run["laps"]]
                        for name, run in runs.items()},
           "probes": probes or [], **(extra or {})}
    return write_doc(doc, path)


def write_doc(doc: dict, path: Path = EXPORT_PATH) -> Path:
    """Write a study document (:func:`export`'s) to ``path`` atomically."""
    return atomic_write(path, json.dumps(doc, indent=1) + "\n")


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path`` (:func:`lib.study.calibration_ablation.recorded_rows`'s
    checks, plus its track and lap profiles); DataError naming the file when it is missing or
    malformed."""
    from lib.study.calibration_ablation import recorded_rows
    doc = recorded_rows(path, "python -m lib.study.real_track --export", ("source", "lap_s"))
    if not isinstance(doc.get("track"), dict) or not isinstance(doc.get("profiles"), dict):
        raise DataError(f"{path}: not a real-track study (needs its track and lap profiles)")
    return doc


def track_file(track_doc: dict | None = None, folder: Path | None = None) -> Path:
    """The reconstructed track (``track_doc``, default: the committed study's) as a track file
    under ``folder`` (default ``<data dir>/tracks``), written atomically when it differs; the
    path is what :func:`lib.study.recording.ensure_datasets` and the recorders take as ``track``."""
    doc = track_doc or load_export()["track"]
    folder = Path(folder) if folder is not None else config.data_dir() / "tracks"
    path = folder / f"{doc['name']}.json"
    text = json.dumps(doc, indent=1) + "\n"
    if not path.is_file() or path.read_text() != text:
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(path, text)
    return path


def table(rows: list[dict]) -> list[dict]:
    """The layout rows as the notebook's table (formatted; units in the names; blank where a
    row has no such value)."""
    fmt = {"lap_s": ".2f", "length_m": ".2f", "yaw_per_lap_deg": ".0f", "closure_m": ".2f",
           "full_lock_speed_m_s": ".2f", "zero_yaw_command_rad": "+.3f", "yaw_per_command": ".2f",
           "straight_%": ".1f", "right_%": ".1f", "tighter_than_1.4m_%": ".1f",
           "kappa_abs_median_1_m": ".2f", "kappa_abs_p95_1_m": ".2f", "profile_r_vs_truth": ".2f"}
    return [{"source": r["source"], **{k: format(r[k], f) if isinstance(r.get(k), (int, float)) else ""
                                       for k, f in fmt.items()}} for r in rows]


def figure(doc: dict):
    """Two panels: the reconstructed track beside the paper track (m), and the curvature along
    the lap (1/m against the share of the lap) of every real lap, the reconstructed and the
    paper track."""
    import matplotlib.pyplot as plt
    from lib.sim.track import load_track, track_from_dict
    paper, rec = load_track("paper"), track_from_dict(doc["track"], "reconstructed")
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.6))
    for trk, style, label in ((paper, "k--", "sim paper track"), (rec, "C3-", "reconstructed from the real PD run")):
        xy = np.vstack([trk.xy, trk.xy[:1]]) - trk.xy[0]
        a.plot(xy[:, 0], xy[:, 1], style, label=f"{label} ({trk.length:.1f} m)")
    a.set(xlabel="x (m)", ylabel="y (m)", title="Track centreline, start at (0, 0)")
    a.set_aspect("equal")
    a.legend(fontsize=8, loc="upper right")
    u = np.linspace(0.0, 1.0, PROFILE_POINTS, endpoint=False)
    for i, (name, laps) in enumerate(doc["profiles"].items()):
        for j, kappa in enumerate(laps):
            b.plot(u, kappa, color=f"C{i}", lw=0.8, alpha=0.8, label=f"{name}, lap {j + 1}")
    b.plot(u, track_profile(rec), "C3-", lw=2, label="reconstructed track")
    b.plot(u, track_profile(paper), "k--", label="sim paper track")
    b.set(xlabel="share of the lap", ylabel="curvature (1/m, + left)",
          title="Curvature along the lap (real: floor yaw / 0.6 m/s)")
    b.legend(fontsize=7)
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    """``python -m lib.study.real_track [--frames N] [--export]`` (the export keeps the file's probe rows)."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.real_track", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=0, help="left frames per real run (0: all)")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.relative_to(config.ROOT)}")
    args = ap.parse_args(argv)
    if args.frames < 0:
        raise ConfigError(f"--frames {args.frames}: must be 0 (all) or positive")
    root = config.real_data_root()
    if root is None:
        raise ConfigError("the real-track study reads the real training folders: set RACECAR_REAL_DATA")
    runs = real_runs(root, args.frames)
    doc = reconstruct(runs["real PD run"])
    check = sim_check(doc)
    rows = layout_rows({**runs, **check}, doc)
    rows[2].update(check_agreement(check["sim PD on the reconstructed track"], doc))
    for row in rows:
        print(json.dumps(row))
    if args.export:
        command = "python -m lib.study.real_track" + "".join(f" {a}" for a in (argv or sys.argv[1:]))
        old = load_export() if EXPORT_PATH.is_file() else {}
        print(export(rows, runs, doc, old.get("probes", []), command=command,
                     extra={k: old[k] for k in ("follow",) if k in old}))
    return 0


def merge_probes(old: list[dict], new: list[dict]) -> list[dict]:
    """``old`` probe rows without those that ``new`` replaces (the same probe and seed), then ``new``."""
    done = {(r["probe"], r["seed"]) for r in new}
    return [r for r in old if (r["probe"], r["seed"]) not in done] + list(new)


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())
