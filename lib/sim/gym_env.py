"""The line-following task as a Gymnasium environment: ``racecar-il/LineFollow-v0``.

A thin layer over :class:`lib.sim.world.World` (one :class:`~lib.sim.spec.RunSpec` per episode)::

    import gymnasium, lib.sim.gym_env  # importing the module registers the id
    env = gymnasium.make("racecar-il/LineFollow-v0", track="paper", speed=0.6)
    obs, info = env.reset(seed=0, options={"start": 0.25, "direction": "cw"})
    obs, reward, terminated, truncated, info = env.step(np.array([0.1], np.float32))

- **Observation** (a Dict): ``"left"`` the left lens, uint8 BGR ``(H, W, 3)`` with
  ``(H, W) = obs_hw`` (default the controllers' full (360, 640); smaller sizes by
  ``cv2.INTER_AREA``), ``"right"`` too when ``stereo=True``, and ``"speed"`` the car's forward
  speed, Box(1,) float32 m/s.
- **Action**: steering, Box([-0.34], [0.34]) rad (+ = left); with ``control_speed=True`` a
  second component, the speed set point, in [0, MAX_SPEED] m/s. Out-of-range actions are
  clipped; an action is used at the precision given.
- **Reward** per step: the progress along the line since the last step (m, negative when driving
  backwards) minus ``cte_coef * |cte| * dt`` with the cross-track error of the new state (m) and
  dt = 0.04 s; the default :data:`CTE_COEF` = 1 /s makes a car 10 cm off the line at 0.6 m/s
  lose 1/6 of its progress reward.
- **Episode end**: ``terminated`` when the world ends the run by leaving the track or a collision
  (never with ``resets=True``); ``truncated`` at the RunSpec's time limit or when the laps are done.
- **Timing**: latency and actuation delay from the RunSpec fields, as in World; with
  ``measured_latency`` the wall time between the observation's return and the next ``step`` call
  is the latency (the agent's compute time).
- ``reset(seed=..., options=...)`` builds the episode's RunSpec: the base spec (the keyword
  arguments of the constructor, or ``spec``) with ``seed`` and the options ``start``,
  ``direction``, ``lighting``, ``speed`` (and ``lateral``, ``heading``) replaced. Without a seed
  the episode's seed is drawn from the env's ``np_random``.
- ``info``: the CarState fields (``x, y, yaw, v, s, cte, heading_error, direction, steer,
  yaw_rate, progress``), ``t``, ``k`` (control step), ``ended`` ("" while running),
  ``off_track`` / ``collisions`` (counts so far) and ``frames`` ({lens: (360, 640, 3) uint8}:
  the full frames of the step, the observed lenses plus ``render_lenses``).

``env.unwrapped.run_spec`` is the base RunSpec, ``env.unwrapped.world`` the episode's World and
``env.unwrapped.observation`` its last :class:`~lib.sim.world.Observation` (what a lib.control
controller takes). Stepping with a controller's commands as float64 arrays reproduces
:func:`lib.sim.world.run_closed_loop` of the same spec bit for bit (a float32 action rounds the
command to float32).
"""
from __future__ import annotations

import dataclasses
import time

import cv2
import gymnasium
import numpy as np
from gymnasium import spaces

from lib import config
from lib.errors import ConfigError
from lib.sim.spec import MAX_SPEED, RunSpec
from lib.sim.world import LENSES, World

ENV_ID = "racecar-il/LineFollow-v0"
"""The registered environment id."""
CTE_COEF = 1.0
"""Cross-track penalty of the reward, per second: ``cte_coef * |cte| (m) * dt (s)`` each step."""
RESET_OPTIONS = ("start", "direction", "lighting", "speed", "lateral", "heading")
"""The RunSpec fields ``reset(options=...)`` may replace."""
SPEED_BOUND = 2.0 * MAX_SPEED
"""Bound of the ``speed`` observation, m/s (the measured speed, clipped)."""


