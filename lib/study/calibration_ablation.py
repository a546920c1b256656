"""What each calibration step buys: sim-to-real with one step undone at a time (issue 12).

For every step of :data:`STEPS` the profile's enriched training sets (``pd_train``,
``human_ccw``, ``human_cw``, both lenses) are recorded again with that step undone
(:class:`lib.study.recording.Undo`), a CNN-LSTM is trained on them with the recipe of
``cnn_lstm_sim`` (notebook 03's enriched model), and it is scored on the authors' real test folder
(both lenses) and the October folder (left lens). The row "calibrated" is ``cnn_lstm_sim``
itself. What a step buys is the row's MSE against the calibrated row's; the label statistics of
the recorded PD and person-like sets (mean abs steering rate, autocorrelation at 0.2 s) show what
the step does to the experts.

Each step costs about 10 CPU minutes in the default profile (recording 6000 stereo frames and
7 epochs of training), more than notebook 03's budget: ``python -m lib calibration-ablation``
runs it and ``--export`` writes the rows to ``docs/studies/calibration_ablation.json``, which
notebook 03 shows (:func:`recorded_rows`) with the command and profile that produced it.

The tape's sheen and its width are undone through the renderer's own options (a calibration
without the sheen, a track with the former width). Steps that cannot be undone without a second
renderer are not in the table: the floor's appearance (colours, glare, reflections) and the
motion blur and sensor noise are part of lib.sim.camera's one rendering path.
"""
from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lib import config
from lib.config import Profile, get_profile
from lib.data.sources import load_logs
from lib.errors import ConfigError, DataError
from lib.io import atomic_write
from lib.learning.train import fit
from lib.progress import tqdm
from lib.sim.calib import LEVEL_ROW, CameraGeometry
from lib.study import zoo
from lib.study.experts import left_labels, pool_stats
from lib.study.protocol import real_results
from lib.study.realstats import label_stats
from lib.study.recording import Undo, data_version, ensure_datasets

BASE_RECIPE = "cnn_lstm_sim"
"""The model of every row: notebook 03's enriched CNN-LSTM (both lenses, PD + person both ways)."""
UNCALIBRATED_GEOMETRY = CameraGeometry(height=0.22, cy_left=LEVEL_ROW, cy_right=LEVEL_ROW)
"""The camera before the fit: 0.22 m high, both lenses level (docs/DECISIONS.md, calibration)."""
UNFITTED_TAPE_WIDTH_M = 0.048
"""The paper track's tape width before it was refitted in the renderer's geometry, m."""
CONTINUOUS_PERSON = {"reaction_time": 0.0, "min_hold": 0.0, "deadband": 0.0, "rate_limit": 10.0,
                     "gain": 1.0}
"""The person-like driver without its fitted reaction time, hold, dead-band and rate limit:
continuous pure pursuit (steering rate limit 10 rad/s, far above any label's)."""


@dataclass(frozen=True)
class Step:
    """One row of the ablation."""

    description: str
    """What is undone, for the table."""
    undo: Undo
    """How the sets are recorded (an empty Undo: the calibrated sets)."""


STEPS = {
    "calibrated": Step("every step calibrated (notebook 03's enriched model)", Undo()),
    "geometry": Step("camera geometry undone: 0.22 m high, both lenses level",
                     Undo(geometry=UNCALIBRATED_GEOMETRY)),
    "timing": Step("timing undone: exact 40 ms frames, the fixed 30 ms PD latency",
                   Undo(timing=True)),
    "jpeg": Step("recorder's JPEG undone: raw frames in the training bags", Undo(raw_frames=True)),
    "person": Step("person driver's fit undone: continuous steering, no reaction time",
                   Undo(person=dict(CONTINUOUS_PERSON))),
    "sheen": Step("tape sheen undone: one tape colour at every distance (the real mean as seen)",
                  Undo(sheen=True)),
    "width": Step(f"tape width undone: drawn {UNFITTED_TAPE_WIDTH_M:g} m wide (the track file's value before "
                  "the width was fitted)", Undo(tape_width_m=UNFITTED_TAPE_WIDTH_M)),
}
"""The ablation's rows, by name."""
TRAIN_SETS = zoo.recipe(BASE_RECIPE).sets
EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "calibration_ablation.json"
"""Where ``--export`` writes the rows (the file notebook 03 reads)."""


