"""Closed-loop grids, the gain sweep and the recorded data sets that the notebooks share.

Every closed-loop number of the notebooks comes from :func:`closed_loop_grid` (cached as JSON in
``runs/closed_loop/``, so notebook 04 can put all controllers in one table without re-running
them), and every simulated data set from :func:`ensure_datasets` (bags under ``data/``,
regenerated when missing or stale).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from lib import config
from lib.config import DATA_DIR, RUNS_DIR, Profile, get_profile
from lib.io import atomic_write

DIRECTIONS = ("ccw", "cw")
"""Both driving directions on a track."""
CACHE_STATS = {"runs_run": 0, "runs_cached": 0}
"""How many closed-loop grids this process ran and read from the cache (for run-time notes)."""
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


def build_controller(spec, track, seed: int, speed: float):
    """A controller from ``spec``: a string for :func:`lib.control.make_controller`, or
    ``("pd", {"kp": ..., "kd": ...})`` for a PD with other gains."""
    if isinstance(spec, (tuple, list)):
        kind, kwargs = spec
        if kind != "pd":
            raise ValueError(f"unknown controller tuple kind {kind!r}")
        from lib.control.pd import PDController
        return PDController(**kwargs)
    from lib.control import make_controller
    return make_controller(spec, track=track, seed=seed, speed=speed)


def run_one(spec, cond: Condition, track: str = "paper", laps: int = 1,
            latency_ms: float = config.PD_LATENCY_MS, actuation_ms: float = config.ACTUATION_MS,
            seed: int = 0, keep_frames: int = 0):
    """One closed-loop run of ``spec`` in ``cond``; returns the simulator's RunResult."""
    import torch

    torch.set_num_threads(1)
    from lib.sim.track import load_track
    from lib.sim.world import run_closed_loop

    trk = load_track(track)
    controller = build_controller(spec, trk, seed, cond.speed)
    return run_closed_loop(controller, track=trk, speed=cond.speed, laps=laps, start=cond.start,
                           direction=cond.direction, lighting=cond.lighting, seed=seed,
                           latency_ms=latency_ms, actuation_ms=actuation_ms,
                           keep_frames=keep_frames)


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


def camera_views(track: str = "paper", s_frac: float = 0.0, lighting: str = "constant",
                 seed: int = 0) -> dict:
    """The left and right ZED frames, (360, 640, 3) uint8, of a car sitting on the line at s_frac."""
    from lib.sim.camera import Lighting, StereoCamera
    from lib.sim.track import load_track

    trk = load_track(track)
    cam = StereoCamera(trk, seed=seed)
    x, y, yaw = trk.pose(s_frac * trk.length)
    light = Lighting.constant() if lighting == "constant" else Lighting.sample(
        config.make_rng(seed, "lighting"))
    return {lens: cam.render(x, y, yaw, lens=lens, lighting=light) for lens in ("left", "right")}


def _run_star(args):
    return run_condition(*args)


def _spec_key(spec) -> str:
    """A stable text for a controller spec; a model checkpoint adds its content hash."""
    if isinstance(spec, str) and spec.startswith("model:"):
        path = Path(spec[len("model:"):])
        digest = hashlib.sha1(path.read_bytes()).hexdigest()[:12] if path.exists() else "missing"
        return f"model:{path.name}:{digest}"
    return json.dumps(spec, sort_keys=True)


def delay_steps(latency_ms: float, actuation_ms: float) -> int:
    """Physics steps between a frame and its command reaching the servo: what a delay decides."""
    from lib.sim.car import PHYSICS_HZ

    return int(round((latency_ms + actuation_ms) / 1000.0 * PHYSICS_HZ))


