"""The simulated data sets: how each is recorded, and recording them when missing or stale.

:func:`ensure_datasets` returns the profile's sets as bags under ``data/<profile>/``; a manifest
(:class:`lib.cache.JsonCache`) holds the specs and a hash of the simulator and controller code,
and when either changes the sets are recorded again.
"""
from __future__ import annotations

import bisect
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lib import cache, config
from lib.config import Profile, get_profile
from lib.progress import tqdm
from lib.control.drivers import HumanDriver
from lib.sim.calib import CameraGeometry, without_sheen
from lib.sim.camera import CALIBRATION, StereoCamera
from lib.sim.spec import MAX_RUN_S, RunSpec
from lib.sim.track import load_track
from lib.sim.world import World
from lib.study.experts import expert_spec
from lib.study.grids import build_controller
from lib.study.recorder import BagRecorder


@dataclass(frozen=True)
class Undo:
    """Calibration steps to undo while recording (all False / None: the calibrated sets)."""

    geometry: CameraGeometry | None = None
    """A camera geometry in place of the calibrated one (None: the calibration's)."""
    timing: bool = False
    """Exact 40 ms frames and the fixed modelled PD latency, instead of the real runs' frame
    intervals and the real PD's latency distribution."""
    raw_frames: bool = False
    """Store raw images instead of the recorder's JPEG."""
    person: dict = field(default_factory=dict)
    """Keyword arguments of the person-like driver in place of its fitted values."""
    sheen: bool = False
    """The tape without its sheen, painted in the real tape's mean colour as seen
    (lib.sim.calib.without_sheen)."""
    tape_width_m: float | None = None
    """The red tape drawn this wide instead of the track's (calibrated) width, m."""

    def tag(self) -> dict:
        """A JSON-able description (a manifest's key)."""
        return {k: (asdict(v) if isinstance(v, CameraGeometry) else v)
                for k, v in asdict(self).items() if v not in (None, False, {})}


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
    return cache.content_key(specs, track, cache.code_version(RECORDING_CODE), length=10)


def record_specs(profile: Profile | None = None) -> list[RecordSpec]:
    """The data sets of notebook 01: PD train and test (separate runs), human laps both ways."""
    p = profile or get_profile()
    s = p.seed
    return [RecordSpec("pd_train", "pd", p.pd_train_frames, "ccw", 0.0, s + 100),
            RecordSpec("pd_test", "pd", p.pd_test_frames, "ccw", 0.5, s + 200),
            RecordSpec("human_ccw", "manual", p.human_frames, "ccw", 0.25, s + 300),
            RecordSpec("human_cw", "manual", p.human_frames, "cw", 0.75, s + 400)]


RECORDING_CODE = ("sim", "control", "config.py", "data", "study/recorder.py", "study/recording.py",
                  "study/experts.py")
"""Parts of lib whose change makes recorded data stale."""


SKEW_NS = 100_000_000
"""The readers' default pairing skew (lib.data.sources.load_logs max_skew_s = 0.1 s), ns."""


def record_set(spec: RecordSpec, folder: Path, track: str = "paper",
               speed: float = config.SPEED_LOW, undo: Undo | None = None) -> list[Path]:
    """Record ``spec`` into ``folder`` as one bag per run until ``spec.frames`` are recorded.

    The runs have the real car's timing (:func:`lib.study.experts.expert_spec`): the PD sets the
    real PD run's frame intervals and the PD's latency distribution, the human sets the real
    person run's intervals. A run stops once ``frames`` of its images will be paired by the
    reader (the latest command published at or before the image, within SKEW_NS): the first
    image of a PD run has no command yet, nor has an image after a gap longer than the skew.
    ``undo`` (:class:`Undo`) records with calibration steps undone (the calibration ablation,
    :mod:`lib.study.calibration_ablation`); None records the calibrated sets."""
    trk = load_track(track)
    undo = undo or Undo()
    if undo.tape_width_m is not None:
        trk = trk.with_line_width(undo.tape_width_m)
    timing = expert_spec("pd" if spec.controller == "pd" else "person")
    if undo.timing:
        timing.update(frame_timing="uniform", latency_dist="fixed")
    camera = None
    if undo.geometry is not None or undo.sheen or undo.tape_width_m is not None:
        camera = StereoCamera(trk, geometry=undo.geometry,
                              calibration=without_sheen(CALIBRATION) if undo.sheen else None)
    folder.mkdir(parents=True, exist_ok=True)
    bags, total, run = [], 0, 0
    while total < spec.frames:
        if run >= 20:
            raise RuntimeError(f"{spec.name}: only {total} of {spec.frames} frames after 20 runs")
        seed = spec.seed + run
        controller = (HumanDriver(trk, seed=seed, speed=speed, **undo.person)
                      if undo.person and spec.controller == "manual"
                      else build_controller(spec.controller, trk, seed, speed))
        path = folder / f"{spec.name}_{run:02d}"
        rs = RunSpec(trk, speed=speed, laps=10_000, start=(spec.start + 0.37 * run) % 1.0,
                     direction=spec.direction, lighting="constant", seed=seed,
                     max_time_s=min(MAX_RUN_S, (spec.frames - total + 2) * 0.2 + 5.0), **timing)
        total += _record_run(controller, rs, path, spec.frames - total, camera, not undo.raw_frames)
        bags.append(path)
        run += 1
    return bags