def check_steps(names) -> list[str]:
    """``names`` if every one is a step (ConfigError naming the first unknown one)."""
    names = list(names)
    for n in names:
        if n not in STEPS:
            raise ConfigError(f"unknown calibration step {n!r}; choose from {', '.join(STEPS)}")
    if not names:
        raise ConfigError("no calibration step given")
    return names


def step_sets(name: str, profile: Profile | None = None) -> dict[str, list[Path]]:
    """The profile's sets recorded with step ``name`` undone (the calibrated sets for
    "calibrated"), under ``data/<profile>/ablation/<name>/`` (own manifest)."""
    profile = profile or get_profile()
    if name == "calibrated":
        return ensure_datasets(profile)
    root = config.data_dir() / profile.name / "ablation" / name
    return ensure_datasets(profile, root=root, undo=STEPS[name].undo)


def step_checkpoint(name: str, profile: Profile | None = None) -> Path:
    """Where the step's CNN-LSTM is kept (the calibrated row: ``cnn_lstm_sim``'s checkpoint)."""
    profile = profile or get_profile()
    if name == "calibrated":
        return zoo.checkpoint_path(BASE_RECIPE, profile)
    return (config.runs_dir() / profile.name / f"sim-{data_version(profile)}" / "ablation"
            / f"{BASE_RECIPE}-{name}.pt")


def _label_row(sets: dict) -> dict:
    """Mean abs steering rate and autocorrelation at 0.2 s of the recorded labels (left lens,
    runs pooled frame-weighted, :func:`lib.study.experts.pool_stats`), per expert."""
    out = {}
    for kind, names in (("pd", ("pd_train",)), ("person", ("human_ccw", "human_cw"))):
        logs = load_logs([p for n in names for p in sets[n]], "left")
        s = pool_stats([label_stats(t, u) for t, u in left_labels(logs) if len(t) > 5])
        out[f"{kind}_rate_rad_s"], out[f"{kind}_ac_0.2s"] = s["mean_abs_rate"], s["ac_0.2s"]
    return out