def closed_loop_grid(spec, label: str, conds: list[Condition] | None = None,
                     profile: Profile | None = None, track: str = "paper",
                     laps: int | None = None, latency_ms: float = config.PD_LATENCY_MS,
                     actuation_ms: float = config.ACTUATION_MS, workers: int = 2,
                     cache: bool = True, progress: bool = True) -> list[dict]:
    """Run ``spec`` over a grid of conditions (default: the profile's), in parallel processes.

    Returns one row per condition (see :func:`run_condition`) with ``controller = label``.
    Each run is cached in ``runs/closed_loop/<label>-<profile>.json`` (label made file-safe)
    under a key of everything that decides it (spec and checkpoint hash, condition, track,
    laps, the delay in physics steps, seed, simulator/policy code), so a later call — another
    notebook, or a grid with more conditions — runs only what is missing. Workers are spawned
    processes: from a script, call this under ``if __name__ == "__main__":``.
    """
    from lib.progress import tqdm

    profile = profile or get_profile()
    conds = conds if conds is not None else conditions(profile)
    laps = profile.laps if laps is None else laps
    common = [_spec_key(spec), track, laps, delay_steps(latency_ms, actuation_ms), profile.seed,
              _code_version(CLOSED_LOOP_CODE)]
    keys = [hashlib.sha1(json.dumps([*common, asdict(c)], sort_keys=True).encode()).hexdigest()[:16]
            for c in conds]
    cache_path = _grid_path(label, profile)
    stored = {}
    if cache and cache_path.exists():
        try:
            stored = json.loads(cache_path.read_text()).get("runs", {})
        except (OSError, ValueError, AttributeError):  # a damaged cache is a miss
            stored = {}
    todo = [(k, c) for k, c in zip(keys, conds) if k not in stored]
    CACHE_STATS["runs_cached"] += len(conds) - len(todo)
    CACHE_STATS["runs_run"] += len(todo)
    jobs = [(spec, c, track, laps, latency_ms, actuation_ms, profile.seed) for _, c in todo]
    new: list[dict] = []
    bar = tqdm(total=len(jobs), desc=f"closed loop: {label}", disable=not progress or not jobs)
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            for row in pool.map(_run_star, jobs):
                new.append(row)
                bar.update()
    else:
        for job in jobs:
            new.append(_run_star(job))
            bar.update()
    bar.close()
    for (k, _), row in zip(todo, new):
        row["controller"] = label
        row["latency_ms"] = latency_ms
        stored[k] = row
    if cache and todo:
        atomic_write(cache_path, json.dumps({"runs": stored}, indent=1))
    return [dict(stored[k], controller=label) for k in keys]


def _grid_path(label: str, profile: Profile) -> Path:
    """runs/closed_loop/<label as a file name>-<profile>.json."""
    slug = re.sub(r"[^A-Za-z0-9._=-]+", "_", label).strip("_")
    return RUNS_DIR / "closed_loop" / f"{slug}-{profile.name}.json"


def load_grid(label: str, profile: Profile | None = None) -> list[dict] | None:
    """Every cached run of ``label`` (from any notebook), or None."""
    profile = profile or get_profile()
    path = _grid_path(label, profile)
    return list(json.loads(path.read_text())["runs"].values()) if path.exists() else None


