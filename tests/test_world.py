"""The 25 Hz loop: laps on every track, starts, latency, off-track and resets, determinism, bags, plots."""
from __future__ import annotations

import dataclasses
import math
import time

import matplotlib

matplotlib.use("Agg")
import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError
from lib.sim import metrics
from lib.sim.track import BUILTIN_TRACKS, load_track
from lib import data
from lib.control.pursuit import pure_pursuit
from lib.sim import camera as simcam
from lib.sim.observers import FrameKeeper, Observer
from lib.sim.spec import RunSpec
from lib.sim.world import DT_NS, EPOCH_NS, TRACE_FIELDS, World, run_closed_loop
from lib.study.recorder import BagRecorder


@pytest.mark.parametrize("name", sorted(BUILTIN_TRACKS))
def test_pure_pursuit_completes_laps_everywhere(name):
    track = load_track(name)
    for direction in ("ccw", "cw"):
        for speed in config.SPEEDS:
            r = run_closed_loop(pure_pursuit(track), track, speed=speed, laps=3, start=0.25,
                                direction=direction)
            s = r.summary
            assert r.ended == "laps", (direction, speed, s)
            assert s["laps_completed"] == 3 and s["off_track"] == 0
            assert s["max_abs_cte_m"] < track.lane_width / 4
            nominal = track.length / speed
            assert all(0.9 * nominal < t < 1.1 * nominal for t in s["lap_times_s"])
            assert s["autonomy_pct"] == 100.0
            assert r.trace["v"][-1] == pytest.approx(speed, rel=0.05)


def test_start_pose_and_direction():
    track = load_track("paper")
    for direction in ("ccw", "cw"):
        r = run_closed_loop(pure_pursuit(track), track, start=0.25, direction=direction,
                            lateral=0.2, heading=0.1, max_time_s=2.0)
        tr = r.trace
        assert tr["s"][0] == pytest.approx(0.25 * track.length, abs=0.02)
        assert tr["cte"][0] == pytest.approx(0.2, abs=1e-3)
        assert tr["heading_error"][0] == pytest.approx(0.1, abs=1e-3)
        assert tr["progress"][-1] > 0.9 * config.SPEED_LOW * 2.0       # moving forwards
        assert abs(tr["cte"][-1]) < 0.15                                # pulled back to the line
        ds = np.diff(np.unwrap(tr["s"] / track.length * 2 * np.pi))
        sign = np.sign(ds.mean())
        ccw_along_s = track.orientation > 0
        assert sign == (1 if (direction == "ccw") == ccw_along_s else -1)


def step_controller(obs):
    """Open loop: 0 until t = 0.4 s, then 0.2 rad (renders nothing)."""
    return 0.2 if obs.t >= 0.4 - 1e-9 else 0.0


step_controller.cameras = ()


def test_latency_delays_the_response_by_whole_steps():
    base = run_closed_loop(step_controller, "oval", max_time_s=1.6)
    late = run_closed_loop(step_controller, "oval", max_time_s=1.6, latency_ms=40, actuation_ms=40)
    same = run_closed_loop(step_controller, "oval", max_time_s=1.6, latency_ms=80)
    a, b = base.trace["steer"], late.trace["steer"]
    first = int(np.argmax(a > 0))
    assert first == 11                      # set at t = 0.40 s, visible at the next frame (0.44 s)
    assert int(np.argmax(b > 0)) == first + 2
    np.testing.assert_array_equal(b[2:], a[:-2])          # exactly 80 ms = 2 steps later
    np.testing.assert_array_equal(same.trace["steer"], b)  # latency and actuation add up
    half = run_closed_loop(step_controller, "oval", max_time_s=1.6, latency_ms=20)
    c = half.trace["steer"]                 # 20 ms = 4 physics steps: half a frame behind
    assert int(np.argmax(c > 0)) == first and 0 < c[first] < a[first]