def run_step(name: str, profile: Profile | None = None, real_root: Path | None = None,
             progress: bool = True) -> dict:
    """Record, train (or load) and score one step; its table row."""
    profile = profile or get_profile()
    root = real_root or config.real_data_root()
    if root is None:
        raise ConfigError("the calibration ablation scores on the real data: set RACECAR_REAL_DATA")
    t0, c0 = time.perf_counter(), time.process_time()
    sets = step_sets(name, profile)
    row = train_and_score(sets, step_checkpoint(name, profile), Path(root), profile, progress)
    return {"step": name, "undone": STEPS[name].description, **row,
            "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}


def train_recipe(sets: dict[str, list[Path]], ckpt: Path, profile: Profile, progress: bool = True,
                 seed: int | None = None, transform=None):
    """Train (or read back) the CNN-LSTM of :data:`BASE_RECIPE` on ``sets``' :data:`TRAIN_SETS`
    at ``ckpt`` -> the fit's result. ``seed``: the training's seed (None: the profile's).
    ``transform``: a function of the loaded training logs (list of DriveLog) returning the logs
    to train on (None: as loaded)."""
    r = zoo.recipe(BASE_RECIPE)
    data = load_logs([p for n in TRAIN_SETS for p in sets[n]], r.camera)
    if transform is not None:
        data = transform(data)
    return fit(r.model, dict(r.cfg), data, profile, ckpt, camera=r.camera, progress=progress,
               seed=seed)


def train_and_score(sets: dict[str, list[Path]], ckpt: Path, real_root: Path,
                    profile: Profile, progress: bool = True, seed: int | None = None,
                    transform=None) -> dict:
    """Train (or load) the CNN-LSTM of :data:`BASE_RECIPE` on ``sets``' :data:`TRAIN_SETS` at
    ``ckpt`` and score it on the real test folder (both lenses) and the October folder (left
    lens); with the label statistics of the PD and person-like sets (the ablation's columns).
    ``seed``: the training's seed (None: the profile's). ``transform``: a function of the loaded
    training logs (list of DriveLog) returning the logs to train on (None: as loaded)."""
    res = train_recipe(sets, ckpt, profile, progress, seed, transform)
    real = real_results(ckpt, Path(real_root), profile)
    test, oct_ = real["test, both lenses"], real["cross-day (left)"]
    return {"test_mse_rad2": test["mse"], "test_within_5deg_%": test["within_5deg"],
            "october_mse_rad2": oct_["mse"], "october_within_5deg_%": oct_["within_5deg"],
            "val_mse_rad2 (sim)": res.best_val_loss, **_label_row(sets)}


def run_ablation(steps=tuple(STEPS), profile: Profile | None = None,
                 real_root: Path | None = None, progress: bool = True) -> list[dict]:
    """:func:`run_step` for each of ``steps``; the rows, with each step's change against
    the calibrated row (``test_vs_calibrated``, ``october_vs_calibrated``: MSE ratios, > 1 =
    the step undone makes sim-to-real worse, i.e. the step buys that much)."""
    steps = check_steps(steps)
    rows = [run_step(n, profile, real_root, progress) for n in tqdm(steps, desc="ablation steps")]
    return with_ratios(rows)


def with_ratios(rows: list[dict]) -> list[dict]:
    """``rows`` with the MSE ratios to the calibrated row (when it is among them)."""
    ref = next((r for r in rows if r["step"] == "calibrated"), None)
    for r in rows:
        if ref is not None:
            r["test_vs_calibrated"] = r["test_mse_rad2"] / ref["test_mse_rad2"]
            r["october_vs_calibrated"] = r["october_mse_rad2"] / ref["october_mse_rad2"]
    return rows


def export(rows: list[dict], profile: Profile, path: Path = EXPORT_PATH) -> Path:
    """Write ``rows`` with how they were made (profile, command, code version) to ``path``."""
    from lib import cache
    doc = {"study": "calibration ablation (lib.study.calibration_ablation)",
           "command": "python -m lib calibration-ablation --export", "profile": profile.name,
           "data_version": data_version(profile),
           "code_version": cache.code_version(("sim", "study/recording.py",
                                               "study/calibration_ablation.py")),
           "python": platform.python_version(), "rows": rows}
    atomic_write(Path(path), json.dumps(doc, indent=1) + "\n")
    return Path(path)


def study_command(prog: str, argv=None, previous: str = "") -> str:
    """The command line of this run (``prog`` and ``argv``, default ``sys.argv[1:]``, quoted as a
    shell would need), after the ``"; "``-joined commands of ``previous`` that differ from it: a
    study file names every command its rows came from, and a re-run replaces its own."""
    import shlex
    import sys
    cmd = f"{prog} {shlex.join(sys.argv[1:] if argv is None else list(argv))}".strip()
    return "; ".join([c for c in previous.split("; ") if c and c != cmd] + [cmd])


def write_study(doc: dict, path: Path) -> Path:
    """Write a study document as indented JSON to ``path`` atomically -> ``path``."""
    atomic_write(path, (json.dumps(doc, indent=1) + "\n").encode())
    return Path(path)


def recorded_rows(path: Path = EXPORT_PATH,
                  command: str = "python -m lib calibration-ablation --export",
                  keys: tuple[str, ...] = ("step", "test_mse_rad2")) -> dict:
    """The exported study ({"profile", "command", "rows", ...}) at ``path``, written by
    ``command`` (this ablation's, or another study's: the timing and format studies share the
    row format, the detector view has its own ``keys``), each row holding ``keys``; DataError
    naming the file when it is missing or malformed."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        rows = doc["rows"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: no study rows ({exc}); run {command}") from None
    if not rows or any(k not in r for r in rows for k in keys):
        raise DataError(f"{path}: malformed study rows")
    return doc


def agreement(study: dict, s2r: dict, profile: Profile, ref: dict | None = None) -> str:
    """One line: does this run's calibrated model (``s2r``: :func:`lib.study.protocol.real_results`
    of ``cnn_lstm_sim``) reproduce the study's "calibrated" row (or ``ref``, another study's row of
    that model)? (Only in the study's profile.)
    Equal to 6 digits: it does; recorded on other simulated sets (another data version): it
    cannot; within :data:`MACHINE_TOLERANCE` on the same sets: the same simulator and recipe on
    another machine (float rounding in the training moves the last digits); else it does not."""
    ref = ref or next((r for r in study["rows"] if r.get("step") == "calibrated"), None)
    if ref is None:
        return "the recorded study has no calibrated row to compare with"
    if study.get("profile") != profile.name:
        return (f"the study was recorded in the {study.get('profile')!r} profile and this run is "
                f"{profile.name!r}: its calibrated row is not this run's model")
    mine = (s2r["test, both lenses"]["mse"], s2r["cross-day (left)"]["mse"])
    theirs = (ref["test_mse_rad2"], ref["october_mse_rad2"])
    if all(abs(a - b) <= 1e-9 + 1e-6 * abs(b) for a, b in zip(mine, theirs)):
        return "this run's enriched model reproduces the study's calibrated row (test and October MSE equal to 6 digits)"
    both = f"test {mine[0]:.4g} vs {theirs[0]:.4g}, October {mine[1]:.4g} vs {theirs[1]:.4g} rad²"
    ours = data_version(profile)
    if study.get("data_version") not in (None, ours):
        return (f"this run's enriched model does NOT reproduce the study's calibrated row ({both}): the "
                f"study was recorded on the simulated sets of data version {study['data_version']}, this run's are {ours}")
    rel = max(abs(a - b) / max(abs(b), 1e-12) for a, b in zip(mine, theirs))
    if rel <= MACHINE_TOLERANCE:
        return (f"this run's enriched model agrees with the study's calibrated row within {100 * rel:.2g} % "
                f"({both}): the same sets and recipe, trained on another machine (float rounding in the "
                "training moves the last digits; docs/DECISIONS.md, \"Determinism across processes\")")
    return (f"this run's enriched model does NOT reproduce the study's calibrated row ({both}): the "
            "recipe changed since the study: run it again")


MACHINE_TOLERANCE = 0.01
"""Largest relative difference of :func:`agreement`'s MSEs read as another machine's rounding
(measured: 0.07 % on the October folder between two 2-core machines)."""


def ablation_figure(rows: list[dict], constant_mse: float | None = None):
    """Bars of each row's real test-folder and October MSE (rad²), the constant predictor's
    test MSE as a line; returns the figure."""
    import matplotlib.pyplot as plt
    names = [r["step"] for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.bar(x - 0.2, [r["test_mse_rad2"] for r in rows], 0.4, label="real test folder (both lenses)")
    ax.bar(x + 0.2, [r["october_mse_rad2"] for r in rows], 0.4, label="October folder (left lens)")
    if constant_mse is not None:
        ax.axhline(constant_mse, color="k", ls="--", lw=1, label="constant predictor, test folder")
    ax.set_xticks(x, [n if n == "calibrated" else f"{n}\nundone" for n in names])
    ax.set_ylabel("MSE on real frames, rad²")
    ax.set_title("Sim-trained CNN-LSTM on real frames, one calibration step undone at a time")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


__all__ = ["STEPS", "Step", "ablation_figure", "agreement", "check_steps", "export", "recorded_rows",
           "run_ablation", "run_step", "step_checkpoint", "step_sets", "train_and_score",
           "with_ratios"]