class LineFollowEnv(gymnasium.Env):
    """The MIT Racecar on a track, following the red line from its camera (see the module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(config.CONTROL_HZ)}

    def __init__(self, track="paper", *, spec: RunSpec | None = None, stereo: bool = False,
                 obs_hw=(config.FRAME_H, config.FRAME_W), control_speed: bool = False,
                 cte_coef: float = CTE_COEF, render_lenses=(), render_mode: str | None = None,
                 **fields):
        """``track`` (name, path, Track) and ``fields`` (any RunSpec field: speed, laps,
        latency_ms, actuation_ms, max_time_s, resets, ...) form the base RunSpec, or give a
        ready ``spec``. ``render_lenses``: extra lenses rendered every step (in info["frames"])."""
        super().__init__()
        if spec is None:
            spec = RunSpec(track, **fields)
        elif fields:
            spec = dataclasses.replace(spec, **fields)
        self.run_spec = spec
        try:
            h, w = (int(v) for v in obs_hw)
        except (TypeError, ValueError):
            raise ConfigError(f"obs_hw {obs_hw!r}: expected (height, width) in pixels") from None
        if not (1 <= h <= config.FRAME_H and 1 <= w <= config.FRAME_W):
            raise ConfigError(f"obs_hw {obs_hw!r}: each side from 1 to the frame's "
                              f"{config.FRAME_H} x {config.FRAME_W}")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode {render_mode!r}: only 'rgb_array' (or None)")
        self.obs_hw, self.stereo, self.control_speed = (h, w), bool(stereo), bool(control_speed)
        self.cte_coef, self.render_mode = float(cte_coef), render_mode
        self.obs_lenses = ("left", "right") if self.stereo else ("left",)
        extra = tuple(render_lenses)
        if not all(lens in LENSES for lens in extra):
            raise ConfigError(f"render_lenses {extra!r}: expected lenses among 'left', 'right'")
        self.lenses = tuple(lens for lens in LENSES if lens in set(self.obs_lenses) | set(extra))
        image = spaces.Box(0, 255, (h, w, 3), np.uint8)
        self.observation_space = spaces.Dict(
            {**{lens: image for lens in self.obs_lenses},
             "speed": spaces.Box(-SPEED_BOUND, SPEED_BOUND, (1,), np.float32)})
        lim = np.float32(config.STEER_LIMIT)
        if self.control_speed:
            self.action_space = spaces.Box(np.array([-lim, 0.0], np.float32),
                                           np.array([lim, MAX_SPEED], np.float32), dtype=np.float32)
        else:
            self.action_space = spaces.Box(-lim, lim, (1,), np.float32)
        self.world: World | None = None
        self.observation = None
        self._t_obs = 0.0

    # --- the episode ----------------------------------------------------------------------
    def episode_spec(self, seed: int, options: dict | None) -> RunSpec:
        """The RunSpec of an episode: the base spec with ``seed`` and ``options`` replaced."""
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ConfigError(f"reset options {unknown}: expected some of {', '.join(RESET_OPTIONS)}")
        return dataclasses.replace(self.run_spec, seed=int(seed), **options)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self.world = World(self.episode_spec(seed, options), lenses=self.lenses)
        self.observation = self.world.reset()
        return self._obs(), self._info()

    def step(self, action):
        world = self.world
        if world is None or world.done:
            raise RuntimeError("the episode is over or not started: call reset() first")
        a = np.asarray(action, np.float64).reshape(-1)
        if a.size != self.action_space.shape[0] or not np.all(np.isfinite(a)):
            raise ConfigError(f"action {action!r}: expected {self.action_space.shape[0]} finite "
                              "number(s)")
        steer = float(np.clip(a[0], -config.STEER_LIMIT, config.STEER_LIMIT))
        if self.control_speed:
            world.car.set_speed = float(np.clip(a[1], 0.0, MAX_SPEED))
        latency = time.perf_counter() - self._t_obs if self.run_spec.measured_latency else None
        before = self.observation.state.progress
        self.observation = world.step(steer, latency)
        st = self.observation.state
        reward = (st.progress - before) - self.cte_coef * abs(st.cte) * config.DT
        terminated = world.done and world.ended in ("off_track", "collision")
        truncated = world.done and not terminated
        return self._obs(), float(reward), bool(terminated), bool(truncated), self._info()

    def render(self):
        """The left frame of the current step as RGB (render_mode "rgb_array"), else None."""
        if self.render_mode != "rgb_array" or self.observation is None:
            return None
        frame = self.observation.left
        if frame is None:
            frame = self.world.render("left")
        return np.ascontiguousarray(frame[..., ::-1])

    # --- parts ----------------------------------------------------------------------------
    def _obs(self) -> dict:
        ob = self.observation
        out = {}
        for lens in self.obs_lenses:
            img = getattr(ob, lens)
            if img.shape[:2] != self.obs_hw:
                img = cv2.resize(img, self.obs_hw[::-1], interpolation=cv2.INTER_AREA)
            out[lens] = img
        out["speed"] = np.array([np.clip(ob.state.v, -SPEED_BOUND, SPEED_BOUND)], np.float32)
        self._t_obs = time.perf_counter()
        return out

    def _info(self) -> dict:
        ob, world = self.observation, self.world
        frames = {lens: getattr(ob, lens) for lens in self.lenses}
        return {**dataclasses.asdict(ob.state), "t": ob.t, "k": world.k, "ended": world.ended,
                "off_track": world.off_track, "collisions": world.collisions, "frames": frames}


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point=LineFollowEnv)
