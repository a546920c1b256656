"""Notebook 05's comparisons: DAgger against behaviour cloning, enrichment and DART on one budget
of expert labels, and every model on tracks it never trained on.

Each row comes from a checkpoint evaluated here (:func:`lib.study.dagger.evaluate_iteration`:
offline MSE on the PD test set, closed-loop success at 0.6 and 1.2 m/s with 95 % Wilson
intervals), so the tables of the notebook are measured, never typed.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from lib import cache, config
from lib.config import Profile, get_profile
from lib.io import atomic_write
from lib.learning.train import fit
from lib.study import dagger_rollout as ro
from lib.study.dagger import evaluate_iteration, iteration_checkpoint, run_dir_for
from lib.study.grids import aggregate, closed_loop_grid, conditions
from lib.study.recording import ensure_datasets
from lib.study.timing import drive_latency_ms
from lib.study.zoo import ensure, recipe

ENRICHED = {"cnn_lstm": "cnn_lstm_sim", "cnn": None, "cnn_node": "cnn_node_rk4_sim"}
"""The zoo recipe of each model trained on the paper's enriched set (None: the model has none)."""
UNSEEN_TRACKS = ("oval", "kidney")
"""Built-in tracks no training set or rollout of the notebooks drives on."""


def _ci_text(agg: dict) -> str:
    """The 95 % Wilson interval of an :func:`aggregate` row as ``"lo-hi"`` in percent."""
    return f"{100 * agg['full_ci95_lo']:.0f}-{100 * agg['full_ci95_hi']:.0f}"


def _success(row: dict) -> dict:
    """The success columns of an :func:`evaluate_iteration` row."""
    out = {}
    for v in config.SPEEDS:
        tag = f"{v:g}"
        if f"success_{tag}" in row:
            lo, hi = row[f"success_{tag}_ci95"]
            out[f"full_runs_{tag}_%"] = round(100 * row[f"success_{tag}"], 1)
            out[f"ci95_{tag}_%"] = f"{100 * lo:.0f}-{100 * hi:.0f}"
    return out


DART_CODE = ("sim", "control", "data", "config.py", "study/dagger_rollout.py", "study/recorder.py")
"""Code whose change makes a recorded DART set stale."""


def dart_bags(folder, frames: int, profile: Profile | None = None, workers: int = 2) -> list[Path]:
    """The DART set of ``frames`` labels under ``folder/<key>``, recorded once and reused.

    The key covers the label budget, the profile and the code that records; a finished set has
    a ``done.json`` listing its bags. A folder without it (an interrupted recording) is recorded
    again, and sets of other keys (stale code, another budget) are removed."""
    p = profile or get_profile()
    folder = Path(folder)
    key = cache.content_key(int(frames), config.profile_dict(p), cache.code_version(DART_CODE),
                            length=12)
    target, done = folder / key, folder / key / "done.json"
    if done.is_file():
        names = json.loads(done.read_text())["bags"]
        if all((target / n).exists() for n in names):
            return [target / n for n in names]
    if folder.is_dir():
        for old in folder.iterdir():
            if old.is_dir():
                shutil.rmtree(old)
            else:
                old.unlink()
    bags = ro.record_dart_set(target, frames, p, workers=workers)
    atomic_write(done, json.dumps({"bags": [b.name for b in bags]}))
    return bags


def train_dart(model: str, frames: int, out, profile: Profile | None = None,
               camera: str = "left", workers: int = 2) -> Path:
    """Record ``frames`` DART labels (the PD with noise on its executed command) and train
    ``model`` on the PD training set plus them, like a DAgger iteration's retrain."""
    p = profile or get_profile()
    out = Path(out)
    bags = dart_bags(out.with_suffix(".dart"), frames, p, workers=workers)
    base = ensure_datasets(p)["pd_train"]
    fit(model, {}, [*base, *bags], p, out, camera=camera, epochs=p.dagger_epochs or None,
        progress=False)
    return out


def method_rows(model: str, dagger_rows: list[dict], out, profile: Profile | None = None,
                workers: int = 2) -> list[dict]:
    """One row per method for ``model``: behaviour cloning (DAgger's iteration 0), the paper's
    enrichment (person-like laps both ways, when the model has that recipe), DART with DAgger's
    number of added labels, and DAgger's last iteration."""
    p = profile or get_profile()
    run_dir = run_dir_for(out)
    base_labels = dagger_rows[0]["expert_labels"]
    added = dagger_rows[-1]["frames_added_total"]
    rows = [{"method": "behaviour cloning", "labels": base_labels, **_pick(dagger_rows[0])}]
    if ENRICHED.get(model):
        key = ENRICHED[model]
        ckpt = ensure(key, p, progress=False).checkpoint
        r = evaluate_iteration(ckpt, p, f"enriched-{key}", workers)
        extra = sum(getattr(p, "human_frames") for s in recipe(key).sets if s.startswith("human"))
        rows.append({"method": "enrichment (person-like laps)", "labels": base_labels + extra,
                     **_pick(r)})
    dart = train_dart(model, added, run_dir / "dart.pt", p, workers=workers)
    rows.append({"method": "DART (noisy PD)", "labels": base_labels + added,
                 **_pick(evaluate_iteration(dart, p, f"dart-{run_dir.name}", workers))})
    rows.append({"method": f"DAgger ({len(dagger_rows) - 1} iterations)",
                 "labels": dagger_rows[-1]["expert_labels"], **_pick(dagger_rows[-1])})
    return [{"model": model, **r} for r in rows]


