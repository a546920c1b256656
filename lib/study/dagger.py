"""DAgger (Ross et al. 2011) with the authors' camera PD as the expert, resumable per iteration.

Iteration 0 is behaviour cloning: the model trained on the PD training set (``pd_train`` of
:func:`lib.study.recording.ensure_datasets`). Iteration i >= 1 rolls the previous iteration's
model out in the mixture "the expert drives with probability beta_i = beta0 * decay ** i, per
step" over the rollout conditions (tracks x starts x directions x speeds of the profile, starts
moved along the track and lightings rotated per iteration, see
:mod:`lib.study.dagger_rollout`), through the Gym env; the expert labels every visited frame
from the image; the bags go under ``<run>/iter_XX/bags/``; the model is then retrained **from
scratch** (:func:`lib.learning.train.fit`, seeded) on the base set plus every iteration's bags,
and evaluated: offline MSE on the PD test set, and closed-loop success at 0.6 and 1.2 m/s
(:func:`lib.study.grids.closed_loop_grid` on the paper track, the checkpoint as
``model:PATH`` with its measured 1-thread latency).

State: ``<run>/state.json`` (:class:`lib.cache.JsonCache`, tagged with the run's settings)
holds one metrics row per finished iteration. A finished iteration is never redone; a half-done
one (an interrupt, an error) has its folder removed and is redone from its start; other
settings (another profile, model, seed or track list) start the run afresh. Everything but the
measured latencies (hence the closed-loop delays) is deterministic for a seed.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

from lib import cache, config
from lib.config import Profile, get_profile
from lib.errors import ConfigError
from lib.io import atomic_path, output_lock
from lib.learning.evaluate import evaluate_checkpoint
from lib.learning.train import check_out, fit
from lib.models import MODEL_NAMES
from lib.progress import interactive, tqdm
from lib.study import dagger_rollout as ro
from lib.study.grids import aggregate, closed_loop_grid, conditions
from lib.study.recording import ensure_datasets
from lib.study.timing import drive_latency_ms
from lib.study.zoo import sim_test_logs

STATE_FILE = "state.json"
"""The run's state file inside its folder."""
DAGGER_CODE = ("study/dagger.py", "study/dagger_rollout.py", "sim/gym_env.py", "sim/trackgen.py")
"""Code whose change makes a DAgger run's state stale (with the data version of the base set)."""
MAX_ITERATIONS = 50
"""Most DAgger iterations of one run."""


def _settings(model: str, model_cfg: dict, profile: Profile, tracks: list, camera: str) -> dict:
    """What decides a run's iterations (the state file's tag; not their number, so a finished
    run asked for more iterations continues)."""
    return {"model": model, "model_cfg": model_cfg, "camera": camera, "tracks": tracks,
            "profile": config.profile_dict(profile), "code": cache.code_version(DAGGER_CODE),
            "data": cache.code_version(("sim", "control", "data"))}


def run_dir_for(out) -> Path:
    """The run folder of the checkpoint ``out``: ``<out stem>.dagger/`` beside it."""
    out = Path(out)
    return out.with_name(out.stem + ".dagger")


def iteration_checkpoint(run_dir, i: int) -> Path:
    """The checkpoint of iteration ``i``: ``<run>/iter_XX/model.pt``."""
    return Path(run_dir) / f"iter_{i:02d}" / "model.pt"


def done_iterations(run_dir, settings: dict) -> dict:
    """{iteration: metrics row} of the finished iterations in the state file (checkpoint present)."""
    entries = cache.JsonCache(Path(run_dir) / STATE_FILE, tag=settings).entries()
    return {int(k): v for k, v in entries.items()
            if k.isdigit() and iteration_checkpoint(run_dir, int(k)).is_file()}


