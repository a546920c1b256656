"""Closed-loop grids: conditions, one run, a cached grid of runs, the gain sweep, the comparison.

Every closed-loop number of the notebooks comes from :func:`closed_loop_grid`: each run is
cached (:class:`lib.cache.JsonCache` in ``runs/closed_loop/``) under a key of everything that
decides it, so notebook 04 can put all controllers in one table without re-running them.
"""
from __future__ import annotations

import collections
import itertools
import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lib import cache, config
from lib.config import Profile, get_profile
from lib.control import make_controller
from lib.control.pd import PDController
from lib.control.policy import ModelPolicy
from lib.io import file_digest
from lib.sim.trackgen import resolve_track
from lib.sim.world import delay_substeps, run_closed_loop
from lib.study.executor import map_jobs
from lib.study.timing import drive_latency_ms

DIRECTIONS = ("ccw", "cw")
"""Both driving directions on a track."""
CLOSED_LOOP_CODE = ("sim", "control", "config.py", "data", "models")
"""Parts of lib whose change makes cached closed-loop runs stale (the policy path included)."""
SUMMARY_KEYS = ("laps_completed", "off_track", "mean_abs_cte_m", "rms_cte_m", "max_abs_cte_m",
                "mean_abs_dsteer", "steer_jerk", "sim_time_s", "wall_time_s", "frames")
"""Keys of a run summary kept in grid rows."""


@dataclass(frozen=True)
class Condition:
    """One cell of a closed-loop grid."""

    speed: float
    """Speed set point, m/s."""
    direction: str
    """"ccw" or "cw"."""
    start: float
    """Start as a fraction of the track's arc length."""
    lighting: str
    """"constant" or "varied"."""


def conditions(profile: Profile | None = None, speeds=config.SPEEDS, directions=DIRECTIONS,
               starts=None, lightings=None) -> list[Condition]:
    """The grid speeds x directions x starts x lightings (starts and lightings from the profile)."""
    profile = profile or get_profile()
    starts = profile.starts if starts is None else starts
    lightings = profile.lightings if lightings is None else lightings
    return [Condition(float(v), d, float(s), li)
            for v, d, s, li in itertools.product(speeds, directions, starts, lightings)]


_POLICIES: collections.OrderedDict = collections.OrderedDict()
"""This process's model policies of the last few checkpoints, by (path, inode, mtime, ctime, size)."""
KEPT_POLICIES = 4
"""How many model policies a process keeps (a ResNet-18 and its onnxruntime session: ~100 MB)."""


def _model_policy(spec: str) -> ModelPolicy:
    """The policy of ``model:PATH``, built once per process and checkpoint file.

    Building one (load, export to onnxruntime) takes most of a second, about a tenth of a short
    run; :func:`run_closed_loop` resets it (frame buffer, timings) at the start of every run, so
    a reused policy drives exactly as a new one. A rewritten file (another inode, time or size)
    is built afresh. Up to :data:`KEPT_POLICIES` stay in memory with the process."""
    path = Path(spec[len("model:"):].strip())
    st = path.stat()
    key = (str(path.resolve()), st.st_ino, st.st_mtime_ns, st.st_ctime_ns, st.st_size)
    if key not in _POLICIES:
        _POLICIES[key] = make_controller(spec)
        while len(_POLICIES) > KEPT_POLICIES:
            _POLICIES.popitem(last=False)
    _POLICIES.move_to_end(key)
    return _POLICIES[key]


def build_controller(spec, track, seed: int, speed: float, keep: bool = True):
    """A controller from ``spec``: a controller itself (any callable but a string: returned as
    it is), a string for :func:`lib.control.make_controller` (a model
    checkpoint's policy is kept for this process's next run, :func:`_model_policy`, unless
    ``keep=False``: a second, separate object for the same checkpoint), or
    ``("pd", {"kp": ..., "kd": ...})`` for a PD with other gains."""
    if callable(spec) and not isinstance(spec, str):      # a controller already built
        return spec
    if isinstance(spec, (tuple, list)):
        kind, kwargs = spec
        if kind != "pd":
            raise ValueError(f"unknown controller tuple kind {kind!r}")
        return PDController(**kwargs)
    if keep and isinstance(spec, str) and spec.strip().startswith("model:") and \
            Path(spec.strip()[len("model:"):].strip()).is_file():
        return _model_policy(spec.strip())
    return make_controller(spec, track=track, seed=seed, speed=speed)


