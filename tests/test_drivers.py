"""The human-like driver and the controller factory."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from lib import config
from lib.control import CONTROLLER_SPECS, HumanDriver, PDController, make_controller
from lib.errors import ConfigError, RacecarError
from lib.sim.car import SUBSTEPS, Car
from lib.sim.track import BUILTIN_TRACKS, load_track

DIRECTIONS = ("ccw", "cw")


def drive(driver, track, speed: float = config.SPEED_LOW, seconds: float = 30.0,
          reverse: bool = False):
    """Drive on the Car model from s = 0 for ``seconds``: (commands, offsets, s) arrays."""
    yaw = track.heading(0.0) + (math.pi if reverse else 0.0)
    x, y = track.point(0.0)
    car = Car(x, y, yaw, speed)
    cmds, offs, ss = [], [], []
    for k in range(int(round(seconds / config.DT))):
        x, y, yaw = car.pose()
        s, off = track.project(x, y)
        state = SimpleNamespace(x=x, y=y, yaw=yaw, v=car.velocity_body()[0], s=s)
        u = driver(SimpleNamespace(t=k * config.DT, left=None, right=None, state=state))
        car.command(u)
        for _ in range(SUBSTEPS):
            car.step()
        cmds.append(u), offs.append(off), ss.append(s)
    return np.array(cmds), np.array(offs), np.array(ss)


@pytest.fixture(scope="module")
def paper():
    return load_track("paper")


def test_deterministic_for_a_seed_and_reset_replays(paper):
    a = drive(HumanDriver(paper, seed=3), paper, seconds=12)[0]
    b = drive(HumanDriver(paper, seed=3), paper, seconds=12)[0]
    c = drive(HumanDriver(paper, seed=4), paper, seconds=12)[0]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    d = HumanDriver(paper, seed=3)
    drive(d, paper, seconds=5)
    d.reset()
    assert np.array_equal(drive(d, paper, seconds=12)[0], a)
    assert HumanDriver(paper).cameras == ()


def test_saturated(paper):
    d = HumanDriver(paper, noise=0.0)
    x, y = paper.point(0.0)
    h = paper.heading(0.0)
    for side in (1, -1):   # 1 m to one side, facing away from the line
        d.reset()
        st = SimpleNamespace(x=x - side * math.sin(h), y=y + side * math.cos(h),
                             yaw=h + side * 1.2, v=0.6)
        # the person sees it a reaction time late and moves the stick at a limited rate
        us = [d(SimpleNamespace(t=k * config.DT, left=None, right=None, state=st))
              for k in range(25)]
        assert us[0] == 0.0 and us[-1] == -side * config.STEER_LIMIT
    cmds = drive(HumanDriver(paper, noise=1.0), paper, seconds=4)[0]   # wild noise
    assert np.abs(cmds).max() == config.STEER_LIMIT


def test_drifts_off_the_line_and_recovers(paper):
    cmds, offs, _ = drive(HumanDriver(paper, seed=0), paper, seconds=60)
    quiet = drive(HumanDriver(paper, seed=0, noise=0.0, drift=0.0), paper, seconds=60)[1]
    assert np.abs(quiet).max() < 0.08                       # pure pursuit alone hugs the line
    assert np.abs(quiet).max() + 0.08 < np.abs(offs).max() < 0.32   # drifts of 0.10-0.25 m
    assert np.mean(np.abs(offs) < 0.05) > 0.4               # ... and it comes back to the line
    d = HumanDriver(paper)                                  # smooth: the stick's rate limit
    assert np.abs(np.diff(cmds)).max() <= d.rate_limit * config.DT + 1e-9


@pytest.mark.parametrize("reverse", [False, True])
def test_drives_both_directions(paper, reverse):
    _, offs, s = drive(HumanDriver(paper, seed=1), paper, seconds=8, reverse=reverse)
    ds = (np.diff(s) + paper.length / 2) % paper.length - paper.length / 2   # unwrap
    assert (ds.sum() < 0) == reverse and abs(ds.sum()) > 0.8 * 8 * config.SPEED_LOW
    assert np.abs(offs).max() < 0.3


@pytest.mark.parametrize("name", sorted(BUILTIN_TRACKS))
@pytest.mark.parametrize("direction", DIRECTIONS)
@pytest.mark.parametrize("speed", config.SPEEDS)
def test_manual_driver_completes_three_laps(name, direction, speed):
    from lib.sim.world import run_closed_loop
    driver = make_controller("manual", track=name, seed=0, speed=speed)
    res = run_closed_loop(driver, track=name, speed=speed, laps=3, direction=direction, seed=0)
    assert res.summary["laps_completed"] == 3, res.summary
    assert res.summary["off_track"] == 0, res.summary


def test_factory():
    assert isinstance(make_controller("manual", track="paper"), HumanDriver)
    pd = make_controller("pd", lens="right")
    assert isinstance(pd, PDController) and not pd.literal_ts and pd.cameras == ("right",)
    assert make_controller("pd-literal").literal_ts
    with pytest.raises(ConfigError, match="track"):
        make_controller("manual")
    for bad in ("pid", "model:", ""):
        with pytest.raises(ConfigError, match="choose one of") as exc:
            make_controller(bad)
        assert all(spec in str(exc.value) for spec in CONTROLLER_SPECS)


def test_factory_loads_a_model_checkpoint(tmp_path):
    from lib.models.checkpoint import save_checkpoint
    from lib.control.policy import ModelPolicy
    from lib.models import build_model

    model = build_model("cnn_lstm", input_hw=list(config.PILOTNET_HW), seq_len=config.SEQ_LEN)
    path = save_checkpoint(tmp_path / "m.pt", model, model_name="cnn_lstm", model_cfg=model.cfg,
                           preprocess={"input_hw": list(config.PILOTNET_HW), "mean": [0.0] * 3,
                                       "std": [1.0] * 3, "seq_len": config.SEQ_LEN})
    policy = make_controller(f"model:{path}", lens="right")
    assert isinstance(policy, ModelPolicy) and policy.cameras == ("right",)
    with pytest.raises(RacecarError, match="nope.pt"):
        make_controller(f"model:{tmp_path / 'nope.pt'}")
