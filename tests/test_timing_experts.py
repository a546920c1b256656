"""Issue 12 timing and experts: drawn frame intervals, the PD's latency, the pairing rule on
recorded bags, the person-like driver's reaction delay and rate limit."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from lib import config
from lib.control import HumanDriver, PDController
from lib.data.sources import load_logs
from lib.sim.spec import RunSpec, timing_samples
from lib.sim.world import EPOCH_NS, World, run_closed_loop
from lib.study.experts import paired_labels
from lib.study.recorder import BagRecorder


def _pursuit_run(**kw):
    return run_closed_loop(HumanDriver("paper", seed=1), "paper", laps=100, **kw)


def test_uniform_is_the_default_and_keeps_40_ms_steps():
    r = _pursuit_run(max_time_s=2.0)
    assert np.array_equal(r.trace["t"], np.arange(51) * config.DT)
    assert r.params.get("frame_timing") is None and RunSpec().frame_timing == "uniform"


def test_pd_timing_reproduces_the_real_intervals():
    r = _pursuit_run(max_time_s=60.0, frame_timing="pd", seed=4)
    dt = np.diff(r.trace["t"])
    real = timing_samples("pd")["intervals"]
    assert abs(np.median(dt) - np.median(real)) < 0.004
    assert abs(np.mean(dt > 0.06) - np.mean(real > 0.06)) < 0.05
    assert np.allclose(dt * 200, np.round(dt * 200))         # whole 5 ms substeps
    assert r.trace["t"][-1] <= 60.0 and r.ended == "max_time"
    again = _pursuit_run(max_time_s=60.0, frame_timing="pd", seed=4)
    for key in r.trace:                                      # deterministic for a seed
        np.testing.assert_array_equal(r.trace[key], again.trace[key])
    other = _pursuit_run(max_time_s=60.0, frame_timing="pd", seed=5)
    assert not np.array_equal(np.diff(other.trace["t"]), dt)


def test_pd_latency_is_drawn_and_publications_keep_their_order():
    r = run_closed_loop(PDController(), "paper", laps=100, max_time_s=8.0, frame_timing="pd",
                        latency_dist="pd", actuation_ms=20.0, seed=2)
    lat = r.trace["latency_s"]
    assert len(np.unique(lat)) > 3 and lat.min() > 0
    pub = r.trace["t"] + lat
    assert np.all(np.diff(pub) >= -1e-9)


def test_pairing_a_late_command_labels_the_next_image(tmp_path):
    spec = RunSpec("oval", laps=100, max_time_s=4.0, frame_timing="pd", latency_dist="pd", seed=1)
    with World(spec, ("left",), [BagRecorder(tmp_path / "b", compressed=True)]) as world:
        obs = world.reset()
        pd = PDController()
        while not world.done:
            obs = world.step(pd(obs))
    trace = world.result().trace
    (log,) = load_logs([tmp_path / "b"], camera="left")
    label = {int(s): float(u) for s, u in zip(log.stamps_ns, log.steering)}
    t, cmd, pub = trace["t"], trace["steer_cmd"], trace["t"] + trace["latency_s"]
    stamp = [EPOCH_NS + int(round(x * 1e9)) for x in t]
    pt, pu = paired_labels(trace)
    assert len(label) == len(pt) < len(t) and stamp[0] not in label   # the first: no command yet
    assert [label[EPOCH_NS + int(round(x * 1e9))] for x in pt] == pytest.approx(pu, abs=1e-6)
    n = 0
    for k in range(len(t) - 1):                      # command k published after image k ...
        if pub[k] <= t[k + 1] < pub[k + 1] and t[k + 1] - pub[k] <= 0.1:   # ... before image k + 1
            assert label[stamp[k + 1]] == pytest.approx(cmd[k], abs=1e-6)
            n += 1
    assert n > len(t) // 2
    late = [k for k in range(1, len(t) - 2) if pub[k] > t[k + 1] and stamp[k + 1] in label]
    for k in late:
        assert label[stamp[k + 1]] != pytest.approx(cmd[k], abs=1e-9) or cmd[k] == cmd[k - 1]


def _feed(driver, wanted):
    """Drive HumanDriver._steer with a wanted-steering sequence at 40 ms frames."""
    driver.reset()
    return np.array([driver._steer(k * config.DT, config.DT, w) for k, w in enumerate(wanted)])


def test_person_reaction_time_and_rate_limit():
    d = HumanDriver("paper", reaction_time=0.2, rate_limit=1.0, deadband=0.01, min_hold=0.0)
    wanted = np.r_[np.zeros(10), np.full(40, 0.3)]          # a step at t = 0.40 s
    out = _feed(d, wanted)
    first = int(np.argmax(out > 0))
    assert math.isclose(first * config.DT, 0.40 + 0.2, abs_tol=1e-9)   # seen 0.2 s late
    assert np.abs(np.diff(out)).max() <= 1.0 * config.DT + 1e-12       # at most 1 rad/s
    assert out[-1] == pytest.approx(0.3)


def test_person_holds_the_stick_inside_the_deadband():
    d = HumanDriver("paper", reaction_time=0.0, rate_limit=5.0, deadband=0.05, min_hold=0.2)
    wanted = 0.03 * np.sin(np.arange(100) * 0.3)           # small wobble: inside the dead-band
    assert np.all(_feed(d, wanted) == 0.0)
    out = _feed(d, np.linspace(0, 0.3, 100))               # a ramp: corrections in steps
    held = np.mean(np.diff(out) == 0)
    assert held > 0.4 and out[-1] > 0.2


def test_person_defaults_come_from_the_fitted_file():
    from lib.control.drivers import PERSON_DRIVER_JSON, person_defaults
    assert PERSON_DRIVER_JSON.is_file()
    p = person_defaults()
    d = HumanDriver("paper")
    assert (d.reaction_time, d.rate_limit, d.deadband, d.min_hold, d.gain) == (
        p["reaction_time"], p["rate_limit"], p["deadband"], p["min_hold"], p["gain"])
    assert SimpleNamespace(**p).reaction_time > 0
