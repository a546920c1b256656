"""Rollouts that collect expert labels: the DAgger mixture and DART's noisy PD, through the Gym env.

One rollout drives ``racecar-il/LineFollow-v0`` (:class:`lib.sim.gym_env.LineFollowEnv`) for
``rollout_s`` simulated seconds in one condition (track, start, direction, speed, lighting),
rendering both lenses. At every step the expert — the authors' camera PD, :class:`lib.control.PDController`
— labels the left frame from the image alone, in frame order (its e_prev is the previous
frame's error; no privileged pose); then the executed command is

- DAgger: the expert's label with probability ``beta`` (one seeded draw per step,
  ``make_rng(seed, "dagger-beta")``), else the learner's (a :class:`ModelPolicy` on the same
  left frame; it is called every step, so its frame buffer stays current);
- DART (Laskey et al. 2017): the label plus Gaussian noise of std ``noise_rad``
  (``make_rng(seed, "dart-noise")``), saturated at the steering limit.

The bag (``lib.data.DriveLogWriter``, JPEG frames as in the recorded sets) holds what a
:class:`lib.study.recorder.BagRecorder` would write — both lenses stamped t_k, odometry at t_k,
a steering message stamped t_k + latency — except that the steering message carries the
expert's clean label, not the executed command. Pairing (latest command at or before an image)
thus gives image k the label of frame k-1, the same one-frame lag as the PD sets. Rollouts run
with ``resets`` (an off-track car is put back on the line and the run goes on), so each gives
exactly ``rollout_s / DT + 1`` frames, and with the PD's latency (:data:`ROLLOUT_LATENCY_MS`)
whoever drives: a fixed latency keeps the data deterministic for a seed (a measured one would
not be).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from lib import config
from lib.config import Profile, get_profile
from lib.control.pd import PDController
from lib.control.policy import ModelPolicy
from lib.data import DriveLogWriter
from lib.errors import ConfigError
from lib.sim.gym_env import LineFollowEnv
from lib.sim.spec import DIRECTIONS, MAX_LAPS
from lib.sim.trackgen import track_spec
from lib.sim.world import DT_NS, EPOCH_NS, LENSES
from lib.study.executor import map_jobs

ROLLOUT_LATENCY_MS = config.PD_LATENCY_MS
"""Latency of every rollout, ms (the PD's; see the module doc)."""
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""The golden ratio's fractional part: the step of the rollouts' start sequence (:func:`spread_starts`)."""


@dataclass(frozen=True)
class RolloutCondition:
    """Where one rollout drives."""

    track: str
    """A built-in name, a track path, or ``random:SEED`` (lib.sim.trackgen)."""
    start: float
    """Start, fraction of the arc length."""
    direction: str
    """"ccw" | "cw"."""
    speed: float
    """Speed set point, m/s."""
    lighting: str = "constant"
    """"constant" | "varied" (lib.sim.lighting, drawn from the rollout's seed)."""


def beta(i: int, beta0: float, decay: float) -> float:
    """The expert's share of the steps of DAgger iteration ``i``: 1 for iteration 0 (behaviour
    cloning on expert data), else ``beta0 * decay ** i``."""
    return 1.0 if i == 0 else float(beta0) * float(decay) ** int(i)


def rollout_tracks(profile: Profile | None = None, track: str = "paper") -> list[str]:
    """``track`` and the profile's ``dagger_random_tracks`` random tracks (``random:SEED``, the
    seeds keyed on the profile seed)."""
    p = profile or get_profile()
    return [track] + [f"random:{int(config.make_rng(p.seed, 'dagger-tracks', i).integers(0, 2**31))}"
                      for i in range(p.dagger_random_tracks)]


def rollout_conditions(profile: Profile | None = None, tracks=None) -> list[RolloutCondition]:
    """Tracks x ``dagger_starts`` x both directions x ``dagger_speeds`` of the profile (the
    starts before :func:`spread_starts` moves them per iteration)."""
    p = profile or get_profile()
    tracks = rollout_tracks(p) if tracks is None else list(tracks)
    return [RolloutCondition(str(t), float(s), d, float(v))
            for t, s, d, v in itertools.product(tracks, p.dagger_starts, DIRECTIONS, p.dagger_speeds)]


def spread_starts(conds: list[RolloutCondition], first: int = 0) -> list[RolloutCondition]:
    """``conds`` with each start moved along the track so that short rollouts cover it all.

    The k-th rollout of one (track, direction) in a run — counted from ``first`` x the number
    of ``conds`` of that pair, so that the next iteration (or DART's next cycle) continues the
    sequence — starts at ``start + frac(k * GOLDEN)`` (mod 1 of the arc length): a
    low-discrepancy sequence, whose first n terms leave no gap wider than about 2.6 / n of the
    track. Rollouts of a few seconds from one start would see the same short stretch of track
    in every iteration; the learner's states are wherever it drives, and the evaluation starts
    all round the track.
    """
    per_pair: dict = {}
    for c in conds:
        per_pair[(c.track, c.direction)] = per_pair.get((c.track, c.direction), 0) + 1
    seen: dict = {}
    out = []
    for c in conds:
        pair = (c.track, c.direction)
        k = first * per_pair[pair] + seen.get(pair, 0)
        seen[pair] = seen.get(pair, 0) + 1
        out.append(replace(c, start=float((c.start + k * GOLDEN) % 1.0)))
    return out


def rotate_lightings(conds: list[RolloutCondition], lightings, first: int = 0) -> list[RolloutCondition]:
    """``conds`` with condition j of cycle ``first`` driven in ``lightings[(j + first) % n]``.

    The evaluation grids drive in every lighting of the profile (``Profile.lightings``); rollouts
    in constant lighting alone never visit the learner's states under varied lighting. The
    rotation keeps the number of rollouts (the label budget): with two lightings half of each
    cycle's rollouts drive in each, and condition j swaps lighting from one cycle to the next.
    In the default order (tracks x starts x directions x speeds, :func:`rollout_conditions`)
    that pairs 0.6 m/s with constant and 1.2 m/s with varied lighting in iteration 1, and the
    other way round in iteration 2.
    """
    lightings = tuple(lightings)
    if not lightings:
        raise ConfigError("rotate_lightings: no lightings given")
    return [replace(c, lighting=str(lightings[(j + int(first)) % len(lightings)]))
            for j, c in enumerate(conds)]


def cycle_conditions(conds: list[RolloutCondition], cycle: int, lightings) -> list[RolloutCondition]:
    """The rollout conditions of cycle ``cycle`` (DAgger iteration ``cycle + 1``, DART's cycle
    ``cycle``): starts moved by :func:`spread_starts`, lightings by :func:`rotate_lightings`."""
    return rotate_lightings(spread_starts(conds, cycle), lightings, cycle)


def _executor(mode: str, learner, beta_: float, noise_rad: float, seed: int):
    """The function (obs, label) -> (executed command, whether the expert drove) of a rollout."""
    if mode == "dart":
        rng = config.make_rng(seed, "dart-noise")
        return lambda obs, label: (float(np.clip(label + rng.normal(0.0, noise_rad),
                                                 -config.STEER_LIMIT, config.STEER_LIMIT)), True)
    rng = config.make_rng(seed, "dagger-beta")

    def mix(obs, label):
        u = float(learner(obs["left"])) if learner is not None else label  # keeps its buffer
        expert = bool(rng.random() < beta_) or learner is None
        return (label if expert else u), expert
    return mix


def rollout(cond: RolloutCondition, path, seed: int, rollout_s: float, *, mode: str = "dagger",
            learner=None, beta_: float = 1.0, noise_rad: float = 0.0,
            frames: int | None = None) -> dict:
    """Drive one rollout (see the module doc) and record it as the bag ``path``.

    ``learner``: a controller on a bare left frame (``ModelPolicy``) or a checkpoint path;
    None drives the expert alone. ``frames``: stop after this many steps (default
    ``rollout_s / DT + 1``). Returns ``{"frames", "expert_steps", "off_track", "ended",
    "labels", "executed"}`` (the last two as lists, rad).
    """
    if mode not in ("dagger", "dart"):
        raise ConfigError(f"rollout mode {mode!r}: expected 'dagger' or 'dart'")
    if isinstance(learner, (str, Path)):
        learner = ModelPolicy.from_checkpoint(learner)
    if learner is not None and callable(getattr(learner, "reset", None)):
        learner.reset()
    env = LineFollowEnv(track_spec(cond.track), speed=cond.speed, laps=MAX_LAPS,
                        max_time_s=rollout_s, latency_ms=ROLLOUT_LATENCY_MS,
                        actuation_ms=config.ACTUATION_MS, resets=True, render_lenses=LENSES)
    expert = PDController()
    act = _executor(mode, learner, beta_, noise_rad, seed)
    obs, info = env.reset(seed=int(seed), options={"start": cond.start, "direction": cond.direction,
                                                   "lighting": cond.lighting})
    lat_ns = int(round(ROLLOUT_LATENCY_MS * 1e6))
    labels, executed, expert_steps = [], [], 0
    limit = frames if frames is not None else env.world.n_max
    with DriveLogWriter(Path(path), compressed=True) as w:
        while len(labels) < limit:
            stamp = EPOCH_NS + info["k"] * DT_NS
            for lens in LENSES:
                w.write_image(lens, stamp, info["frames"][lens])
            label = float(expert.step(info["frames"]["left"]))
            u, by_expert = act(obs, label)
            expert_steps += by_expert
            w.write_steering(stamp + lat_ns, label, cond.speed)
            vx, vy, r = env.world.car.velocity_body()
            w.write_odom(stamp, info["x"], info["y"], info["yaw"], vx, vy, r)
            labels.append(label)
            executed.append(u)
            obs, _, terminated, truncated, info = env.step(np.array([u]))
            if terminated or truncated:
                break
    return {"frames": len(labels), "expert_steps": expert_steps, "off_track": info["off_track"],
            "ended": info["ended"] or "frames", "labels": labels, "executed": executed}


def _rollout_job(args) -> dict:
    cond, path, seed, rollout_s, kwargs = args
    with config.torch_threads(1):     # one rollout per core
        out = rollout(RolloutCondition(**cond), path, seed, rollout_s, **kwargs)
    out.pop("labels"), out.pop("executed")   # the bag holds the labels
    return out


def run_rollouts(jobs: list[tuple], workers: int = 1, progress: bool = False,
                 desc: str = "rollouts") -> list[dict]:
    """Rollouts ``(cond, path, seed, rollout_s, kwargs)`` through :func:`lib.study.executor.map_jobs`
    (``kwargs`` with a checkpoint path as ``learner``); their summaries, in order."""
    jobs = [(asdict(c), str(p), int(s), float(r), dict(k)) for c, p, s, r, k in jobs]
    return map_jobs(_rollout_job, jobs, workers, desc=desc, progress=progress)


def record_dart_set(folder, frames: int, profile: Profile | None = None, *,
                    noise_rad: float | None = None, conds=None, seed: int | None = None,
                    workers: int = 1, progress: bool = False) -> list[Path]:
    """DART: record the PD with Gaussian noise on its executed command (labels clean) as bags
    ``folder/dart_XX``, cycling over ``conds`` (default: the profile's rollout conditions) with
    rollouts of ``dagger_rollout_s`` until ``frames`` labels are recorded (the last one cut
    short) — pass DAgger's ``frames_added`` for the same budget of expert labels. Cycle c of
    the conditions is DAgger's iteration c + 1 (:func:`cycle_conditions`: the same starts and
    lightings), so both methods cover the same stretches of track in the same light."""
    p = profile or get_profile()
    noise = p.dart_noise_rad if noise_rad is None else float(noise_rad)
    if not (isinstance(frames, (int, np.integer)) and frames >= 1) or not 0 <= noise <= 1:
        raise ConfigError(f"record_dart_set: frames {frames!r} must be >= 1 and noise_rad "
                          f"{noise!r} in [0, 1] rad")
    conds = rollout_conditions(p) if conds is None else list(conds)
    seed = p.seed if seed is None else int(seed)
    per = int(np.floor(p.dagger_rollout_s / config.DT + 1e-9)) + 1
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    jobs, left, j = [], int(frames), 0
    while left > 0:
        n = min(per, left)
        jobs.append((cycle_conditions(conds, j // len(conds), p.lightings)[j % len(conds)],
                     folder / f"dart_{j:02d}",
                     int(config.make_rng(seed, "dart", j).integers(0, 2**31)), p.dagger_rollout_s,
                     {"mode": "dart", "noise_rad": noise, "frames": n}))
        left -= n
        j += 1
    run_rollouts(jobs, workers, progress, desc="DART rollouts")
    return [job[1] for job in jobs]
