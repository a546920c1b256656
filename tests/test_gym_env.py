"""The Gymnasium environment racecar-il/LineFollow-v0: the env checker, spaces, reset options,
termination, and the same trace as run_closed_loop for the PD."""
from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lib import config
from lib.control import PDController
from lib.errors import ConfigError
from lib.sim import gym_env
from lib.sim.world import RunSpec, run_closed_loop


def _quiet_check(env):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # gymnasium's advice on normalised Box bounds
        check_env(env.unwrapped)


def test_check_env_default_and_options():
    env = gymnasium.make(gym_env.ENV_ID, track="paper", max_time_s=1.0)
    _quiet_check(env)
    space = env.observation_space
    assert space["left"].shape == (config.FRAME_H, config.FRAME_W, 3) and "right" not in space.spaces
    assert env.action_space.shape == (1,) and env.action_space.high[0] == np.float32(config.STEER_LIMIT)
    small = gymnasium.make(gym_env.ENV_ID, track="oval", stereo=True, obs_hw=(90, 160),
                           control_speed=True, max_time_s=0.5)
    _quiet_check(small)
    obs, info = small.reset(seed=1)
    assert obs["left"].shape == obs["right"].shape == (90, 160, 3) and obs["speed"].shape == (1,)
    assert info["frames"]["left"].shape == (config.FRAME_H, config.FRAME_W, 3)
    assert small.action_space.shape == (2,)


def test_reset_options_build_the_run_spec_and_info():
    env = gymnasium.make(gym_env.ENV_ID, track="paper", max_time_s=0.2, render_lenses=("right",))
    _, info = env.reset(seed=5, options={"start": 0.5, "direction": "cw", "speed": 1.2,
                                         "lighting": "varied"})
    spec = env.unwrapped.world.spec
    assert (spec.seed, spec.start, spec.direction, spec.speed, spec.lighting) == (5, 0.5, "cw", 1.2, "varied")
    for key in ("cte", "s", "progress", "x", "yaw", "ended", "frames", "k"):
        assert key in info
    assert set(info["frames"]) == {"left", "right"} and info["ended"] == ""
    with pytest.raises(ConfigError, match="reset options"):
        env.reset(seed=0, options={"laps": 3})
    with pytest.raises(ConfigError, match="obs_hw"):
        gym_env.LineFollowEnv("paper", obs_hw=(0, 10))


def test_pd_through_the_env_is_run_closed_loop():
    spec = RunSpec("paper", speed=1.2, start=0.25, direction="cw", seed=3, max_time_s=4.0,
                   latency_ms=config.PD_LATENCY_MS, actuation_ms=config.ACTUATION_MS)
    env = gymnasium.make(gym_env.ENV_ID, spec=spec)
    pd = PDController()
    obs, info = env.reset(seed=3)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.array([pd.step(obs["left"])]))
        total += reward
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and info["ended"] == "max_time"
    mine = env.unwrapped.world.result().trace
    ref = run_closed_loop(PDController(), spec).trace
    assert all(np.array_equal(mine[k], ref[k]) for k in ref)
    assert steps == len(ref["t"])
    # the reward: progress minus the cross-track penalty of each step's new state (the last
    # step ends the run without physics: its state is the last row again)
    cte = np.abs(ref["cte"])
    penalty = gym_env.CTE_COEF * config.DT * (cte[1:].sum() + cte[-1])
    assert total == pytest.approx(ref["progress"][-1] - penalty, abs=1e-6)


def test_leaving_the_track_terminates():
    env = gymnasium.make(gym_env.ENV_ID, track="paper", speed=1.2, max_time_s=20.0)
    env.reset(seed=0)
    for _ in range(500):
        _, reward, terminated, truncated, info = env.step(np.array([config.STEER_LIMIT]))
        if terminated or truncated:
            break
    assert terminated and not truncated and info["ended"] == "off_track"
    with pytest.raises(RuntimeError):
        env.step(np.array([0.0]))


def test_random_track_spec_and_render():
    env = gym_env.LineFollowEnv("paper", max_time_s=0.1, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (config.FRAME_H, config.FRAME_W, 3)
    np.testing.assert_array_equal(frame[..., ::-1], env.observation.left)
