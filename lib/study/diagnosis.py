"""Why a learned controller fails, and what a notebook run computed: the shadow expert, the
first failing condition, the run-time note."""
from __future__ import annotations

import time

import numpy as np

from lib import cache, config
from lib.config import Profile
from lib.sim.track import load_track
from lib.sim.world import run_closed_loop
from lib.study.grids import Condition, build_controller


def first_failure(rows: list[dict]) -> Condition | None:
    """The condition of the first grid row that did not complete its laps, or None."""
    for r in rows:
        if r["laps_completed"] < r["laps_asked"]:
            return Condition(r["speed"], r["direction"], r["start"], r["lighting"])
    return None


RUN_TIME_KINDS = {"datasets": "data sets", "models": "models", "metrics": "test metrics",
                  "latency": "policy latencies", "closed_loop": "closed-loop runs"}
"""The cache kinds a notebook's run-time note reports, and their names there."""


def run_time_note(t0: float, profile: Profile) -> str:
    """One line for the end of a notebook: its run time, and how much came from caches."""
    minutes = (time.perf_counter() - t0) / 60
    parts = []
    for kind, what in RUN_TIME_KINDS.items():
        slot = cache.STATS.get(kind, {"hits": 0, "misses": 0})
        if slot["hits"] or slot["misses"]:
            parts.append(f"{what}: {slot['misses']} computed now, {slot['hits']} read back")
    return (f"notebook run time: {minutes:.1f} min (profile {profile.name}); "
            + ("; ".join(parts) or "nothing cached") + " (a fresh clone computes everything)")


def shadow_expert(spec, cond: Condition, expert="pd", track: str = "paper", laps: int = 1,
                  latency_ms: float = config.PD_LATENCY_MS, seed: int = 0) -> dict:
    """Drive ``spec`` in ``cond`` while the expert rides along on the same frames without acting.

    Returns arrays over the run's steps: ``t`` (s), ``learner`` and ``expert`` steering (rad),
    ``cte`` (m), plus ``ended`` — what the expert would have commanded on the states the learner
    itself visits (the covariate shift of behaviour cloning; the data DAgger would collect).
    """
    trk = load_track(track)
    learner = build_controller(spec, trk, seed, cond.speed)
    teacher = build_controller(expert, trk, seed, cond.speed, keep=False)   # never the learner itself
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
    with config.torch_threads(1):
        res = run_closed_loop(both, track=trk, speed=cond.speed, laps=laps, start=cond.start,
                              direction=cond.direction, lighting=cond.lighting, seed=seed,
                              latency_ms=latency_ms, actuation_ms=config.ACTUATION_MS)
    a = np.asarray(rows, np.float64).reshape(-1, 4)
    return {"t": a[:, 0], "learner": a[:, 1], "expert": a[:, 2], "cte": a[:, 3], "ended": res.ended,
            "laps": res.summary["laps_completed"]}
