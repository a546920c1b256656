"""The 25 Hz driving loop: frames -> controller -> delayed command -> 200 Hz car physics.

Timing of control step k (t_k = k * DT): the car's state at t_k is observed and the requested
lenses are rendered from it; the controller's command is published at t_k + latency and takes
effect (the servo's set point changes) at t_k + latency + actuation, rounded to the physics step
(1/200 s) - a delay line in physics steps. Before the first command arrives the servo holds 0.
The run ends when ``laps`` laps are done, at the first off-track event or collision (unless
``resets``), or at ``max_time_s``. Off-track: the car's centre beyond the lane border,
|cte| > lane_width / 2. With ``resets`` the car is put back on the red line at the nearest point,
heading along the driving direction at the set speed, the event is counted and the run goes on.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from lib.progress import tqdm

from lib import config
from lib.errors import ConfigError
from lib.sim import car as carmod
from lib.sim.car import Car
from lib.sim.metrics import summarize

EPOCH_NS = 1_700_000_000 * 1_000_000_000
"""Bag time of the run's t = 0, ns (a fixed epoch, so recordings are reproducible)."""
DT_NS = int(round(config.DT * 1e9))
"""Control period, ns."""
KEEP_FRAME_HW = (90, 160)
"""(height, width) of the frames kept in RunResult.frames, pixels."""
LENSES = ("left", "right")
"""The ZED's lenses."""


@dataclass
class CarState:
    """The car's privileged state (for experts and metrics)."""

    x: float              # rear axle, m
    y: float              # rear axle, m
    yaw: float            # heading, rad
    v: float              # forward speed, m/s
    s: float              # arc length of the car's centre on the track, m
    cte: float            # cross-track error of the centre, m (> 0: left of the driving direction)
    heading_error: float  # yaw - heading of the driving direction at s, rad, in (-pi, pi]
    direction: int        # +1: driving towards increasing s, -1: towards decreasing s
    steer: float = 0.0    # actual wheel angle, rad
    yaw_rate: float = 0.0 # rad/s
    progress: float = 0.0 # distance driven along the track since the start, m


@dataclass
class Observation:
    """What a controller sees at one control step."""

    t: float                      # s since the start
    left: np.ndarray | None       # (360, 640, 3) uint8 BGR, or None when not rendered
    right: np.ndarray | None
    state: CarState


@dataclass
class RunResult:
    """One closed-loop run: the summary, the 25 Hz trace and (optionally) a few kept frames."""

    summary: dict
    trace: dict                   # (K,) float64 arrays: t, x, y, yaw, xc, yc, s, cte, ...
    track: object                 # the Track driven
    params: dict                  # the run's arguments
    frames: np.ndarray | None = None       # (F, 90, 160, 3) uint8 BGR, every keep_frames steps
    frame_index: np.ndarray | None = None  # (F,) int64: trace row of each kept frame
    ended: str = ""               # "laps" | "off_track" | "collision" | "max_time"
    events: list = field(default_factory=list)  # (t, kind) of every off-track / collision


def wrap_angle(a: float) -> float:
    """``a`` wrapped to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def driving_sign(track, direction: str) -> int:
    """+1 if driving ``direction`` ("ccw" | "cw") runs towards increasing s, else -1."""
    if direction not in ("ccw", "cw"):
        raise ConfigError(f"direction {direction!r}: expected 'ccw' or 'cw'")
    return int(track.orientation) * (1 if direction == "ccw" else -1)


_CAMERAS: dict = {}


def camera_for(track, texture_seed: int = 0):
    """A StereoCamera for ``track``, built once per track geometry (its floor texture is costly)."""
    from lib.sim.camera import StereoCamera

    key = (track.key, texture_seed)
    if key not in _CAMERAS:
        if len(_CAMERAS) >= 4:
            _CAMERAS.pop(next(iter(_CAMERAS)))
        _CAMERAS[key] = StereoCamera(track, seed=texture_seed)
    return _CAMERAS[key]


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


class _Run:
    """The mutable state of one run (the car, the delay line, progress)."""

    def __init__(self, track, sign: int, speed: float):
        self.track, self.sign, self.speed = track, sign, speed
        self.car = None
        self.s_prev = 0.0
        self.progress = 0.0

    def place(self, s: float, lateral: float = 0.0, heading: float = 0.0) -> None:
        """Put the car's centre at arc length s, ``lateral`` m left of the driving direction."""
        tr = self.track
        px, py = tr.point(s % tr.length)
        h = tr.heading(s % tr.length) + (0.0 if self.sign > 0 else math.pi)
        cx, cy = px - math.sin(h) * lateral, py + math.cos(h) * lateral
        yaw = h + heading
        x, y = cx - carmod.B_REAR * math.cos(yaw), cy - carmod.B_REAR * math.sin(yaw)
        if self.car is None:
            self.car = Car(x, y, yaw, self.speed)
        else:
            self.car.place(x, y, yaw, self.speed)

    def observe(self) -> CarState:
        """The car's state now, and the progress since the last call."""
        tr, car = self.track, self.car
        cx, cy = car.centre()
        s, offset = tr.project(cx, cy, hint=self.s_prev)
        ds = (s - self.s_prev + tr.length / 2) % tr.length - tr.length / 2
        self.progress += self.sign * ds
        self.s_prev = s
        x, y, yaw = car.pose()
        u, _, r = car.velocity_body()
        h = tr.heading(s) + (0.0 if self.sign > 0 else math.pi)
        return CarState(x, y, yaw, u, s, self.sign * offset, wrap_angle(yaw - h), self.sign,
                        car.steer, r, self.progress)