def test_measured_latency():
    def slow(obs):
        time.sleep(0.05)
        return step_controller(obs)

    slow.cameras = ()
    r = run_closed_loop(slow, "oval", max_time_s=0.6, measured_latency=True)
    lat = r.trace["latency_s"]
    assert np.all(lat >= 0.05) and np.all(lat < 0.5)   # > 1 frame: one step later
    base = run_closed_loop(step_controller, "oval", max_time_s=0.6)
    assert int(np.argmax(r.trace["steer"] > 0)) > int(np.argmax(base.trace["steer"] > 0))


def test_off_track_ends_the_run_or_resets():
    hard_left = lambda obs: config.STEER_LIMIT          # noqa: E731 - leaves the lane quickly
    hard_left.cameras = ()
    r = run_closed_loop(hard_left, "oval", start=0.0)
    assert r.ended == "off_track" and r.summary["off_track"] == 1
    assert abs(r.trace["cte"][-1]) > load_track("oval").lane_width / 2
    assert np.all(np.abs(r.trace["cte"][:-1]) <= load_track("oval").lane_width / 2)
    r = run_closed_loop(hard_left, "oval", start=0.0, resets=True, max_time_s=30.0)
    s = r.summary
    assert r.ended == "max_time" and s["off_track"] >= 3
    assert s["sim_time_s"] == pytest.approx(30.0)
    assert s["autonomy_pct"] == pytest.approx(max(0.0, (1 - s["off_track"] * 6.0 / 30.0) * 100))
    assert len(r.events) == s["off_track"]


def test_obstacle_collision_is_counted():
    track = load_track("oval")
    x, y = track.point(0.25 * track.length + 1.5)
    r = run_closed_loop(pure_pursuit(track), track, start=0.25, obstacles=[(x, y, 0.1)])
    assert r.ended == "collision" and r.summary["collisions"] == 1


def test_max_time_default_and_bad_arguments():
    track = load_track("oval")
    frozen = pure_pursuit(track)
    r = run_closed_loop(frozen, track, laps=1, speed=1.2)
    assert r.params["max_time_s"] == pytest.approx(1.6 * track.length / 1.2 + 5.0)
    for kwargs in (dict(speed=0), dict(laps=0), dict(start=1.0), dict(direction="up"),
                   dict(lighting="dark"), dict(latency_ms=-1), dict(lateral=0.6)):
        with pytest.raises(ConfigError):
            run_closed_loop(frozen, track, **kwargs)


def test_metrics():
    t = np.arange(0, 10.0, 1.0)
    p = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 9.0]) * 1.0
    assert metrics.lap_times(t, p, 2.5) == pytest.approx([2.5, 2.5, 2.5])
    sm = metrics.steering_smoothness(np.array([0.0, 0.1, 0.1, 0.0, 1.0]), dt=0.04)
    assert sm["mean_abs_dsteer"] == pytest.approx((0.1 + 0 + 0.1 + 0.34) / 4)
    d2 = np.array([-0.1, -0.1, 0.44])
    assert sm["steer_jerk"] == pytest.approx(math.sqrt((d2 ** 2).mean()) / 0.04 ** 2)
    assert metrics.autonomy_pct(2, 120.0) == pytest.approx(90.0)
    c = metrics.cte_stats(np.array([0.1, -0.2, 0.2]))
    assert c["mean_abs_cte_m"] == pytest.approx(0.5 / 3)
    assert c["rms_cte_m"] == pytest.approx(math.sqrt(0.09 / 3))
    assert c["max_abs_cte_m"] == pytest.approx(0.2)


# ---- with the camera -------------------------------------------------------------------------
@pytest.fixture
def camera():
    """lib.sim.camera, for the tests that render."""
    return simcam


def frame_controller(track):
    """Pure pursuit plus a small term from the left frame's brightness (lighting matters)."""
    pp = pure_pursuit(track)

    def control(obs):
        return pp(obs) + 0.05 * (float(obs.left[200:, ::8].mean()) / 255.0 - 0.5)

    control.cameras = ("left",)
    return control