def run_one(spec, cond: Condition, track: str = "paper", laps: int = 1,
            latency_ms: float = config.PD_LATENCY_MS, actuation_ms: float = config.ACTUATION_MS,
            seed: int = 0, keep_frames: int = 0):
    """One closed-loop run of ``spec`` in ``cond``; returns the simulator's RunResult."""
    trk = resolve_track(track)     # a name, a path or random:SEED
    controller = build_controller(spec, trk, seed, cond.speed)
    with config.torch_threads(1):   # one run per core: a model policy runs on one thread
        return run_closed_loop(controller, track=trk, speed=cond.speed, laps=laps,
                               start=cond.start, direction=cond.direction,
                               lighting=cond.lighting, seed=seed, latency_ms=latency_ms,
                               actuation_ms=actuation_ms, keep_frames=keep_frames)


def run_condition(spec, cond: Condition, track: str = "paper", laps: int = 1,
                  latency_ms: float = config.PD_LATENCY_MS,
                  actuation_ms: float = config.ACTUATION_MS, seed: int = 0) -> dict:
    """Run ``spec`` in one condition; return a row of the condition and the run summary."""
    result = run_one(spec, cond, track, laps, latency_ms, actuation_ms, seed)
    row = asdict(cond)
    row["laps_asked"] = laps
    row.update({k: result.summary[k] for k in SUMMARY_KEYS if k in result.summary})
    row["off_track"] = int(row.get("off_track", 0))
    row["ended"] = result.ended
    return row


def _run_star(args):
    return run_condition(*args)


def _spec_key(spec) -> str:
    """A stable text for a controller spec; a model checkpoint adds its content hash."""
    if isinstance(spec, str) and spec.startswith("model:"):
        path = Path(spec[len("model:"):])
        digest = file_digest(path) if path.is_file() else "missing"
        return f"model:{path.name}:{digest}"
    return json.dumps(spec, sort_keys=True)


def delay_steps(latency_ms: float, actuation_ms: float) -> int:
    """Physics steps between a frame and its command reaching the servo: what a delay decides."""
    return delay_substeps((latency_ms + actuation_ms) / 1000.0)


def closed_loop_grid(spec, label: str, conds: list[Condition] | None = None,
                     profile: Profile | None = None, track: str = "paper",
                     laps: int | None = None, latency_ms: float = config.PD_LATENCY_MS,
                     actuation_ms: float = config.ACTUATION_MS, workers: int = 2,
                     use_cache: bool = True, progress: bool = True,
                     client=None) -> list[dict]:
    """Run ``spec`` over a grid of conditions (default: the profile's), in parallel processes.

    Returns one row per condition (see :func:`run_condition`) with ``controller = label``.
    Each run is cached in ``runs/closed_loop/<label>-<profile>.json`` (label made file-safe)
    under a key of everything that decides it (spec and checkpoint hash, condition, track,
    laps, the delay in physics steps, seed, simulator/policy code), so a later call — another
    notebook, or a grid with more conditions — runs only what is missing. The runs execute
    through :func:`lib.study.executor.map_jobs`: ``workers`` spawned local processes, or a Dask
    ``client`` (or the scheduler named by ``RACECAR_DASK_SCHEDULER``), with the same rows either
    way. From a script, call this under ``if __name__ == "__main__":``.
    """
    profile = profile or get_profile()
    conds = conds if conds is not None else conditions(profile)
    laps = profile.laps if laps is None else laps
    common = [_spec_key(spec), track, laps, delay_steps(latency_ms, actuation_ms), profile.seed,
              cache.code_version(CLOSED_LOOP_CODE)]
    keys = [cache.content_key(*common, asdict(c)) for c in conds]
    store = cache.JsonCache(_grid_path(label, profile))
    stored = store.entries() if use_cache else {}
    todo = [(k, c) for k, c in zip(keys, conds) if k not in stored]
    cache.count("closed_loop", hit=True, n=len(conds) - len(todo))
    cache.count("closed_loop", hit=False, n=len(todo))
    jobs = [(spec, c, track, laps, latency_ms, actuation_ms, profile.seed) for _, c in todo]
    new = map_jobs(_run_star, jobs, workers, client, desc=f"closed loop: {label}",
                   progress=progress)
    for (k, _), row in zip(todo, new):
        row["controller"] = label
        row["latency_ms"] = latency_ms
        stored[k] = row
    if use_cache and todo:
        store.put({k: stored[k] for k, _ in todo})
    return [dict(stored[k], controller=label) for k in keys]