def aggregate(rows: list[dict], by=("controller", "speed")) -> list[dict]:
    """Summarise grid rows per group: runs, full runs (all laps), laps, |CTE|, off-track, smoothness."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in by), []).append(row)
    out = []
    for key, rs in groups.items():
        laps = np.array([r["laps_completed"] for r in rs], float)
        asked = np.array([r["laps_asked"] for r in rs], float)
        out.append({**dict(zip(by, key)),
                    "runs": len(rs),
                    "full_runs": int(np.sum(laps >= asked)),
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


# --------------------------------------------------------------------------------------------
# Recorded data sets
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordSpec:
    """How one simulated data set is recorded."""

    name: str
    """Set name (folder under data/<profile>/)."""
    controller: str
    """Controller spec: "pd" (the authors' PD on the left lens) or "manual" (human-like)."""
    frames: int
    """Frames per camera to record (several runs if a run ends early)."""
    direction: str
    """"ccw" or "cw"."""
    start: float
    """Start of the first run, fraction of the arc length."""
    seed: int
    """Seed of the runs (each further run adds 1)."""


def data_version(profile: Profile | None = None, track: str = "paper") -> str:
    """A hash of what decides the recorded data sets (specs, track, simulator code)."""
    specs = [asdict(s) for s in record_specs(profile)]
    return hashlib.sha1(json.dumps([specs, track, _code_version()], sort_keys=True)
                        .encode()).hexdigest()[:10]


def record_specs(profile: Profile | None = None) -> list[RecordSpec]:
    """The data sets of notebook 01: PD train and test (separate runs), human laps both ways."""
    p = profile or get_profile()
    s = p.seed
    return [RecordSpec("pd_train", "pd", p.pd_train_frames, "ccw", 0.0, s + 100),
            RecordSpec("pd_test", "pd", p.pd_test_frames, "ccw", 0.5, s + 200),
            RecordSpec("human_ccw", "manual", p.human_frames, "ccw", 0.25, s + 300),
            RecordSpec("human_cw", "manual", p.human_frames, "cw", 0.75, s + 400)]


RECORDING_CODE = ("sim", "control", "config.py", "data/bags.py")
"""Parts of lib whose change makes recorded data stale."""
CLOSED_LOOP_CODE = RECORDING_CODE + ("models", "evaluate.py", "data/dataset.py")
"""Parts of lib whose change makes cached closed-loop runs stale (the policy path included)."""


def _code_version(parts=RECORDING_CODE) -> str:
    """A hash of the sources under ``lib/<part>`` (folders or files)."""
    h = hashlib.sha1()
    for part in parts:
        root = config.ROOT / "lib" / part
        for path in sorted(root.rglob("*")) if root.is_dir() else [root]:
            if path.suffix in (".py", ".json"):
                h.update(path.read_bytes())
    return h.hexdigest()[:12]


def record_set(spec: RecordSpec, folder: Path, track: str = "paper",
               speed: float = config.SPEED_LOW) -> list[Path]:
    """Record ``spec`` into ``folder`` as one bag per run until ``spec.frames`` are recorded."""
    from lib.sim.track import load_track
    from lib.sim.world import run_closed_loop

    trk = load_track(track)
    latency = config.PD_LATENCY_MS if spec.controller == "pd" else 0.0
    folder.mkdir(parents=True, exist_ok=True)
    bags, total, run = [], 0, 0
    while total < spec.frames:
        if run >= 20:
            raise RuntimeError(f"{spec.name}: only {total} of {spec.frames} frames after 20 runs")
        seed = spec.seed + run
        controller = build_controller(spec.controller, trk, seed, speed)
        path = folder / f"{spec.name}_{run:02d}"
        remaining = spec.frames - total
        # the recorder pairs each image with the latest command stamped at or before it: with a
        # latency the first image of a run has none, so ask for one step more
        unpaired = 1 if latency > 0 else 0
        result = run_closed_loop(controller, track=trk, speed=speed, laps=10_000,
                                 start=(spec.start + 0.37 * run) % 1.0, direction=spec.direction,
                                 lighting="constant", seed=seed, latency_ms=latency,
                                 actuation_ms=config.ACTUATION_MS, record=path,
                                 max_time_s=(remaining - 1 + unpaired) * config.DT,
                                 record_compressed=True)
        total += int(result.summary["frames"]) - unpaired
        bags.append(path)
        run += 1
    return bags


def ensure_datasets(profile: Profile | None = None, track: str = "paper",
                    force: bool = False) -> dict[str, list[Path]]:
    """The simulated data sets of the profile: {set name: [bag paths]}, recorded if missing or stale.

    A manifest ``data/<profile>/manifest.json`` holds the specs and a hash of the simulator and
    controller code; when either changes, the sets are recorded again.
    """
    profile = profile or get_profile()
    return _ensure_sets(DATA_DIR / profile.name, record_specs(profile), track,
                        config.SPEED_LOW, force)


FAST_SETS = ("human_ccw_fast", "human_cw_fast")
"""Names of the extra human sets driven at 1.2 m/s (notebook 04's last section)."""


def fast_specs(profile: Profile | None = None) -> list[RecordSpec]:
    """Human-like laps at 1.2 m/s, both directions: human_frames / 2 frames each, the same
    distance as the 0.6 m/s human sets (one 21.3 m lap at 1.2 m/s is 444 frames)."""
    p = profile or get_profile()
    n = max(1, int(round(p.human_frames / 2)))
    return [RecordSpec("human_ccw_fast", "manual", n, "ccw", 0.25, p.seed + 500),
            RecordSpec("human_cw_fast", "manual", n, "cw", 0.75, p.seed + 600)]


def ensure_fast_sets(profile: Profile | None = None, track: str = "paper",
                     force: bool = False) -> dict[str, list[Path]]:
    """The human sets at 1.2 m/s under ``data/<profile>/fast/`` (own manifest; recorded if
    missing or stale). They are not part of :func:`record_specs`, so adding them leaves the
    data version, and every model trained without them, unchanged."""
    profile = profile or get_profile()
    return _ensure_sets(DATA_DIR / profile.name / "fast", fast_specs(profile), track,
                        config.SPEED_HIGH, force)


def _ensure_sets(root: Path, specs: list[RecordSpec], track: str, speed: float,
                 force: bool) -> dict[str, list[Path]]:
    """Record ``specs`` at ``speed`` under ``root`` unless its manifest says they are current."""
    from lib.progress import tqdm

    want = {"track": track, "code": _code_version(), "specs": [asdict(s) for s in specs]}
    if speed != config.SPEED_LOW:
        want["speed"] = speed
    manifest = root / "manifest.json"
    try:
        have = json.loads(manifest.read_text()) if not force and manifest.exists() else None
    except (OSError, ValueError):  # a damaged manifest: record again
        have = None
    if have:
        if have.get("spec") == want and all((root / p).exists() for ps in have["sets"].values()
                                            for p in ps):
            return {k: [root / p for p in v] for k, v in have["sets"].items()}
    if root.exists():
        shutil.rmtree(root)
    sets = {}
    for spec in tqdm(specs, desc="recording data sets"):
        sets[spec.name] = record_set(spec, root / spec.name, track, speed)
    atomic_write(manifest, json.dumps({"spec": want, "sets": {
        k: [str(p.relative_to(root)) for p in v] for k, v in sets.items()}}, indent=1))
    return sets


def dataset_table(sets: dict[str, list]) -> list[dict]:
    """One row per set of DriveLogs: runs, frames per camera, duration, label statistics."""
    rows = []
    for name, logs in sets.items():
        steer = np.concatenate([lg.steering for lg in logs])
        cams = np.concatenate([lg.camera for lg in logs])
        n_left = int(np.sum(cams == "left"))
        dur = sum((lg.stamps_ns.max() - lg.stamps_ns.min()) / 1e9 for lg in logs
                  if len(lg.stamps_ns))
        rows.append({"set": name, "runs": len(logs), "frames_left": n_left,
                     "frames_right": int(np.sum(cams == "right")), "duration_s": round(dur, 1),
                     "label_mean_rad": float(steer.mean()), "label_std_rad": float(steer.std()),
                     "label_min_rad": float(steer.min()), "label_max_rad": float(steer.max())})
    return rows


def policy_latency_ms(checkpoint, n: int = 60, track: str = "paper", threads: int = 1,
                      cache: bool = True) -> dict:
    """Inference time per frame of a checkpoint's policy on rendered frames, 1 torch thread.

    Returns mean, median and p95 in ms over ``n`` calls (after 5 warm-up calls), buffering and
    preprocessing included: what the controller costs inside the 40 ms frame period. The first
    measurement of a checkpoint is kept in ``<checkpoint>.latency.json`` under its content hash
    and read back afterwards, so every notebook drives a model with the same delay (and finds
    its cached closed-loop runs); a retrained checkpoint is measured again.
    """
    import torch

    from lib.evaluate import ModelPolicy
    from lib.sim.world import CarState, Observation

    path = Path(checkpoint)
    store = path.with_name(path.name + ".latency.json")
    key = f"n={n}|track={track}|threads={threads}"
    from lib.protocol import _sha

    digest = _sha(path) if cache else ""
    stored = {}
    if cache and store.exists():
        try:
            stored = json.loads(store.read_text())
        except (OSError, ValueError):  # a damaged file is a miss
            stored = {}
        if stored.get("sha") != digest:
            stored = {}
        if key in stored.get("results", {}):
            return stored["results"][key]
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        policy = ModelPolicy.from_checkpoint(checkpoint)
        views = [camera_views(track, s_frac=f) for f in np.linspace(0, 1, 8, endpoint=False)]
        state = CarState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1)
        for i in range(n + 5):
            v = views[i % len(views)]
            policy(Observation(i * config.DT, v["left"], v["right"], state))
        ms = np.asarray(policy.timings_ms[5:])
    finally:
        torch.set_num_threads(before)
    result = {"mean_ms": float(ms.mean()), "median_ms": float(np.median(ms)),
              "p95_ms": float(np.percentile(ms, 95)), "budget_ms": 1000 * config.DT,
              "threads": threads}
    if cache:
        results = {**stored.get("results", {}), key: result}
        atomic_write(store, json.dumps({"sha": digest, "results": results}, indent=1))
    return result