def _collect(i: int, run_dir: Path, profile: Profile, tracks: list, workers: int,
             progress: bool) -> tuple[list[Path], dict]:
    """Iteration i's rollouts with the previous model: (bags, summary)."""
    b = ro.beta(i, profile.dagger_beta0, profile.dagger_beta_decay)
    learner = str(iteration_checkpoint(run_dir, i - 1))
    conds = ro.cycle_conditions(ro.rollout_conditions(profile, tracks), i - 1, profile.lightings)
    folder = run_dir / f"iter_{i:02d}" / "bags"
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(c, folder / f"roll_{j:02d}",
             int(config.make_rng(profile.seed, "dagger", i, j).integers(0, 2**31)),
             profile.dagger_rollout_s, {"learner": learner, "beta_": b}) for j, c in enumerate(conds)]
    rows = ro.run_rollouts(jobs, workers, progress, desc=f"DAgger {i}: rollouts")
    frames = sum(r["frames"] for r in rows)
    return [j[1] for j in jobs], {
        "beta": b, "rollouts": len(rows), "steps": frames,
        "expert_steps": sum(r["expert_steps"] for r in rows),
        "rollout_off_track": sum(r["off_track"] for r in rows),
        # the first image of a bag has no label before it (the one-frame lag of the PD sets)
        "frames_added": frames - len(rows)}


def evaluate_iteration(ckpt: Path, profile: Profile, label: str, workers: int = 2,
                       closed_loop: bool = True) -> dict:
    """Offline MSE on the PD test set (left lens), the policy latency and closed-loop success at
    0.6 and 1.2 m/s (paper track, both directions, the profile's starts, constant lighting,
    ``dagger_eval_laps`` laps): one flat dict."""
    test = evaluate_checkpoint(ckpt, sim_test_logs(profile, "left"), camera="left", progress=False)
    lat = drive_latency_ms(ckpt)
    out = {"test_mse": test["mse"], "test_rmse_deg": test["rmse_deg"],
           "test_within_5deg": test["within_5deg"], "latency_ms": lat}
    if not closed_loop:
        return out
    conds = conditions(profile, speeds=config.SPEEDS, lightings=("constant",))
    rows = closed_loop_grid(f"model:{ckpt}", label, conds, profile, laps=profile.dagger_eval_laps,
                            latency_ms=lat, workers=workers, progress=False)
    for agg in aggregate(rows, by=("speed",)):
        tag = f"{agg['speed']:g}"
        out.update({f"success_{tag}": agg["full_runs"] / agg["runs"], f"runs_{tag}": agg["runs"],
                    f"success_{tag}_ci95": [agg["full_ci95_lo"], agg["full_ci95_hi"]],
                    f"mean_abs_cte_{tag}_m": agg["mean_abs_cte_m"], f"laps_mean_{tag}": agg["laps_mean"]})
    return out


def _iteration(i: int, run_dir: Path, model: str, model_cfg: dict, profile: Profile, base: list,
               tracks: list, camera: str, done: dict, opts: dict) -> dict:
    """Run iteration ``i`` from its start; its metrics row."""
    folder = run_dir / f"iter_{i:02d}"
    if folder.exists():
        shutil.rmtree(folder)      # a half-done iteration is redone from its start
    folder.mkdir(parents=True)
    hook, progress = opts["hook"], opts["progress"]
    t0 = time.perf_counter()
    row = {"iteration": i, "beta": 1.0, "rollouts": 0, "steps": 0, "expert_steps": 0,
           "rollout_off_track": 0, "frames_added": 0}
    if i > 0:
        hook("rollouts", i)
        _, summary = _collect(i, run_dir, profile, tracks, opts["workers"], progress)
        row.update(summary)
    t1 = time.perf_counter()
    hook("train", i)
    bags = [p for k in range(1, i + 1) for p in sorted((run_dir / f"iter_{k:02d}" / "bags").iterdir())
            if not p.name.startswith(".")]
    ckpt = iteration_checkpoint(run_dir, i)
    res = fit(model, dict(model_cfg), [*base, *bags], profile, ckpt, camera=camera,
              epochs=profile.dagger_epochs or None, resume=False, progress=progress)
    t2 = time.perf_counter()
    hook("evaluate", i)
    row.update(evaluate_iteration(ckpt, profile, f"dagger-{run_dir.name}-it{i:02d}",
                                  opts["workers"], opts["closed_loop"]))
    prior = sum(done[k]["frames_added"] for k in range(1, i))
    row.update({"frames_added_total": prior + row["frames_added"],
                "expert_labels": opts["base_frames"] + prior + row["frames_added"],
                "val_mse": res.best_val_loss, "best_epoch": res.best_epoch,
                "checkpoint": str(ckpt.relative_to(run_dir)),
                "rollout_s": round(t1 - t0, 2), "train_s": round(t2 - t1, 2),
                "eval_s": round(time.perf_counter() - t2, 2)})
    return row