def _pick(row: dict) -> dict:
    """Test MSE and success columns of an evaluation row."""
    return {"test_mse_rad2": row["test_mse"], **_success(row)}


def unseen_tracks(profile: Profile | None = None, n_random: int | None = None) -> list[str]:
    """The generalisation tracks: the built-in ones no data set uses, plus ``n_random`` (default
    the profile's ``unseen_random_tracks``) random tracks with seeds of their own (never those of
    DAgger's rollouts)."""
    p = profile or get_profile()
    n_random = p.unseen_random_tracks if n_random is None else n_random
    seeds = [int(config.make_rng(p.seed, "unseen-tracks", i).integers(0, 2**31))
             for i in range(n_random)]
    return [*UNSEEN_TRACKS, *(f"random:{s}" for s in seeds)]


def generalisation_rows(checkpoints: dict, tracks: list[str], profile: Profile | None = None,
                        laps: int | None = None, workers: int = 2) -> list[dict]:
    """Closed-loop success of each ``{label: checkpoint}`` on each track: both directions, both
    speeds, the profile's first start, varied lighting, ``laps`` laps a run (default the
    profile's ``unseen_laps``)."""
    p = profile or get_profile()
    laps = p.unseen_laps if laps is None else laps
    conds = conditions(p, speeds=config.SPEEDS, starts=p.starts[:1], lightings=("varied",))
    rows = []
    for label, ckpt in checkpoints.items():
        lat = drive_latency_ms(ckpt)
        for track in tracks:
            grid = closed_loop_grid(f"model:{ckpt}", f"{label}@{track}", conds, p, track=track,
                                    laps=laps, latency_ms=lat, workers=workers, progress=False)
            for agg in aggregate(grid, by=("speed",)):
                rows.append({"model": label, "track": track, "speed": agg["speed"],
                             "runs": agg["runs"], "full_runs": agg["full_runs"],
                             "ci95_%": _ci_text(agg),
                             "laps_mean": agg["laps_mean"], "mean_abs_cte_m": agg["mean_abs_cte_m"]})
    return rows


def behaviour_cloning_checkpoint(out) -> Path:
    """DAgger's iteration-0 checkpoint of the run writing ``out`` (behaviour cloning)."""
    return iteration_checkpoint(run_dir_for(out), 0)


HEADLINE_STARTS = (0.0, 0.25, 0.5, 0.75)
"""Starting points of the headline grid, fractions of the arc length."""
HEADLINE_LAPS = 3
"""Laps asked of each headline-grid run."""


def headline_conditions(profile: Profile | None = None, starts=None) -> list:
    """The headline grid's conditions: ``starts`` (default :data:`HEADLINE_STARTS`, or the
    profile's when it has one start) x both directions x constant and varied lighting (the
    profile's when it has one) x 0.6 and 1.2 m/s."""
    p = profile or get_profile()
    if starts is None:
        starts = HEADLINE_STARTS if len(p.starts) > 1 else p.starts
    lightings = ("constant", "varied") if len(p.lightings) > 1 else p.lightings
    return conditions(p, speeds=config.SPEEDS, starts=tuple(starts), lightings=lightings)


def headline_rows(checkpoints: dict, profile: Profile | None = None, laps: int | None = None,
                  starts=None, workers: int = 2, by=("speed",)) -> list[dict]:
    """The headline grid on the paper track — ``starts`` (default :data:`HEADLINE_STARTS`) x both
    directions x constant and varied lighting x 0.6 and 1.2 m/s, ``laps`` laps a run (default
    :data:`HEADLINE_LAPS`) — for each ``{label: checkpoint}``, each with its measured 1-thread
    latency. A profile with one start, one lighting or fewer laps (smoke) shrinks the grid to
    those. Rows per model and ``by`` (condition fields: "speed", "direction", "lighting",
    "start"; default the speed): runs, full runs with the 95 % Wilson interval, mean laps, mean
    |CTE| (m). The runs are cached, so a second call with another ``by`` drives nothing."""
    p = profile or get_profile()
    conds = headline_conditions(p, starts)
    laps = min(HEADLINE_LAPS, p.laps) if laps is None else laps
    rows = []
    for label, ckpt in checkpoints.items():
        lat = drive_latency_ms(ckpt)
        grid = closed_loop_grid(f"model:{ckpt}", f"headline {label}", conds, p, laps=laps,
                                latency_ms=lat, workers=workers, progress=False)
        for agg in aggregate(grid, by=tuple(by)):
            rows.append({"model": label, **{k: agg[k] for k in by}, "runs": agg["runs"],
                         "full_runs": agg["full_runs"],
                         "ci95_%": _ci_text(agg),
                         "laps_mean": agg["laps_mean"], "laps_of": agg["laps_of"],
                         "mean_abs_cte_m": agg["mean_abs_cte_m"]})
    return rows