def first_failure(rows: list[dict]) -> Condition | None:
    """The condition of the first grid row that did not complete its laps, or None."""
    for r in rows:
        if r["laps_completed"] < r["laps_asked"]:
            return Condition(r["speed"], r["direction"], r["start"], r["lighting"])
    return None


def run_time_note(t0: float, profile: Profile) -> str:
    """One line for the end of a notebook: its run time, and how much came from caches."""
    import time

    from lib.zoo import STATS

    minutes = (time.perf_counter() - t0) / 60
    return (f"notebook run time: {minutes:.1f} min (profile {profile.name}); closed-loop runs: "
            f"{CACHE_STATS['runs_run']} run now, {CACHE_STATS['runs_cached']} read from cache; "
            f"models: {STATS['trained']} trained now, {STATS['loaded']} loaded from runs/ "
            "(a fresh clone computes everything)")


def _median_ms(fn, n: int, warmup: int = 5) -> float:
    """Median wall time of ``fn()`` over ``n`` calls after ``warmup`` calls, ms."""
    import time

    for _ in range(warmup):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def export_timings(checkpoint, folder: Path, n: int = 50, threads: int = 1,
                   atol: float = 1e-5) -> dict:
    """Export a checkpoint to TorchScript and ONNX in ``folder``, check both against eager mode
    (max |difference| <= ``atol`` on 4 random inputs, else CheckpointError), and time one
    forward pass on (1, T, 3, H, W) of each — eager, TorchScript, onnxruntime — in ms on
    ``threads`` thread(s): the full input, every frame through the trunk (the policy's feature
    cache is timed by :func:`policy_latency_ms`)."""
    import torch

    from lib.checkpoint import load_checkpoint
    from lib.models.export import (check_export, check_onnx, export_onnx, export_torchscript,
                                   load_torchscript, onnx_session)

    folder = Path(folder)
    model, ckpt = load_checkpoint(checkpoint)
    model.eval()
    pre = ckpt["preprocess"]
    x = torch.randn(4, int(pre["seq_len"]), 3, *pre["input_hw"],
                    generator=config.torch_generator(0, "export-check"))
    one = x[:1]
    stem = Path(checkpoint).stem
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        ts_path = export_torchscript(model, one, folder / f"{stem}.torchscript.pt")
        ts_diff = check_export(model, ts_path, x, atol)
        onnx_path = export_onnx(model, one, folder / f"{stem}.onnx")
        onnx_diff = check_onnx(model, onnx_path, x, atol)
        ts, _ = load_torchscript(ts_path)
        session = onnx_session(onnx_path)
        feed = {"x": one.numpy()}
        with torch.inference_mode():
            eager_ms = _median_ms(lambda: model(one), n)
            ts_ms = _median_ms(lambda: ts(one), n)
        onnx_ms = _median_ms(lambda: session.run(None, feed), n)
    finally:
        torch.set_num_threads(before)
    return {"checkpoint": Path(checkpoint).name, "eager_ms": eager_ms, "torchscript_ms": ts_ms,
            "onnx_ms": onnx_ms, "torchscript_max_diff": ts_diff, "onnx_max_diff": onnx_diff,
            "budget_ms": 1000 * config.DT, "threads": threads}