def test_same_seed_same_run_bit_for_bit(camera):
    track = load_track("oval")
    runs = [run_closed_loop(frame_controller(track), track, lighting="varied", seed=seed,
                            max_time_s=1.0, keep_frames=5) for seed in (3, 3, 4)]
    for key in runs[0].trace:
        np.testing.assert_array_equal(runs[0].trace[key], runs[1].trace[key])
    np.testing.assert_array_equal(runs[0].frames, runs[1].frames)
    assert not np.array_equal(runs[0].frames, runs[2].frames)          # other lighting
    assert not np.array_equal(runs[0].trace["steer_cmd"], runs[2].trace["steer_cmd"])
    assert runs[0].frames.shape == (len(runs[0].trace["t"][::5]), 90, 160, 3)


class Recorder:
    """Pure pursuit that keeps every frame it is given (both lenses)."""

    cameras = ("left", "right")

    def __init__(self, track):
        self.pp, self.left, self.right = pure_pursuit(track), [], []

    def __call__(self, obs):
        self.left.append(obs.left.copy())
        self.right.append(obs.right.copy())
        return self.pp(obs)


@pytest.mark.parametrize("fmt,latency", [("sqlite3", 0.0), ("mcap", 40.0), ("ros1", 80.0)])
def test_bag_round_trip(tmp_path, fmt, latency, camera):
    track = load_track("oval")
    rec = Recorder(track)
    path = tmp_path / ("run.bag" if fmt == "ros1" else "run")
    r = run_closed_loop(rec, track, max_time_s=0.4, latency_ms=latency, lighting="varied",
                        observers=[BagRecorder(path, fmt)])
    log = data.read_drive_log(path, image_topic=[config.TOPIC_LEFT, config.TOPIC_RIGHT])
    n = len(r.trace["t"])
    cmd = r.trace["steer_cmd"]
    shift = int(round(latency / 1000 / config.DT))       # the command published `latency` later
    for lens, frames in (("left", rec.left), ("right", rec.right)):
        sel = log.camera == lens
        k = (log.stamps_ns[sel] - EPOCH_NS) // DT_NS          # the frame's control step
        np.testing.assert_array_equal(k, np.arange(shift, n))  # frames before a command: unpaired
        np.testing.assert_array_equal(log.images[sel], np.stack(frames)[k])
        np.testing.assert_allclose(log.steering[sel], cmd[k - shift], rtol=0, atol=1e-6)
    assert log.n_unpaired == 2 * shift


def test_plots_and_animation(tmp_path, camera):
    from lib.sim import plots

    track = load_track("oval")
    r = run_closed_loop(frame_controller(track), track, max_time_s=2.0, keep_frames=5)
    fig = plots.plot_map(r)
    assert fig.axes[0].get_xlabel() == "x (m)"
    fig2 = plots.plot_steering(r)
    assert len(fig2.axes[0].lines) == 2
    anim = plots.animate_run(r, max_frames=8, dpi=30)
    html = plots.animation_html(anim)
    assert "<img" in html or "img" in html
    gif = plots.save_gif(anim, tmp_path / "run.gif", fps=5)
    assert gif.read_bytes()[:3] == b"GIF"
    import matplotlib.pyplot as plt
    plt.close("all")


