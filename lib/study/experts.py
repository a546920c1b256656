"""The experts against the real ones (issue 12): label statistics of simulated and real runs, and
the fit of the person-like driver to the real person run.

- :func:`real_label_stats`: :func:`lib.study.realstats.label_stats` of the two real training
  folders' left lens (``config.REAL_TRAIN_DIRS``: the PD run and the person run);
- :func:`paired_labels`: the labels a recorder would store for a closed-loop trace: each capture
  paired with the latest command *published* (capture + latency) at or before it
  (:func:`lib.data.log.pair_latest`, the rule the bags are read with);
- :func:`expert_stats`: short closed-loop runs of the PD or the person-like driver with the real
  timing (frame_timing "pd" / "person", the PD's latency distribution), both directions, through
  :mod:`lib.sim.world`, and their label statistics;
- :func:`fit_person_driver`: a small grid over the person driver's dead-band, gain, preview time
  and perception noise (the reaction time, minimum hold and rate limit come from the open-loop
  fit of the real run, see docs/DECISIONS.md), scored against the real person run's rate,
  autocorrelation at 0.2 s, std and big-turn share; a candidate must also drive a lap at
  1.2 m/s both ways on every built-in track without leaving the lane (the fast sets are recorded at that speed); the
  best values are written to ``lib/control/person_driver.json``.
"""
from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

from lib import config
from lib.control.drivers import PERSON_DEFAULTS, PERSON_DRIVER_JSON, HumanDriver
from lib.control.pd import PDController
from lib.data.log import pair_latest
from lib.data.real import scan_real_folder
from lib.errors import ConfigError
from lib.io import atomic_write
from lib.sim.track import BUILTIN_TRACKS
from lib.sim.world import run_closed_loop
from lib.study.realstats import label_stats

KINDS = ("pd", "person")
"""The two experts: the authors' PD and the person (joystick) driver."""
GOAL = {"rate_ratio": (0.7, 1.4), "ac_abs_diff": 0.08}
"""Issue 12's goal: mean abs steering rate within 0.7-1.4x the real, |delta ac(0.2 s)| <= 0.08."""
FIT_GRID = {"deadband": (0.03, 0.05, 0.072), "gain": (1.15, 1.3), "lookahead_time": (0.45, 0.6),
            "noise": (math.radians(2.0), math.radians(2.75), math.radians(3.5))}
"""The person driver's fitted parameters and their candidate values (rad, x, s, rad)."""


def real_label_stats(root=None) -> dict:
    """{"pd": stats, "person": stats} of the real training folders' left lens (None: no data)."""
    return {kind: {**label_stats(t, u), "folder": Path(rel).name}
            for (kind, (t, u)), rel in zip(real_label_traces(root).items(), config.REAL_TRAIN_DIRS)}