def _grid_path(label: str, profile: Profile) -> Path:
    """runs/closed_loop/<label as a file name>-<profile>.json."""
    slug = re.sub(r"[^A-Za-z0-9._=-]+", "_", label).strip("_")
    return config.runs_dir() / "closed_loop" / f"{slug}-{profile.name}.json"


def load_grid(label: str, profile: Profile | None = None) -> list[dict] | None:
    """Every cached run of ``label`` (from any notebook), or None."""
    profile = profile or get_profile()
    entries = cache.JsonCache(_grid_path(label, profile)).entries()
    return list(entries.values()) if entries else None


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for the default z), as fractions.

    With few runs a plain k/n says too much: 7 of 16 runs is 0.44 with an interval of
    0.23-0.67. Returns (0, 1) for n = 0.
    """
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def aggregate(rows: list[dict], by=("controller", "speed")) -> list[dict]:
    """Summarise grid rows per group: runs, full runs (all laps) with their 95 % Wilson interval
    (``full_ci95_lo``, ``full_ci95_hi``, fractions), laps, |CTE|, off-track, smoothness."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in by), []).append(row)
    out = []
    for key, rs in groups.items():
        laps = np.array([r["laps_completed"] for r in rs], float)
        asked = np.array([r["laps_asked"] for r in rs], float)
        full = int(np.sum(laps >= asked))
        lo, hi = wilson_interval(full, len(rs))
        out.append({**dict(zip(by, key)),
                    "runs": len(rs),
                    "full_runs": full,
                    "full_ci95_lo": round(lo, 3),
                    "full_ci95_hi": round(hi, 3),
                    "laps_mean": float(laps.mean()),
                    "laps_of": int(asked.max()),
                    "mean_abs_cte_m": float(np.mean([r["mean_abs_cte_m"] for r in rs])),
                    "max_abs_cte_m": float(np.max([r["max_abs_cte_m"] for r in rs])),
                    "off_track": int(sum(r["off_track"] for r in rs)),
                    "mean_abs_dsteer": float(np.mean([r["mean_abs_dsteer"] for r in rs]))})
    return out


def gain_sweep(gains=None, speeds=config.SPEEDS, profile: Profile | None = None,
               track: str = "paper", laps: int | None = None, workers: int = 2) -> list[dict]:
    """PD over the grid Kp x Kd (the profile's ``sweep_gains``) at each speed, ccw, start 0.

    Returns rows with kp, kd, speed, laps_completed, mean_abs_cte_m, off_track ...
    """
    profile = profile or get_profile()
    gains = profile.sweep_gains if gains is None else gains
    laps = profile.sweep_laps if laps is None else laps
    rows = []
    for kp, kd in itertools.product(gains, gains):
        conds = [Condition(float(v), "ccw", 0.0, "constant") for v in speeds]
        for row in closed_loop_grid(("pd", {"kp": kp, "kd": kd}), f"sweep_kp{kp}_kd{kd}", conds,
                                    profile, track, laps, workers=workers, progress=False):
            rows.append({"kp": kp, "kd": kd, **row})
    return rows


def compare_controllers(specs: dict, conds: list[Condition], profile: Profile | None = None,
                        **grid_kw) -> list[dict]:
    """Closed-loop grid rows of several controllers: {label: "pd" | checkpoint path}.

    Checkpoints drive as ``model:<path>`` with their drive latency
    (:func:`lib.study.timing.drive_latency_ms`); the PD
    with config.PD_LATENCY_MS. Runs cached by earlier notebooks under the same label are reused.
    """
    rows = []
    for label, spec in specs.items():
        if isinstance(spec, (str, Path)) and str(spec).endswith(".pt"):
            lat = drive_latency_ms(spec)
            spec = f"model:{spec}"
        else:
            lat = config.PD_LATENCY_MS
        rows += closed_loop_grid(spec, label, conds, profile, latency_ms=lat, **grid_kw)
    return rows