# ---- World, RunSpec, observers -----------------------------------------------------------------
def test_world_stepped_by_hand_equals_run_closed_loop():
    track = load_track("oval")
    spec = RunSpec(track, lighting="varied", seed=5, latency_ms=30, actuation_ms=20,
                   max_time_s=1.2)
    ref = run_closed_loop(frame_controller(track), spec, keep_frames=3)
    control, keeper = frame_controller(track), FrameKeeper(3)
    world = World(spec, lenses=("left",), observers=[keeper])
    obs, n = world.reset(), 0
    while not world.done:
        obs = world.step(control(obs))
        n += 1
    res = world.result(keeper=keeper)
    assert n == len(res.trace["t"]) == world.n_max and world.ended == res.ended == "max_time"
    assert tuple(res.trace) == TRACE_FIELDS
    for key in ref.trace:
        np.testing.assert_array_equal(res.trace[key], ref.trace[key])
    np.testing.assert_array_equal(res.frames, ref.frames)
    np.testing.assert_array_equal(res.frame_index, ref.frame_index)
    assert res.params == ref.params and res.params["max_time_s"] == 1.2
    with pytest.raises(RuntimeError):
        world.step(0.0)                                  # over: reset() first
    obs = world.reset()                                  # a world runs the same run again
    while not world.done:
        obs = world.step(control(obs))
    for key in ref.trace:
        np.testing.assert_array_equal(world.result().trace[key], ref.trace[key])


def test_run_spec_validation_and_replace():
    spec = RunSpec("oval", speed=1.2, laps=2)
    assert spec.track.name == "oval" and spec.laps == 2 and spec.max_time_s is None
    assert spec.time_limit_s == pytest.approx(1.6 * 2 * spec.track.length / 1.2 + 5.0)
    assert RunSpec(spec.track, max_time_s=3.0).time_limit_s == 3.0
    bad = {"speed": [0, -1.0, math.nan, math.inf, "1"], "laps": [0, 1.5, math.nan, math.inf],
           "start": [1.0, -0.1, math.nan], "direction": ["up"], "lighting": ["dark"],
           "latency_ms": [-1, math.nan], "actuation_ms": [-1, math.inf], "lateral": [0.6, math.nan],
           "heading": [math.nan], "max_time_s": [-1.0, math.nan], "seed": [1.5, "a"],
           "obstacles": [[(0.0, 0.0)], [(0.0, 0.0, -1.0)], [(0.0, math.nan, 0.1)]]}
    for name, values in bad.items():
        for v in values:
            with pytest.raises(ConfigError) as err:
                RunSpec("oval", **{name: v})
            assert len(str(err.value).splitlines()) == 1
            key = "latency_ms" if name == "actuation_ms" else name
            assert key.split("_")[0] in str(err.value), (name, v, err.value)
    with pytest.raises(ConfigError):
        dataclasses.replace(spec, speed=-1.0)            # replace() checks again
    with pytest.raises(TypeError, match="BagRecorder"):
        run_closed_loop(step_controller, "oval", record="x")


class Spy(Observer):
    """Logs every call it gets."""

    lenses = ("right",)

    def __init__(self, fail_at=None):
        self.calls, self.fail_at = [], fail_at

    def start(self, world):
        self.calls.append(("start",))

    def on_frame(self, k, stamp_ns, images, state):
        self.calls.append(("frame", k, stamp_ns, tuple(sorted(images))))

    def on_command(self, stamp_ns, cmd, latency_s, state, car):
        self.calls.append(("command", stamp_ns, cmd, latency_s))
        if len(self.calls) == self.fail_at:
            raise KeyboardInterrupt

    def close(self):
        self.calls.append(("close",))

    def abort(self):
        self.calls.append(("abort",))


def test_observers_see_frames_then_commands_and_end_closed_or_aborted(tmp_path):
    track = load_track("oval")
    spy = Spy()
    r = run_closed_loop(step_controller, track, max_time_s=0.2, latency_ms=40, observers=[spy])
    n = len(r.trace["t"])
    expected = [("start",)]
    for k in range(n):
        stamp = EPOCH_NS + k * DT_NS
        expected += [("frame", k, stamp, ("right",)), ("command", stamp, r.trace["steer_cmd"][k], 0.04)]
    assert spy.calls == expected + [("close",)]           # the spy's lens is rendered for it only
    # a run that raises (here Ctrl-C from an observer) aborts every observer, the recorder's bag too
    spy, bag = Spy(fail_at=5), tmp_path / "bag"
    with pytest.raises(KeyboardInterrupt):
        run_closed_loop(step_controller, track, max_time_s=1.0, observers=[BagRecorder(bag), spy])
    assert spy.calls[-1] == ("abort",) and ("close",) not in spy.calls
    assert not bag.exists() and list(tmp_path.iterdir()) == []