def paired_labels(trace: dict, max_skew_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(capture stamps s, labels rad) of a closed-loop trace, paired as a recorder's bag is read:
    the latest command published (t + latency_s) at or before each capture, at most
    ``max_skew_s`` (the readers' default) older; captures with none are dropped."""
    t = np.asarray(trace["t"], float)
    img = np.round(t * 1e9).astype(np.int64)
    pub = np.round((t + np.asarray(trace["latency_s"], float)) * 1e9).astype(np.int64)
    idx = pair_latest(img, pub, int(round(max_skew_s * 1e9)))
    ok = idx >= 0
    return t[ok], np.asarray(trace["steer_cmd"], float)[idx[ok]]


def make_expert(kind: str, seed: int, params: dict | None = None):
    """The PD on the left lens, or the person-like driver (``params`` override its defaults)."""
    if kind == "pd":
        return PDController()
    if kind == "person":
        return HumanDriver("paper", seed=seed, **(params or {}))
    raise ConfigError(f"expert {kind!r}: expected one of {', '.join(KINDS)}")


def expert_spec(kind: str) -> dict:
    """The RunSpec fields of an expert's recording: the real run's frame timing, and for the PD
    the latency distribution of the real PD (plus the actuation delay of every controller)."""
    timing = {"frame_timing": kind, "actuation_ms": config.ACTUATION_MS}
    if kind == "pd":
        timing.update(latency_dist="pd", latency_ms=config.PD_LATENCY_MS)
    return timing


def expert_stats(kind: str, seconds: float = 30.0, seed: int = 0, params: dict | None = None,
                 starts=(0.0,), directions=("ccw", "cw"), lighting: str = "constant") -> dict:
    """Label statistics of ``kind`` driving ``seconds`` from each start in each direction on the
    paper track at 0.6 m/s with the real timing: the runs' paired labels, pooled (rate and ac
    per run boundary never span two runs: the statistics are frame-weighted means)."""
    per = []
    for i, (start, direction) in enumerate(itertools.product(starts, directions)):
        run_seed = seed + i
        res = run_closed_loop(make_expert(kind, run_seed, params), "paper", speed=config.SPEED_LOW,
                              laps=10_000, start=start, direction=direction, lighting=lighting,
                              seed=run_seed, max_time_s=seconds, **expert_spec(kind))
        t, u = paired_labels(res.trace)
        per.append(label_stats(t, u))
    return pool_stats(per)


def pool_stats(per: list[dict]) -> dict:
    """Frame-weighted means of label_stats dicts (one per run)."""
    n = np.array([p["n"] for p in per], float)
    out = {k: float(np.average([p[k] for p in per], weights=n))
           for k in ("std", "big_share", "mean_abs_rate", "ac_0.2s")}
    return {"n": int(n.sum()), **out}


def goal_check(sim: dict, real: dict) -> dict:
    """{"rate_ratio", "ac_diff", "ok"} of simulated against real label statistics."""
    ratio = sim["mean_abs_rate"] / real["mean_abs_rate"]
    diff = sim["ac_0.2s"] - real["ac_0.2s"]
    lo, hi = GOAL["rate_ratio"]
    return {"rate_ratio": ratio, "ac_diff": diff,
            "ok": bool(lo <= ratio <= hi and abs(diff) <= GOAL["ac_abs_diff"])}


def person_score(sim: dict, real: dict) -> float:
    """Mismatch of a candidate: log rate ratio, ac difference in goal units, std and big share."""
    return (math.log(sim["mean_abs_rate"] / real["mean_abs_rate"]) ** 2
            + ((sim["ac_0.2s"] - real["ac_0.2s"]) / GOAL["ac_abs_diff"]) ** 2
            + ((sim["std"] - real["std"]) / 0.03) ** 2
            + ((sim["big_share"] - real["big_share"]) / 0.1) ** 2)


def drives_fast(params: dict, seeds=(0, 1, 2, 3)) -> bool:
    """Whether the person driver with ``params`` drives a lap at SPEED_HIGH both ways on every
    built-in track without leaving the lane, with the closed-loop grids' delays (PD_LATENCY_MS +
    ACTUATION_MS, which lib.study.grids applies to every controller), for each of ``seeds`` (the
    perception noise and drifts are random); physics only."""
    for seed, track, direction in itertools.product(seeds, sorted(BUILTIN_TRACKS), ("ccw", "cw")):
        driver = HumanDriver(track, seed=seed, speed=config.SPEED_HIGH, **params)
        res = run_closed_loop(driver, track, speed=config.SPEED_HIGH, laps=1, seed=seed,
                              direction=direction, latency_ms=config.PD_LATENCY_MS,
                              actuation_ms=config.ACTUATION_MS)
        if res.ended != "laps":
            return False
    return True


def fit_person_driver(real: dict | None = None, seconds: float = 25.0, seed: int = 7,
                      grid: dict = FIT_GRID, write: bool = True, log=print) -> dict:
    """Fit the person driver's dead-band and gain to the real person run (a grid of short
    closed-loop runs, no rendering); write the best to lib/control/person_driver.json.

    -> {"params", "sim", "real", "score", "candidates"}."""
    real = real or real_label_stats().get("person")
    if real is None:
        raise ConfigError("fit_person_driver: the real person run is needed (RACECAR_REAL_DATA)")
    fixed = {k: PERSON_DEFAULTS[k] for k in ("reaction_time", "rate_limit", "min_hold")}
    rows = []
    for values in itertools.product(*grid.values()):
        params = {**fixed, **dict(zip(grid, values))}
        if not drives_fast(params):
            log(f"  {params}: leaves the lane at {config.SPEED_HIGH} m/s, skipped")
            continue
        sim = expert_stats("person", seconds, seed, params, starts=(0.0, 0.5))
        rows.append({"params": params, "sim": sim, "score": person_score(sim, real)})
        log(f"  {params} -> rate {sim['mean_abs_rate']:.3f} ac {sim['ac_0.2s']:.3f} "
            f"std {sim['std']:.3f} big {sim['big_share']:.3f} score {rows[-1]['score']:.2f}")
    best = min(rows, key=lambda r: r["score"])
    out = {"params": best["params"], "sim": best["sim"], "real": real, "score": best["score"],
           "method": f"grid over {dict(grid)} (candidates that leave the lane at 1.2 m/s "
                     f"on a built-in track, seeds 0-3, skipped); {seconds:g} s runs from s = 0 and 0.5 both ways, "
                     "frame_timing 'person'; reaction_time, rate_limit and min_hold from the "
                     "open-loop fit of the real person run (docs/DECISIONS.md)",
           "candidates": [{**r["params"], **{k: r["sim"][k] for k in ("mean_abs_rate", "ac_0.2s",
                                                                      "std", "big_share")},
                           "score": r["score"]} for r in rows]}
    if write:
        atomic_write(PERSON_DRIVER_JSON, json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    fit = fit_person_driver()
    print(json.dumps({k: fit[k] for k in ("params", "sim", "real", "score")}, indent=1))


SET_KINDS = {"pd_train": "pd", "pd_test": "pd", "human_ccw": "person", "human_cw": "person"}
"""Which expert drove each recorded set of :func:`lib.study.recording.record_specs`."""


def left_labels(logs) -> list[tuple[np.ndarray, np.ndarray]]:
    """(stamps s, labels rad) of the left lens of each DriveLog (one run each)."""
    out = []
    for lg in logs:
        keep = lg.camera == "left"
        out.append((lg.stamps_ns[keep] / 1e9, np.asarray(lg.steering[keep], float)))
    return out


def label_rows(sets: dict, real: dict) -> list[dict]:
    """The label statistics of the recorded sets ``{set name: [DriveLogs]}`` (left lens, runs
    pooled frame-weighted) beside the real training run of the same expert, with issue 12's
    goal check (mean abs rate within 0.7-1.4x, |delta ac(0.2 s)| <= 0.08)."""
    rows = []
    for kind in KINDS:
        if kind in real:
            r = real[kind]
            rows.append({"expert": kind, "data": f"real ({r['folder']})", "n": r["n"],
                         "rate_rad_s": r["mean_abs_rate"], "ac_0.2s": r["ac_0.2s"],
                         "std_rad": r["std"], "share_gt_0.2rad": r["big_share"], "goal": ""})
        for name, logs in sets.items():
            if SET_KINDS.get(name) != kind:
                continue
            s = pool_stats([label_stats(t, u) for t, u in left_labels(logs) if len(t) > 5])
            goal = goal_check(s, real[kind])["ok"] if kind in real else None
            rows.append({"expert": kind, "data": f"simulated {name}", "n": s["n"],
                         "rate_rad_s": s["mean_abs_rate"], "ac_0.2s": s["ac_0.2s"],
                         "std_rad": s["std"], "share_gt_0.2rad": s["big_share"],
                         "goal": "" if goal is None else ("met" if goal else "missed")})
    return rows


def real_label_traces(root=None) -> dict:
    """{"pd" | "person": (stamps s, labels rad)} of the real training runs' left lens."""
    root = Path(root) if root is not None else config.real_data_root()
    if root is None:
        return {}
    out = {}
    for kind, rel in zip(KINDS, config.REAL_TRAIN_DIRS):
        rows = scan_real_folder(root / rel, "left")
        out[kind] = (rows.stamps_ns / 1e9, np.asarray(rows.steering, float))
    return out