def _record_run(controller, spec: RunSpec, path: Path, frames: int, camera=None,
                compressed: bool = True) -> int:
    """One recorded run until ``frames`` paired images (or its end): the number paired.
    ``camera``: the World's camera (None: the calibrated one); ``compressed``: JPEG images."""
    zero_latency = spec.latency_dist == "fixed" and spec.latency_ms == 0
    cams = tuple(getattr(controller, "cameras", ("left", "right")))
    pubs, paired = [], 0
    if callable(getattr(controller, "reset", None)):
        controller.reset()
    with World(spec, cams, [BagRecorder(path, compressed=compressed)], camera=camera) as world:
        obs = world.reset()
        while not world.done:
            stamp = world.stamp_ns
            j = bisect.bisect_right(pubs, stamp) - 1
            paired += zero_latency or (j >= 0 and stamp - pubs[j] <= SKEW_NS)
            if paired >= frames:
                world.stop()
            obs = world.step(controller(obs))
            pubs.append(stamp + int(round(world.trace.rows[-1].latency_s * 1e9)))
    return paired


def ensure_datasets(profile: Profile | None = None, track: str = "paper",
                    force: bool = False, root: Path | None = None,
                    undo: Undo | None = None) -> dict[str, list[Path]]:
    """The simulated data sets of the profile: {set name: [bag paths]}, recorded if missing or stale.

    The bags (both lenses, steering, odometry) go under ``root`` (default
    ``<work dir>/data/<profile>``); a manifest ``manifest.json`` there holds the specs and a hash
    of the simulator and controller code; when either changes, the sets are recorded again.
    ``undo`` records them with calibration steps undone (:class:`Undo`; give another ``root``).
    """
    profile = profile or get_profile()
    root = Path(root) if root is not None else config.data_dir() / profile.name
    return _ensure_sets(root, record_specs(profile), track, config.SPEED_LOW, force, undo)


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
    return _ensure_sets(config.data_dir() / profile.name / "fast", fast_specs(profile), track,
                        config.SPEED_HIGH, force)


def _ensure_sets(root: Path, specs: list[RecordSpec], track: str, speed: float,
                 force: bool, undo: Undo | None = None) -> dict[str, list[Path]]:
    """Record ``specs`` at ``speed`` under ``root`` unless its manifest says they are current."""
    want = {"track": track, "code": cache.code_version(RECORDING_CODE),
            "specs": [asdict(s) for s in specs]}
    if speed != config.SPEED_LOW:
        want["speed"] = speed
    if undo is not None and undo.tag():
        want["undo"] = undo.tag()
    manifest = cache.JsonCache(root / "manifest.json", tag=want)
    have = {} if force else manifest.entries()
    if have and all((root / p).exists() for ps in have.values() for p in ps):
        cache.count("datasets", hit=True)
        return {k: [root / p for p in v] for k, v in have.items()}
    cache.count("datasets", hit=False)
    if root.exists():
        shutil.rmtree(root)
    sets = {}
    for spec in tqdm(specs, desc="recording data sets"):
        sets[spec.name] = record_set(spec, root / spec.name, track, speed, undo)
    manifest.replace({k: [str(p.relative_to(root)) for p in v] for k, v in sets.items()})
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