def compare_controllers(specs: dict, conds: list[Condition], profile: Profile | None = None,
                        **grid_kw) -> list[dict]:
    """Closed-loop grid rows of several controllers: {label: "pd" | checkpoint path}.

    Checkpoints drive as ``model:<path>`` with their measured 1-thread policy latency; the PD
    with config.PD_LATENCY_MS. Runs cached by earlier notebooks under the same label are reused.
    """
    rows = []
    for label, spec in specs.items():
        if isinstance(spec, (str, Path)) and str(spec).endswith(".pt"):
            lat = round(policy_latency_ms(spec)["mean_ms"], 1)
            spec = f"model:{spec}"
        else:
            lat = config.PD_LATENCY_MS
        rows += closed_loop_grid(spec, label, conds, profile, latency_ms=lat, **grid_kw)
    return rows


def shadow_expert(spec, cond: Condition, expert="pd", track: str = "paper", laps: int = 1,
                  latency_ms: float = config.PD_LATENCY_MS, seed: int = 0) -> dict:
    """Drive ``spec`` in ``cond`` while the expert rides along on the same frames without acting.

    Returns arrays over the run's steps: ``t`` (s), ``learner`` and ``expert`` steering (rad),
    ``cte`` (m), plus ``ended`` — what the expert would have commanded on the states the learner
    itself visits (the covariate shift of behaviour cloning; the data DAgger would collect).
    """
    import torch

    torch.set_num_threads(1)
    from lib.sim.track import load_track
    from lib.sim.world import run_closed_loop

    trk = load_track(track)
    learner = build_controller(spec, trk, seed, cond.speed)
    teacher = build_controller(expert, trk, seed, cond.speed)
    rows = []

    def both(obs):
        u = float(learner(obs))
        rows.append((obs.t, u, float(teacher(obs)), obs.state.cte))
        return u

    both.cameras = tuple(sorted(set(getattr(learner, "cameras", ("left",)))
                                | set(getattr(teacher, "cameras", ("left",)))))
    for c in (learner, teacher):
        if callable(getattr(c, "reset", None)):
            c.reset()
    res = run_closed_loop(both, track=trk, speed=cond.speed, laps=laps, start=cond.start,
                          direction=cond.direction, lighting=cond.lighting, seed=seed,
                          latency_ms=latency_ms, actuation_ms=config.ACTUATION_MS)
    a = np.asarray(rows, np.float64).reshape(-1, 4)
    return {"t": a[:, 0], "learner": a[:, 1], "expert": a[:, 2], "cte": a[:, 3], "ended": res.ended,
            "laps": res.summary["laps_completed"]}