def run_closed_loop(controller, track="paper", speed: float = config.SPEED_LOW, laps: int = 1,
                    start: float = 0.0, direction: str = "ccw", lateral: float = 0.0,
                    heading: float = 0.0, lighting: str = "constant", seed: int = 0,
                    latency_ms: float = 0.0, actuation_ms: float = 0.0, record=None,
                    record_fmt: str = "sqlite3", max_time_s: float | None = None,
                    resets: bool = False, progress: bool = False, *,
                    measured_latency: bool = False, keep_frames: int = 0,
                    obstacles=(), record_compressed: bool = False,
                    camera=None) -> RunResult:
    """Drive ``controller`` (obs -> steering rad) around ``track`` and measure the run.

    start: arc-length fraction in [0, 1); direction: "ccw" | "cw" (geometric); lateral: m left of
    the line; heading: rad relative to the driving direction; lighting: "constant" | "varied"
    (one Lighting per run from make_rng(seed, "lighting")); latency_ms / actuation_ms: delays
    (measured_latency=True uses the controller's measured compute time instead of latency_ms);
    record: a bag path (both lenses, steering at capture + latency, odometry at 25 Hz);
    keep_frames: keep every n-th left frame, downsampled to 160x90 (0 = none); obstacles:
    (x, y, radius) static circles, m; camera: a prebuilt StereoCamera for this track.
    """
    from lib.sim.track import Track, load_track

    if not isinstance(track, Track):
        track = load_track(track)
    _check(math.isfinite(speed) and speed > 0, f"speed {speed}: must be > 0 m/s")
    _check(int(laps) == laps and laps >= 1, f"laps {laps}: must be an integer >= 1")
    _check(0.0 <= start < 1.0, f"start {start}: must be an arc-length fraction in [0, 1)")
    _check(lighting in ("constant", "varied"), f"lighting {lighting!r}: expected 'constant' or 'varied'")
    _check(latency_ms >= 0 and actuation_ms >= 0, "latency_ms and actuation_ms must be >= 0")
    _check(int(keep_frames) == keep_frames and keep_frames >= 0, "keep_frames must be an integer >= 0")
    _check(abs(lateral) < track.lane_width / 2, f"lateral {lateral}: must lie inside the lane "
           f"(|lateral| < {track.lane_width / 2:g} m)")
    sign = driving_sign(track, direction)
    laps = int(laps)
    if max_time_s is None:
        max_time_s = 1.6 * laps * track.length / speed + 5.0
    _check(max_time_s >= 0, f"max_time_s {max_time_s}: must be >= 0 (0 = one frame)")
    params = dict(track=track.name, speed=speed, laps=laps, start=start, direction=direction,
                  lateral=lateral, heading=heading, lighting=lighting, seed=seed,
                  latency_ms=latency_ms, actuation_ms=actuation_ms, resets=resets,
                  max_time_s=max_time_s, measured_latency=measured_latency,
                  record=str(record) if record else None)

    lenses = tuple(getattr(controller, "cameras", LENSES))
    _check(all(l in LENSES for l in lenses), f"controller.cameras {lenses!r}: expected lenses "
           "among 'left', 'right'")
    if record:
        lenses = LENSES
    need_camera = bool(lenses) or keep_frames > 0
    cam, light, noise_rng = None, None, None
    if need_camera:
        from lib.sim.camera import Lighting

        cam = camera or camera_for(track)
        light = (Lighting.sample(config.make_rng(seed, "lighting")) if lighting == "varied"
                 else Lighting.constant())
        # one noise stream per lens and one for kept animation frames: recording both lenses or
        # keeping frames never shifts what the controller's lens sees
        noise_rng = {l: config.make_rng(seed, "frame-noise", l) for l in (*LENSES, "kept")}

    run = _Run(track, sign, speed)
    run.place(start * track.length, lateral, heading)
    run.s_prev = track.project(*run.car.centre())[0]
    for x, y, r in obstacles:
        run.car.add_obstacle(x, y, r)
    if callable(getattr(controller, "reset", None)):
        controller.reset()

    writer = None
    if record:
        from lib.data import DriveLogWriter

        writer = DriveLogWriter(Path(record), fmt=record_fmt, compressed=record_compressed)
    n_max = int(math.floor(max_time_s / config.DT + 1e-9)) + 1
    names = ("t", "x", "y", "yaw", "xc", "yc", "s", "cte", "heading_error", "progress",
             "steer_cmd", "steer", "v", "yaw_rate", "slip_front", "slip_rear", "latency_s")
    rows = {k: [] for k in names}
    kept, kept_idx, events = [], [], []
    pending: deque = deque()
    lat_s, act_s = latency_ms / 1000.0, actuation_ms / 1000.0
    half = track.lane_width / 2
    ended, n_sub, collisions_seen, off_track, collisions = "max_time", 0, 0, 0, 0
    car = run.car
    bar = tqdm(total=n_max, desc="drive", disable=not progress, leave=False)
    wall0 = time.perf_counter()
    try:
        for k in range(n_max):
            t = k * config.DT
            st = run.observe()
            imgs = {l: cam.render(st.x, st.y, st.yaw, lens=l, lighting=light, rng=noise_rng[l])
                    for l in lenses}
            if keep_frames and k % keep_frames == 0:
                img = imgs.get("left")
                if img is None:
                    img = cam.render(st.x, st.y, st.yaw, lens="left", lighting=light,
                                     rng=noise_rng["kept"])
                kept.append(cv2.resize(img, KEEP_FRAME_HW[::-1], interpolation=cv2.INTER_AREA))
                kept_idx.append(k)
            if writer is not None:            # frames as captured, before the controller sees them
                stamp = EPOCH_NS + k * DT_NS
                for l in LENSES:
                    writer.write_image(l, stamp, imgs[l])
            obs = Observation(t, imgs.get("left"), imgs.get("right"), st)
            c0 = time.perf_counter()
            cmd = float(controller(obs))
            lat = time.perf_counter() - c0 if measured_latency else lat_s
            if not math.isfinite(cmd):
                raise ConfigError(f"controller returned a non-finite steering angle {cmd} at t={t:.2f} s")
            due = n_sub + int(round((lat + act_s) * carmod.PHYSICS_HZ))
            if pending and due < pending[-1][0]:
                due = pending[-1][0]          # commands never overtake each other
            pending.append((due, cmd))
            cx, cy = car.centre()
            for name, val in zip(names, (t, st.x, st.y, st.yaw, cx, cy, st.s, st.cte,
                                         st.heading_error, st.progress, cmd, st.steer, st.v,
                                         st.yaw_rate, car.slip_front, car.slip_rear, lat)):
                rows[name].append(val)
            if writer is not None:
                writer.write_steering(stamp + int(round(lat * 1e9)), cmd, speed)
                u, v, r = car.velocity_body()
                writer.write_odom(stamp, st.x, st.y, st.yaw, u, v, r)
            bar.update()
            # --- end of run? ---
            if st.progress >= laps * track.length:
                ended = "laps"
                break
            bad = None
            if abs(st.cte) > half:
                off_track += 1
                bad = "off_track"
            elif car.collisions > collisions_seen:
                collisions += 1
                collisions_seen = car.collisions
                bad = "collision"
            if bad:
                events.append((t, bad))
                if not resets:
                    ended = bad
                    break
                run.place(st.s + (0.0 if bad == "off_track" else sign * carmod.LENGTH))
                run.s_prev = track.project(*car.centre())[0]
                collisions_seen = car.collisions
            if k == n_max - 1:
                break
            # --- physics until t_{k+1} ---
            for _ in range(carmod.SUBSTEPS):
                while pending and pending[0][0] <= n_sub:
                    car.command(pending.popleft()[1])
                car.step()
                n_sub += 1
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        bar.close()
    wall = time.perf_counter() - wall0
    if writer is not None:
        writer.close()
    trace = {k: np.asarray(v, np.float64) for k, v in rows.items()}
    summary = summarize(trace, track.length, off_track, collisions, wall)
    return RunResult(summary, trace, track, params,
                     np.stack(kept) if kept else None,
                     np.asarray(kept_idx, np.int64) if kept else None, ended, events)