def _noop(stage: str, i: int) -> None:
    """The default hook (tests raise from theirs to simulate an interrupt)."""


def run_dagger(model: str, out, profile: Profile | str | None = None, *, iterations: int | None = None,
               track: str = "paper", tracks=None, model_cfg: dict | None = None,
               camera: str = "left", workers: int = 2, closed_loop: bool = True,
               progress: bool = True, hook=_noop, log=tqdm.write) -> list[dict]:
    """Run (or resume) DAgger for ``model`` and write its last iteration's checkpoint to ``out``.

    The run's folder is :func:`run_dir_for` (``out``'s stem + ``.dagger``). ``iterations``
    (default the profile's ``dagger_iterations``) counts iteration 0; ``tracks`` (default
    ``track`` plus the profile's random tracks) are where the rollouts drive; ``camera``: the
    lenses trained on ("left": the expert's own lens; the bags hold both); ``workers``: processes
    of the rollouts and the closed-loop grids (1 = this one); ``closed_loop=False`` skips the
    closed-loop evaluation. ``hook(stage, i)`` is called at each stage ("rollouts", "train",
    "evaluate") of iteration i; ``log`` gets one line per iteration (resumed ones included).
    Returns the metrics rows, one per iteration (see :func:`_iteration`).
    """
    out = check_out(out)
    profile = profile if isinstance(profile, Profile) else get_profile(profile)
    iterations = profile.dagger_iterations if iterations is None else iterations
    if model not in MODEL_NAMES:
        raise ConfigError(f"model {model!r}: choose one of {', '.join(MODEL_NAMES)}")
    if not (isinstance(iterations, int) and 1 <= iterations <= MAX_ITERATIONS):
        raise ConfigError(f"iterations {iterations!r}: must be an integer in 1..{MAX_ITERATIONS}")
    tracks = ro.rollout_tracks(profile, track) if tracks is None else [str(t) for t in tracks]
    model_cfg = dict(model_cfg or {})
    run_dir = run_dir_for(out)
    settings = _settings(model, model_cfg, profile, tracks, camera)
    with output_lock(out, "checkpoint"):
        run_dir.mkdir(parents=True, exist_ok=True)
        state = cache.JsonCache(run_dir / STATE_FILE, tag=settings)
        done = done_iterations(run_dir, settings)
        base = ensure_datasets(profile)["pd_train"]
        opts = {"hook": hook, "progress": progress and interactive(),   # inner bars: terminal only
                "workers": workers, "closed_loop": closed_loop,
                "base_frames": profile.pd_train_frames}
        first = next((i for i in range(iterations) if i not in done), iterations)
        if done:
            log(f"DAgger {run_dir}: iterations 0..{first - 1} done, "
                + (f"resuming at iteration {first}" if first < iterations else "nothing left to do"))
        bar = tqdm(range(iterations), desc=f"DAgger {model}", unit="iteration", disable=not progress)
        for i in bar:
            if i in done:
                continue
            row = _iteration(i, run_dir, model, model_cfg, profile, base, tracks, camera, done, opts)
            done[i] = row
            state.put({str(i): row})
            log(_line(row))
        bar.close()
        final = iteration_checkpoint(run_dir, iterations - 1)
        with atomic_path(out) as tmp:
            shutil.copyfile(final, tmp)
    return [done[i] for i in range(iterations)]


def _line(row: dict) -> str:
    """One line about a finished iteration."""
    ok = "".join(f", success {v:g} m/s {row[f'success_{v:g}']:.2f}" for v in config.SPEEDS
                 if f"success_{v:g}" in row)
    return (f"DAgger iteration {row['iteration']}: beta {row['beta']:.3g}, {row['frames_added']} "
            f"frames added ({row['expert_labels']} expert labels so far), test MSE "
            f"{row['test_mse']:.3e} rad^2{ok}")
