"""The tape ahead of the car, and how closely the steering labels follow it: real runs against
recorded sets, and what the simulated car would need to look like the real one.

The label goal of issue 12 is missed for the PD (docs/DECISIONS.md, "The tape's sheen and its
width"), and the labels' spectrum puts 5-6 times the simulated power in the real PD's labels
below 1 Hz (a slow weaving the simulated car does not have). This study asks the frames what the
car was steering *for*:

- :func:`tape_path` back-projects the red tape's centre per image row of one 224x224 crop
  (:func:`lib.study.calibration_features.tape_component` and ``row_features``, 640x360 pixels)
  onto the floor with the renderer's camera (:data:`lib.sim.camera.GEOMETRY`: height, focal
  length, principal point; the left lens) and fits Y = c0 + c1 X + c2 X² (X forward, Y left, m)
  over :data:`FIT_RANGE_M`: the tape's curvature κ = 2 c2 / (1 + c1²)^1.5 (1/m, + bends left)
  and its farthest traced distance. The parabola's curvature at the car overestimates a
  circular bend's 1/R (about 1.5x on the paper track's 1.4 m bends; the same estimator runs on
  real and simulated crops, so they compare on one scale). A floor line stays a line under any error of the assumed
  geometry, so "straight or not" holds on real frames; κ's scale and the tape's heading
  depend on the geometry (the heading most, which is why it is not reported);
- :func:`follow_stats` relates one run's labels to its tape: the label at t + lag regressed on
  κ(t) by least squares for lags of :data:`LAGS_S` (the tape is ahead of the car, so labels
  follow it late), at the lag of the best correlation: r, intercept (rad) and slope
  (rad per 1/m); and the median label on frames whose tape is straight (|κ| <
  :data:`STRAIGHT_KAPPA`);
- :func:`floor_speed` measures the car's speed from two consecutive frames: floor corners in
  crop rows :data:`SPEED_ROWS` tracked by pyramidal Lucas-Kanade optical flow, back-projected
  onto the floor as above, the median forward displacement over the frames' interval. On the
  recorded sets (0.6 m/s) it reads about 10 % low; it scales with the assumed height and focal
  length (the focal length is a prior the frames cannot identify);
- :func:`set_rows` measures the recorded sets the models train on the same way (the PD's
  ``pd_train`` and the person-like driver's ``human_ccw`` / ``human_cw``);
- :func:`probe_rows` records short PD sets like ``pd_train`` (real timing, both directions,
  0.6 m/s) with the car changed inside :func:`car_changes` (cornering stiffness, servo lag and
  rate, a steering offset: the wheels point ``offset_rad`` right of the command), to see which
  change of the car moves the simulated statistics towards the real ones. A probe, not a model:
  the car is restored on exit, and nothing here changes the recorded sets or the simulator.

``python -m lib.study.tape_ahead [--frames 400] [--export]`` prints one JSON row per run and
probe (``--export`` writes ``docs/studies/tape_ahead.json``). Real rows come from the two training
folders only (``config.REAL_TRAIN_DIRS``).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from lib import config
from lib.data.real import read_real_folder
from lib.data.sources import load_logs
from lib.errors import ConfigError, one_line
from lib.io import atomic_write
from lib.study.calibration_features import col640, row640, row_features, tape_component
from lib.study.realstats import label_stats

FIT_RANGE_M = (0.3, 1.6)
"""Forward distances of the tape points the parabola is fitted to, m (the detector's ROI, rows
200:360, sees about 0.25-4 m; beyond 1.6 m a crop row spans over 0.1 m)."""
MIN_POINTS = 8
"""Fewest traced rows inside :data:`FIT_RANGE_M` for a fit."""
MAX_KAPPA = 2.5
"""Curvatures beyond this (1/m; the track's limit is 1/0.9 m) are fits to a broken trace, left out."""
STRAIGHT_KAPPA = 0.15
"""A frame's tape counts as straight below this |κ|, 1/m (a 6.7 m radius: 3 cm off a chord at 1 m)."""
LAGS_S = tuple(round(0.1 * k, 1) for k in range(21))
"""Lags of the label behind the tape tried by :func:`follow_stats`, s."""
SPEED_ROWS = (120, 200)
"""Crop rows whose floor corners :func:`floor_speed` tracks (about 0.35-0.75 m ahead, above the
bumper)."""
EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "tape_ahead.json"
"""Where ``--export`` writes the rows."""
PROBES = ({"name": "as calibrated"},
          {"name": "steering offset 0.14 rad", "offset_rad": 0.14},
          {"name": "cornering stiffness x0.3", "stiffness_scale": 0.3},
          {"name": "servo lag 0.15 s, 2 rad/s", "servo_tau_s": 0.15, "servo_rate": 2.0},
          {"name": "wheel wander 0.05 rad, 1 s", "wander_rad": 0.05, "wander_tau_s": 1.0},
          {"name": "wheel wander 0.1 rad, 1 s", "wander_rad": 0.1, "wander_tau_s": 1.0},
          {"name": "detector rows 288:360", "roi_top": 288},
          {"name": "camera pitched 4.6° down", "pitch_deg": 4.57})
"""The changes :func:`probe_rows` records with: keyword arguments of :func:`car_changes`,
``roi_top`` for :func:`detector_top` and ``pitch_deg`` for :func:`pitched`. The offset is the real
PD run's median label on straight tape, the top row the real contour's median, the pitch the
stereo fit's left horizon (row 152; the renderer keeps the border lines' level camera)."""


def tape_path(crop: np.ndarray, geometry=None) -> dict | None:
    """The tape ahead in one (224, 224, 3) BGR crop -> ``kappa`` (1/m), ``x_max_m`` (farthest
    traced point), ``points`` (rows used), or None when fewer than :data:`MIN_POINTS` rows are
    traced within :data:`FIT_RANGE_M` or the fit's |κ| exceeds :data:`MAX_KAPPA`.

    ``geometry``: a :class:`lib.sim.calib.CameraGeometry` (default: the renderer's); the left
    lens's principal point row is used."""
    if crop.ndim != 3 or crop.shape[:2] != (config.REAL_SIZE, config.REAL_SIZE):
        raise ConfigError(f"tape_path: expected a ({config.REAL_SIZE}, {config.REAL_SIZE}, 3) crop, "
                          f"got shape {crop.shape}")
    if geometry is None:
        from lib.sim.camera import GEOMETRY as geometry
    comp, _ = tape_component(crop)
    if comp is None:
        return None
    rows = row_features(crop, comp)
    x, y = _floor(rows[:, 1], rows[:, 0], geometry, margin_px=1.0)   # forward, left, m
    keep = (x >= FIT_RANGE_M[0]) & (x <= FIT_RANGE_M[1])
    if keep.sum() < MIN_POINTS:
        return None
    c2, c1, _ = np.polyfit(x[keep], y[keep], 2)
    kappa = float(2.0 * c2 / (1.0 + c1 * c1) ** 1.5)
    if abs(kappa) > MAX_KAPPA:
        return None
    return {"kappa": kappa, "x_max_m": float(x[keep].max()), "points": int(keep.sum())}


def floor_xy(i, j, geometry=None) -> tuple[np.ndarray, np.ndarray]:
    """Crop pixels (column i, row j of the 224x224 crop; floats) -> floor (X forward, Y left), m,
    for the ``geometry``'s left lens (default: the renderer's); rows at or above the horizon give
    non-finite values."""
    if geometry is None:
        from lib.sim.camera import GEOMETRY as geometry
    return _floor(col640(np.asarray(i, float)), row640(np.asarray(j, float)), geometry)


def _floor(u, v, geometry, margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """640x360 pixels (u, v) -> floor (X forward, Y left), m, through the left lens of
    ``geometry`` (level pinhole); nan at rows within ``margin_px`` below the horizon or above it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(v > geometry.cy_left + margin_px, geometry.height * geometry.fy / (v - geometry.cy_left), np.nan)
    return x, -(u - geometry.cx) * x / geometry.fx


def floor_speed(crops, stamps_s, geometry=None, max_dt_s: float = 0.06) -> np.ndarray:
    """The car's forward speed, m/s, between each pair of consecutive crops ((N, 224, 224, 3),
    stamps s in time order) at most ``max_dt_s`` apart: up to 200 corners in :data:`SPEED_ROWS`
    (inside columns 20-204) tracked by ``cv2.calcOpticalFlowPyrLK``, the median of their forward
    floor displacement over the interval. Pairs with fewer than 10 tracked corners are skipped."""
    import cv2
    stamps = np.asarray(stamps_s, float)
    if len(crops) != len(stamps) or len(stamps) < 2:
        raise ConfigError(f"floor_speed: {len(crops)} crops and {len(stamps)} stamps: need at least 2, one stamp each")
    mask = np.zeros((config.REAL_SIZE, config.REAL_SIZE), np.uint8)
    mask[SPEED_ROWS[0]:SPEED_ROWS[1], 20:config.REAL_SIZE - 20] = 255
    out = []
    for a, b, dt in zip(crops[:-1], crops[1:], np.diff(stamps)):
        if not 0.0 < dt <= max_dt_s:
            continue
        ga, gb = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), cv2.cvtColor(b, cv2.COLOR_BGR2GRAY)
        p = cv2.goodFeaturesToTrack(ga, 200, 0.01, 5, mask=mask)
        if p is None or len(p) < 10:
            continue
        q, ok, _ = cv2.calcOpticalFlowPyrLK(ga, gb, p, None, winSize=(15, 15), maxLevel=2)
        ok = ok.ravel() == 1
        if ok.sum() < 10:
            continue
        xa, _ = floor_xy(p[ok, 0, 0], p[ok, 0, 1], geometry)
        xb, _ = floor_xy(q[ok, 0, 0], q[ok, 0, 1], geometry)
        out.append(float(np.nanmedian(xa - xb)) / dt)
    return np.array(out)


def follow_stats(crops, labels_rad, stamps_s, geometry=None) -> dict:
    """How one run's labels follow its tape (crops (N, 224, 224, 3), labels rad, stamps s, in time
    order): ``frames``, ``traced`` (share with a :func:`tape_path`), ``kappa_abs_median``,
    ``straight_share``, ``label_median``, ``label_straight_median`` (labels clipped to
    ±STEER_LIMIT), and at the best of :data:`LAGS_S`: ``lag_s``, ``r``, ``intercept_rad``,
    ``slope`` (label = intercept + slope κ)."""
    stamps = np.asarray(stamps_s, float)
    lab = np.clip(np.asarray(labels_rad, float), -config.STEER_LIMIT, config.STEER_LIMIT)
    if not (len(crops) == len(lab) == len(stamps)) or len(stamps) < 10:
        raise ConfigError(f"follow_stats: {len(crops)} crops, {len(lab)} labels, {len(stamps)} "
                          "stamps: need at least 10 of each, as many of each")
    if np.any(np.diff(stamps) < 0):
        raise ConfigError("follow_stats: stamps are not in time order")
    paths = [tape_path(c, geometry) for c in crops]
    kappa = np.array([p["kappa"] if p else np.nan for p in paths])
    traced = np.isfinite(kappa)
    if traced.sum() < 10:
        raise ConfigError(f"follow_stats: the tape is traced in only {int(traced.sum())} of "
                          f"{len(crops)} frames")
    t = stamps - stamps[0]
    best = None
    for lag in LAGS_S:
        ok = traced & (t + lag <= t[-1])
        if ok.sum() < 10:                      # the run is too short for this lag
            break
        later = np.interp(t[ok] + lag, t, lab)
        r = float(np.corrcoef(kappa[ok], later)[0, 1])
        if best is None or r > best[1]:
            slope, intercept = np.polyfit(kappa[ok], later, 1)
            best = (lag, r, float(intercept), float(slope))
    straight = traced & (np.abs(kappa) < STRAIGHT_KAPPA)          # nan compares False
    return {"frames": len(crops), "traced": float(traced.mean()),
            "kappa_abs_median": float(np.median(np.abs(kappa[traced]))),
            "straight_share": float(straight.sum() / traced.sum()),
            "label_median": float(np.median(lab)),
            "label_straight_median": float(np.median(lab[straight])) if straight.any() else float("nan"),
            "lag_s": best[0], "r": best[1], "intercept_rad": best[2], "slope": best[3]}


@contextlib.contextmanager
def car_changes(offset_rad: float = 0.0, stiffness_scale: float = 1.0, servo_tau_s: float | None = None,
                servo_rate: float | None = None, wander_rad: float = 0.0, wander_tau_s: float = 1.0,
                seed: int = 0):
    """Inside the block every :class:`lib.sim.car.Car` of this process has its wheels
    ``offset_rad`` to the right of the servo's angle (a steering trim: the command that drives
    straight is ``offset_rad``) plus a slow wander (an Ornstein-Uhlenbeck process of std
    ``wander_rad`` and correlation time ``wander_tau_s``, per car from ``make_rng(seed,
    "wheel-wander", k)`` for the k-th car built in the block: the wheels do not go quite where
    they are steered, as on a slippery floor or with play in the linkage), both axles' cornering
    stiffness scaled by ``stiffness_scale``, and the servo's time constant / rate limit set to
    ``servo_tau_s`` / ``servo_rate`` (None: unchanged). Everything is restored on exit, also
    after an error. A probe for this process only: worker processes do not see it."""
    from lib.sim import car as carmod
    for name, value, low, high in (("offset_rad", offset_rad, -0.34, 0.34), ("stiffness_scale", stiffness_scale, 0.05, 5.0),
                                   ("servo_tau_s", servo_tau_s, 0.005, 1.0), ("servo_rate", servo_rate, 0.1, 50.0),
                                   ("wander_rad", wander_rad, 0.0, 0.34), ("wander_tau_s", wander_tau_s, 0.01, 30.0)):
        if value is None:
            continue
        try:
            good = math.isfinite(float(value)) and low <= float(value) <= high
        except (TypeError, ValueError):
            good = False
        if not good:
            raise ConfigError(f"car_changes: {name} {value!r} outside {low:g}..{high:g}")
    saved = {k: getattr(carmod, k) for k in ("C_FRONT", "C_REAR", "SERVO_TAU", "SERVO_RATE")}
    step, init = carmod.Car.step, carmod.Car.__init__
    built = [0]
    decay = math.exp(-1.0 / (carmod.PHYSICS_HZ * wander_tau_s))
    kick = wander_rad * math.sqrt(1.0 - decay * decay)

    def counted_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._wander_rng = config.make_rng(seed, "wheel-wander", built[0])
        self._wander = float(self._wander_rng.normal(0.0, wander_rad)) if wander_rad else 0.0
        built[0] += 1

    def offset_step(self):
        if wander_rad:
            self._wander = decay * self._wander + kick * float(self._wander_rng.normal())
        shift = offset_rad - self._wander
        steer, target = self.steer, self.steer_target
        self.steer, self.steer_target = steer - shift, target - shift   # the wheels' angle
        try:
            step(self)
        finally:
            self.steer, self.steer_target = self.steer + shift, target

    try:
        carmod.C_FRONT, carmod.C_REAR = saved["C_FRONT"] * stiffness_scale, saved["C_REAR"] * stiffness_scale
        if servo_tau_s is not None:
            carmod.SERVO_TAU = float(servo_tau_s)
        if servo_rate is not None:
            carmod.SERVO_RATE = float(servo_rate)
        if offset_rad or wander_rad:
            carmod.Car.__init__, carmod.Car.step = counted_init, offset_step
        yield
    finally:
        carmod.Car.__init__, carmod.Car.step = init, step
        for k, v in saved.items():
            setattr(carmod, k, v)


@contextlib.contextmanager
def detector_top(top_row: int | None = None):
    """Inside the block the authors' detector (:func:`lib.control.lane.detect_line`) searches
    frame rows ``top_row``:360 instead of ``config.ROI_ROWS`` (None: unchanged): a PD whose
    contour ends no higher than ``top_row``, as the real contour does (its median top row is 288,
    docs/DECISIONS.md "What the detector sees"). Restored on exit; this process only."""
    saved = config.ROI_ROWS
    if top_row is not None and not (isinstance(top_row, int) and saved[0] <= top_row <= saved[1] - 20):
        raise ConfigError(f"detector_top: top row {top_row!r} outside {saved[0]}..{saved[1] - 20}")
    try:
        if top_row is not None:
            config.ROI_ROWS = (top_row, saved[1])
        yield
    finally:
        config.ROI_ROWS = saved


def pitched(pitch_deg: float):
    """A :class:`lib.study.recording.Undo` whose camera is the renderer's pitched ``pitch_deg``
    down (both lenses; the renderer's room is drawn for a level camera, so its walls leave the
    crop). :func:`tape_path` keeps reading its frames with the level geometry, as it reads the
    real ones."""
    from dataclasses import replace

    from lib.sim.camera import GEOMETRY
    from lib.study.recording import Undo
    if not (isinstance(pitch_deg, (int, float)) and math.isfinite(pitch_deg) and 0.0 <= pitch_deg <= 15.0):
        raise ConfigError(f"pitched: pitch {pitch_deg!r} deg outside 0..15")
    return Undo(geometry=replace(GEOMETRY, pitch=math.radians(pitch_deg)))


def real_rows(real_root) -> list[dict]:
    """One :func:`follow_stats` row (with its label statistics) per real training folder, left lens."""
    rows = []
    for name, folder in zip(("real PD run", "real person run"), config.REAL_TRAIN_DIRS):
        rows.append(run_row(name, read_real_folder(Path(real_root) / folder, "left")))
    return rows


def set_rows(profile=None, names=("pd_train", "human_ccw", "human_cw")) -> list[dict]:
    """One row per recorded set of ``names`` (the profile's, recorded if missing; each set's
    first bag, left lens, in the real files' format): as :func:`real_rows`."""
    from lib.study.format_study import real_format
    from lib.study.recording import ensure_datasets
    sets = ensure_datasets(profile or config.get_profile())
    return [run_row(f"sim {name} (recorded set)", load_logs(sets[name][:1], camera="left")[0], real_format)
            for name in names]


def run_row(source: str, log, to_crops=None) -> dict:
    """One run's row: :func:`follow_stats`, the label statistics and the floor speed of a DriveLog
    in time order (``to_crops``: a function turning its images into 224x224 crops; None: they are)."""
    order = np.argsort(log.stamps_ns, kind="stable")
    stamps, labels = log.stamps_ns[order] / 1e9, log.steering[order]
    crops = log.images[order] if to_crops is None else to_crops(log.images[order])
    return {"source": source, **follow_stats(crops, labels, stamps), **_labels(stamps, labels),
            **_speed(crops, stamps)}


def _speed(crops, stamps_s) -> dict:
    """Median and quartiles of :func:`floor_speed` over one run, m/s."""
    v = floor_speed(crops, stamps_s)
    q = np.percentile(v, [25, 50, 75]) if v.size else [float("nan")] * 3
    return {"speed_median_m_s": float(q[1]), "speed_q25_m_s": float(q[0]), "speed_q75_m_s": float(q[2]),
            "speed_pairs": int(v.size)}


def _labels(stamps_s, labels_rad) -> dict:
    """Mean abs rate and autocorrelation at 0.2 s of one run's labels (label_stats, which clips)."""
    s = label_stats(stamps_s, labels_rad)
    return {"mean_abs_rate": s["mean_abs_rate"], "ac_0.2s": s["ac_0.2s"]}


def pd_probe_runs(folder: Path, frames: int = 400, seed: int = 0, undo=None):
    """The probes' PD sets: ``frames`` paired frames per direction (ccw from the start, cw from
    half a lap; real timing; paper track; 0.6 m/s; recording seeds ``seed`` and ``seed`` + 10),
    recorded under ``folder`` (with ``undo``, a :class:`lib.study.recording.Undo`) -> per
    direction and bag ``(direction, stamps s, labels rad, images)``, left lens, in time order."""
    from lib.study.recording import RecordSpec, record_set
    for i, (direction, start) in enumerate((("ccw", 0.0), ("cw", 0.5))):
        bags = record_set(RecordSpec(f"pd_{direction}", "pd", frames, direction, start, seed + 10 * i),
                          Path(folder) / direction, undo=undo)
        for log in load_logs(bags, camera="left"):
            order = np.argsort(log.stamps_ns, kind="stable")
            yield direction, log.stamps_ns[order] / 1e9, log.steering[order], log.images[order]


def probe_rows(frames: int = 400, probes=PROBES, seed: int = 0) -> list[dict]:
    """Per probe of ``probes``: a PD set of ``frames`` paired frames per direction (ccw from the
    start, cw from half a lap; real timing; paper track; 0.6 m/s) recorded inside
    :func:`car_changes`, left lens: :func:`follow_stats` of the ccw run (the real runs turn left
    on average) and the label statistics of both runs pooled."""
    from lib.study.experts import pool_stats
    from lib.study.format_study import real_format
    rows = []
    for probe in probes:
        changes = {k: v for k, v in probe.items() if k not in ("name", "roi_top", "pitch_deg")}
        undo = pitched(probe["pitch_deg"]) if "pitch_deg" in probe else None
        with (tempfile.TemporaryDirectory(prefix="tape-ahead-") as tmp, car_changes(**changes),
              detector_top(probe.get("roi_top"))):
            stats, follow = [], None
            for direction, stamps, lab, images in pd_probe_runs(Path(tmp), frames, seed, undo):
                stats.append(label_stats(stamps, lab))
                if direction == "ccw" and follow is None:
                    crops = real_format(images)
                    follow = {**follow_stats(crops, lab, stamps), **_speed(crops, stamps)}
        pooled = pool_stats(stats)
        rows.append({"source": f"sim PD, {probe['name']}", **changes, "roi_top": probe.get("roi_top"),
                     "pitch_deg": probe.get("pitch_deg"), **follow,
                     "mean_abs_rate": pooled["mean_abs_rate"], "ac_0.2s": pooled["ac_0.2s"]})
    return rows


def export(rows: list[dict], path: Path = EXPORT_PATH, command: str = "") -> Path:
    """Write ``rows`` (with the command, the profile and the data version) as JSON, atomically."""
    from lib.study.recording import data_version
    atomic_write(path, json.dumps({"command": command, "profile": config.get_profile().name,
                                   "data_version": data_version(), "rows": rows}, indent=1) + "\n")
    return path


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path``; DataError naming the file when it is missing or malformed."""
    from lib.study.calibration_ablation import recorded_rows
    return recorded_rows(path, "python -m lib.study.tape_ahead --export", ("source", "r", "label_straight_median"))


def table(rows: list[dict]) -> list[dict]:
    """The rows as the notebook's table: how the labels follow the tape, and their roughness."""
    return [{"run (left lens)": r["source"], "r (label ~ κ)": f"{r['r']:.2f}", "lag s": f"{r['lag_s']:.1f}",
             "intercept rad": f"{r['intercept_rad']:+.3f}", "slope rad·m": f"{r['slope']:.3f}",
             "median abs κ 1/m": f"{r['kappa_abs_median']:.2f}", "median label rad": f"{r['label_median']:+.3f}",
             "median label, straight tape rad": f"{r['label_straight_median']:+.3f}",
             "speed from floor flow m/s": f"{r['speed_median_m_s']:.2f}",
             "rate rad/s": f"{r['mean_abs_rate']:.2f}", "ac 0.2 s": f"{r['ac_0.2s']:.2f}"} for r in rows]


def main(argv=None) -> int:
    """``python -m lib.study.tape_ahead [--frames N] [--export]``: one JSON row per run and probe."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.tape_ahead", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400, help="paired frames per direction and probe (default 400)")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.name} under docs/studies/")
    args = ap.parse_args(argv)
    if not 50 <= args.frames <= 5000:
        raise ConfigError(f"--frames {args.frames}: expected 50-5000")
    real_root = config.real_data_root()
    rows = real_rows(real_root) if real_root else []
    if not real_root:
        print("RACECAR_REAL_DATA is not set: simulated rows only", file=sys.stderr)
    rows += set_rows() + probe_rows(args.frames)
    for row in rows:
        print(json.dumps(row))
    if args.export:
        cmd = "python -m lib.study.tape_ahead " + " ".join(sys.argv[1:] if argv is None else argv)
        print(export(rows, command=cmd.strip()))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())