def test_recorder_message_order(tmp_path):
    """Per step: both images at capture, the steering at capture + latency, odometry at capture."""
    from rosbags.highlevel import AnyReader
    from lib.data.log import typestore

    track = load_track("oval")
    path = tmp_path / "run"
    r = run_closed_loop(pure_pursuit(track), track, max_time_s=0.2, latency_ms=30,
                        observers=[BagRecorder(path, "mcap")])
    with AnyReader([path], default_typestore=typestore(False)) as reader:
        got = [(c.topic, t) for c, t, _ in reader.messages()]
    assert sorted(got, key=lambda m: m[1]) == got
    cmds = [t for topic, t in got if topic not in (config.TOPIC_LEFT, config.TOPIC_RIGHT)
            and not topic.endswith("odom")]
    odom = [t for topic, t in got if topic.endswith("odom")]
    frames = [t for topic, t in got if topic == config.TOPIC_LEFT]
    assert frames == odom == [EPOCH_NS + k * DT_NS for k in range(len(r.trace["t"]))]
    assert cmds == [f + 30_000_000 for f in frames]


def test_run_spec_limits():
    """Issue 15: every field bounded to what the car and the track allow, one-line errors."""
    from lib.sim import spec as specmod

    track = load_track("oval")
    for kwargs, pattern in ((dict(speed=specmod.MAX_SPEED + 0.01), "at most 3 m/s"),
                            (dict(speed=10 ** 400), "at most 3 m/s"),
                            (dict(heading=math.pi + 0.01), r"\[-pi, pi\]"),
                            (dict(heading=1e300), r"\[-pi, pi\]"),
                            (dict(latency_ms=1000.5), "at most 1000 ms"),
                            (dict(actuation_ms=1e300), "at most 1000 ms"),
                            (dict(laps=specmod.MAX_LAPS + 1), "at most 10000"),
                            (dict(laps=10 ** 5000), "at most 10000"),
                            (dict(laps=1000), "over the 3600 s maximum"),
                            (dict(max_time_s=3600.5), "at most 3600 s"),
                            (dict(obstacles=[(50.0, 50.0, 0.1)] * 1001), "at most 1000")):
        with pytest.raises(ConfigError, match=pattern) as err:
            RunSpec(track, **kwargs)
        assert "\n" not in str(err.value) and len(str(err.value)) < 200
    # the longest allowed: laps bounded by the time limit only when it is the default
    spec = RunSpec(track, laps=specmod.MAX_LAPS, max_time_s=specmod.MAX_RUN_S, speed=3.0,
                   heading=-math.pi, latency_ms=1000, actuation_ms=1000)
    assert World(spec, lenses=()).n_max == 90_001
    with pytest.raises(ConfigError, match="over the 10000 maximum"):   # 90 001 frames kept
        run_closed_loop(step_controller, spec, keep_frames=1)


def test_world_by_hand_as_a_context_manager_closes_or_aborts_the_recorder(tmp_path):
    spec = RunSpec("oval", max_time_s=0.2)
    with World(spec, lenses=(), observers=[BagRecorder(tmp_path / "ok")]) as world:
        obs = world.reset()
        while not world.done:
            obs = world.step(0.0)
    assert (tmp_path / "ok").is_dir()
    with pytest.raises(KeyboardInterrupt):
        with World(spec, lenses=(), observers=[BagRecorder(tmp_path / "bad")]) as world:
            world.reset()
            world.step(0.0)
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok"]
