"""The 25 Hz driving loop: frames -> controller -> delayed command -> 200 Hz car physics.

Timing of control step k (t_k = k * DT): the car's state at t_k is observed and the requested
lenses are rendered from it; the controller's command is published at t_k + latency and takes
effect (the servo's set point changes) at t_k + latency + actuation, from the first physics step
(1/200 s) at or after that moment - a delay line in physics steps
(:func:`delay_substeps`). Before the first command arrives the servo holds 0.
Publications keep their order: a command is never published before the previous one (a PD
processes its frames one after the other).

Frame timing (RunSpec.frame_timing): "uniform" is the exact 40 ms step above. "pd" / "person"
draw each next capture interval from the real run's left-lens intervals (make_rng(seed,
"frame-timing")), rounded to whole 5 ms physics substeps (at least one): t_k is then the physics
time n_sub / 200 s, the stamps follow it, and the right lens is stamped a drawn real stereo
offset after the left one (make_rng(seed, "stereo-offset"); rendered from the same pose - the
offsets are a few ms). With latency_dist "pd" each frame's latency is drawn from the real PD's
latency samples (make_rng(seed, "pd-latency")).
The run ends when ``laps`` laps are done, at the first off-track event or collision (unless
``resets``), or at ``max_time_s``. Off-track: the car's centre beyond the lane border,
|cte| > lane_width / 2. With ``resets`` the car is put back on the red line at the nearest point,
heading along the driving direction at the set speed, the event is counted and the run goes on.

A run is a :class:`lib.sim.spec.RunSpec`; :class:`World` steps it by hand::

    with World(RunSpec(track="oval", speed=1.2), lenses=("left",)) as world:
        obs = world.reset()
        while not world.done:
            obs = world.step(controller(obs))
    result = world.result()

and :func:`run_closed_loop` does exactly that for a controller, with observers
(:mod:`lib.sim.observers`: frame keeping here, bag recording in :mod:`lib.study.recorder`).
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field, fields, replace

import numpy as np

from lib import config
from lib.errors import ConfigError
from lib.progress import tqdm
from lib.sim import car as carmod
from lib.sim.camera import camera_for  # noqa: F401 - also lib.sim.world.camera_for
from lib.sim.car import Car
from lib.sim.lighting import Lighting
from lib.sim.metrics import summarize
from lib.sim.observers import KEEP_FRAME_HW, FrameKeeper  # noqa: F401 - KEEP_FRAME_HW re-exported
from lib.sim.spec import RunSpec, timing_samples

EPOCH_NS = 1_700_000_000 * 1_000_000_000
"""Bag time of the run's t = 0, ns (a fixed epoch, so recordings are reproducible)."""
DT_NS = int(round(config.DT * 1e9))
"""Control period, ns."""
SUB_NS = int(round(1e9 / carmod.PHYSICS_HZ))
"""Physics substep, ns (the grid of the drawn frame intervals)."""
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
    params: dict                  # the run's arguments (RunSpec.params())
    frames: np.ndarray | None = None       # (F, 90, 160, 3) uint8 BGR, every keep_frames steps
    frame_index: np.ndarray | None = None  # (F,) int64: trace row of each kept frame
    ended: str = ""               # "laps" | "off_track" | "collision" | "max_time"
    events: list = field(default_factory=list)  # (t, kind) of every off-track / collision


@dataclass(slots=True)
class TraceRow:
    """One control step of the 25 Hz trace: the state at t_k and the command issued on it."""

    t: float              # s
    x: float              # rear axle, m
    y: float
    yaw: float            # rad
    xc: float             # the car's centre, m
    yc: float
    s: float              # arc length of the centre, m
    cte: float            # m, > 0 left of the driving direction
    heading_error: float  # rad
    progress: float       # m along the driving direction since the start
    steer_cmd: float      # the command issued, rad
    steer: float          # the actual wheel angle, rad
    v: float              # forward speed, m/s
    yaw_rate: float       # rad/s
    slip_front: float     # tyre slip angles, rad
    slip_rear: float
    latency_s: float      # capture to publication of the command, s


TRACE_FIELDS = tuple(f.name for f in fields(TraceRow))
"""The trace's columns (RunResult.trace keys)."""


class Trace:
    """The 25 Hz trace of a run: one :class:`TraceRow` appended per control step."""

    def __init__(self):
        self.rows: list[TraceRow] = []

    def append(self, row: TraceRow) -> None:
        self.rows.append(row)

    def __len__(self) -> int:
        return len(self.rows)

    def arrays(self) -> dict[str, np.ndarray]:
        """{column: (K,) float64 array} (RunResult.trace)."""
        return {n: np.asarray([getattr(r, n) for r in self.rows], np.float64) for n in TRACE_FIELDS}


def wrap_angle(a: float) -> float:
    """``a`` wrapped to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def _check_lenses(lenses: tuple, what: str) -> tuple:
    if not all(lens in LENSES for lens in lenses):
        raise ConfigError(f"{what} {lenses!r}: expected lenses among 'left', 'right'")
    return lenses


class World:
    """The simulated car on its track for one run: ``reset()``, then ``step(command)`` until
    ``done``.

    ``lenses``: what the controller looks through (rendered at every step, with the lenses the
    ``observers`` ask for); ``camera``: a prebuilt StereoCamera of the track (default: the cached
    :func:`camera_for`). After ``reset()``: ``state`` (CarState), ``car``, ``k`` (the control
    step), ``trace`` (:class:`Trace`), ``events``; ``done`` and ``ended`` ("laps" | "off_track" |
    "collision" | "max_time") once the run is over; ``t`` and ``stamp_ns`` (capture time of the
    current frames, s and bag ns) and ``lens_stamps`` {lens: bag ns} (the right lens offset by a
    drawn stereo offset under drawn frame timing).
    """

    def __init__(self, spec: RunSpec, lenses=LENSES, observers=(), camera=None):
        self.spec, self.track = spec, spec.track
        self.observers = tuple(observers)
        wanted = set(_check_lenses(tuple(lenses), "lenses"))
        for o in self.observers:
            wanted |= set(_check_lenses(tuple(o.lenses), f"{type(o).__name__}.lenses"))
        self.lenses = tuple(lens for lens in LENSES if lens in wanted)
        self.sign = spec.sign
        self.uniform = spec.frame_timing == "uniform"
        self._timing = None if self.uniform else timing_samples(spec.frame_timing)
        self._lat_draw = timing_samples("pd")["latency"] if spec.latency_dist == "pd" else None
        self._limit_sub = int(math.floor(spec.time_limit_s * carmod.PHYSICS_HZ + 1e-6))
        if self.uniform:
            self.n_max = int(math.floor(spec.time_limit_s / config.DT + 1e-9)) + 1
        else:
            shortest = max(1, int(round(self._timing["intervals"].min() * carmod.PHYSICS_HZ)))
            self.n_max = self._limit_sub // shortest + 1
        """Control steps of a run that lasts until its time limit (drawn timing: at most)."""
        self._lat_s, self._act_s = spec.latency_ms / 1000.0, spec.actuation_ms / 1000.0
        self._lap_goal = spec.laps * self.track.length     # progress that ends the run, m
        self._half_lane = self.track.lane_width / 2
        self.camera, self.lighting, self._noise = camera, None, None
        if self.lenses or any(o.needs_camera for o in self.observers):
            self._vision()
        self.car, self.state, self.obs = None, None, None
        self.done, self.ended = False, ""

    def _vision(self):
        """The camera, the run's Lighting and one noise stream per lens and for kept frames:
        recording both lenses or keeping frames never shifts what the controller's lens sees."""
        if self._noise is None:
            spec = self.spec
            self.camera = self.camera or camera_for(self.track)
            self.lighting = (Lighting.sample(config.make_rng(spec.seed, "lighting"))
                             if spec.lighting == "varied" else Lighting.constant())
            self._noise = {lens: config.make_rng(spec.seed, "frame-noise", lens)
                           for lens in (*LENSES, "kept")}
        return self.camera, self.lighting, self._noise

    def render(self, lens: str = "left", stream: str | None = None) -> np.ndarray:
        """The ``lens`` view of the car's current pose, noise from ``stream`` (default: the lens's),
        motion-blurred at the car's speed."""
        cam, light, noise = self._vision()
        st = self.state
        return cam.render(st.x, st.y, st.yaw, lens=lens, lighting=light, rng=noise[stream or lens],
                          speed=abs(st.v))

    # --- the run --------------------------------------------------------------------------
    def reset(self) -> Observation:
        """Place the car at the spec's start; tell the observers; return the first Observation.
        Every reset starts the noise streams anew: the same world runs the same run again."""
        spec, tr = self.spec, self.track
        if self._noise is not None:
            self._noise = None
            self._vision()
        self.car, self.progress, self.s_prev = None, 0.0, 0.0
        self._place(spec.start * tr.length, spec.lateral, spec.heading)
        self.s_prev = tr.project(*self.car.centre())[0]
        for x, y, r in spec.obstacles:
            self.car.add_obstacle(x, y, r)
        self.k, self.n_sub, self.pending, self._pub_ns, self._right_ns = 0, 0, deque(), None, 0
        self._rngs = {key: config.make_rng(spec.seed, key)
                      for key in ("frame-timing", "stereo-offset", "pd-latency")}
        self.trace, self.events = Trace(), []
        self.off_track = self.collisions = self._collisions_seen = 0
        self.done, self.ended, self._stop = False, "", False
        for o in self.observers:
            o.start(self)
        return self._observe()

    def step(self, command: float, latency_s: float | None = None) -> Observation:
        """Issue ``command`` (steering, rad) on the current frames, published ``latency_s``
        (default: the spec's latency) after their capture; run the physics to the next control
        step and return its Observation. When this ends the run (``done``), the physics stops
        and the current Observation is returned again."""
        if self.done or self.state is None:
            raise RuntimeError("the run is over or not started: call reset() first")
        st, k, car, spec = self.state, self.k, self.car, self.spec
        t, stamp = self.t, self.stamp_ns
        cmd = float(command)
        if not math.isfinite(cmd):
            raise ConfigError(f"controller returned a non-finite steering angle {cmd} at t={t:.2f} s")
        if latency_s is not None:
            lat = latency_s
        else:
            lat = self._lat_s if self._lat_draw is None else self._latency()
        pub_ns = stamp + int(round(lat * 1e9))
        if self._pub_ns is not None and pub_ns < self._pub_ns:
            pub_ns = self._pub_ns               # published in order: waits for the previous one
            lat = (pub_ns - stamp) / 1e9
        self._pub_ns = pub_ns
        due = self.n_sub + delay_substeps(lat + self._act_s)
        if self.pending and due < self.pending[-1][0]:
            due = self.pending[-1][0]           # commands never overtake each other
        self.pending.append((due, cmd))
        cx, cy = car.centre()
        self.trace.append(TraceRow(t, st.x, st.y, st.yaw, cx, cy, st.s, st.cte, st.heading_error,
                                   st.progress, cmd, st.steer, st.v, st.yaw_rate, car.slip_front,
                                   car.slip_rear, lat))
        for o in self.observers:
            o.on_command(stamp, cmd, lat, st, car)
        # --- end of run? ---
        if st.progress >= self._lap_goal:
            return self._end("laps")
        bad = None
        if abs(st.cte) > self._half_lane:
            self.off_track += 1
            bad = "off_track"
        elif car.collisions > self._collisions_seen:
            self.collisions += 1
            self._collisions_seen = car.collisions
            bad = "collision"
        if bad:
            self.events.append((t, bad))
            if not spec.resets:
                return self._end(bad)
            self._place(st.s + (0.0 if bad == "off_track" else self.sign * carmod.LENGTH))
            self.s_prev = self.track.project(*car.centre())[0]
            self._collisions_seen = car.collisions
        n_steps = carmod.SUBSTEPS if self.uniform else self._interval_substeps()
        if self._stop or ((k == self.n_max - 1) if self.uniform
                          else (self.n_sub + n_steps > self._limit_sub)):
            return self._end("max_time")
        # --- physics until t_{k+1} ---
        pending, n_sub = self.pending, self.n_sub
        for _ in range(n_steps):
            while pending and pending[0][0] <= n_sub:
                car.command(pending.popleft()[1])
            car.step()
            n_sub += 1
        self.n_sub = n_sub
        self.k += 1
        return self._observe()

    def stop(self) -> None:
        """End the run at the next ``step``: it issues its command, then ends as at the time
        limit ("max_time"), rendering no further frame (a recording of an exact frame count)."""
        self._stop = True

    def close(self) -> None:
        """The run ended normally: close every observer (a recorder finishes its bag)."""
        for o in self.observers:
            o.close()

    def abort(self) -> None:
        """The run failed: abort every observer (a recorder drops its bag); never raises."""
        for o in self.observers:
            try:
                o.abort()
            except Exception:       # the run's own error matters more
                pass

    def __enter__(self) -> "World":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """``with World(...) as world:`` closes the observers, or aborts them on any exception
        (KeyboardInterrupt included)."""
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def result(self, wall_time_s: float = math.nan, keeper: FrameKeeper | None = None) -> RunResult:
        """The run so far as a RunResult (frames from ``keeper``)."""
        trace = self.trace.arrays()
        summary = summarize(trace, self.track.length, self.off_track, self.collisions, wall_time_s)
        frames, index = keeper.arrays() if keeper is not None else (None, None)
        return RunResult(summary, trace, self.track, self.spec.params(), frames, index,
                         self.ended, list(self.events))

    @property
    def lens_stamps(self) -> dict:
        """{lens: bag ns} of the current frames (the right lens offset under drawn timing)."""
        return {"left": self.stamp_ns, "right": self.stamp_ns + self._right_ns}

    # --- parts ----------------------------------------------------------------------------
    def _latency(self) -> float:
        """This frame's capture-to-publication latency, s (fixed, or a draw of the real PD's)."""
        if self._lat_draw is None:
            return self._lat_s
        return float(self._rngs["pd-latency"].choice(self._lat_draw))

    def _interval_substeps(self) -> int:
        """The next capture interval drawn from the real run's, in whole physics substeps."""
        dt = float(self._rngs["frame-timing"].choice(self._timing["intervals"]))
        return max(1, int(round(dt * carmod.PHYSICS_HZ)))

    def _end(self, kind: str) -> Observation:
        self.done, self.ended = True, kind
        return self.obs

    def _place(self, s: float, lateral: float = 0.0, heading: float = 0.0) -> None:
        """Put the car's centre at arc length s, ``lateral`` m left of the driving direction."""
        tr = self.track
        px, py = tr.point(s % tr.length)
        h = tr.heading(s % tr.length) + (0.0 if self.sign > 0 else math.pi)
        cx, cy = px - math.sin(h) * lateral, py + math.cos(h) * lateral
        yaw = h + heading
        x, y = cx - carmod.B_REAR * math.cos(yaw), cy - carmod.B_REAR * math.sin(yaw)
        if self.car is None:
            self.car = Car(x, y, yaw, self.spec.speed)
        else:
            self.car.place(x, y, yaw, self.spec.speed)

    def _observe(self) -> Observation:
        """The state at control step k (progress since the last call), its frames, the observers."""
        tr, car, sign = self.track, self.car, self.sign
        cx, cy = car.centre()
        s, offset = tr.project(cx, cy, hint=self.s_prev)
        ds = (s - self.s_prev + tr.length / 2) % tr.length - tr.length / 2
        self.progress += sign * ds
        self.s_prev = s
        x, y, yaw = car.pose()
        u, _, r = car.velocity_body()
        h = tr.heading(s) + (0.0 if sign > 0 else math.pi)
        st = self.state = CarState(x, y, yaw, u, s, sign * offset, wrap_angle(yaw - h), sign,
                                   car.steer, r, self.progress)
        images = {lens: self.render(lens) for lens in self.lenses}
        if self.uniform:
            self.t, stamp = self.k * config.DT, EPOCH_NS + self.k * DT_NS
        else:
            self.t, stamp = self.n_sub / carmod.PHYSICS_HZ, EPOCH_NS + self.n_sub * SUB_NS
            off = float(self._rngs["stereo-offset"].choice(self._timing["stereo_offsets"]))
            self._right_ns = int(round(off * 1e9))
        self.stamp_ns = stamp
        for o in self.observers:
            o.on_frame(self.k, stamp, images, st)
        self.obs = Observation(self.t, images.get("left"), images.get("right"), st)
        return self.obs


def delay_substeps(delay_s: float) -> int:
    """Physics steps from a capture until a command ``delay_s`` later acts: the first step at or
    after that moment (ceil, with 1e-6 of a step as float slack: 50 ms is exactly 10 steps)."""
    return math.ceil(delay_s * carmod.PHYSICS_HZ - 1e-6)


def run_closed_loop(controller, spec=None, *, observers=(), keep_frames: int = 0,
                    progress: bool = False, camera=None, **fields) -> RunResult:
    """Drive ``controller`` (obs -> steering rad) through one run and measure it.

    ``spec``: a :class:`RunSpec`, or its track (name, path or Track) with the other RunSpec
    fields as keywords (``run_closed_loop(c, "oval", speed=1.2, laps=3)``; keywords given with
    a RunSpec replace its fields). The controller's ``cameras`` attribute (default both) names
    the lenses it looks through; its ``reset()``, if any, is called first. ``observers``
    (:mod:`lib.sim.observers`) see every frame and command, e.g. a
    :class:`lib.study.recorder.BagRecorder`; each is closed at the end, or aborted if the run
    raises (KeyboardInterrupt included). ``keep_frames``: keep every n-th left frame,
    downsampled to 160x90, in RunResult.frames (0 = none); ``camera``: a prebuilt StereoCamera.
    """
    if "record" in fields:
        raise TypeError("run_closed_loop(record=...) moved to an observer: "
                        "observers=[lib.study.recorder.BagRecorder(path, fmt, compressed)]")
    if isinstance(spec, RunSpec):
        spec = replace(spec, **fields) if fields else spec
    else:
        spec = RunSpec(**fields) if spec is None else RunSpec(spec, **fields)
    lenses = _check_lenses(tuple(getattr(controller, "cameras", LENSES)), "controller.cameras")
    keeper = FrameKeeper(keep_frames) if keep_frames != 0 else None
    world = World(spec, lenses, (*observers, *([keeper] if keeper else [])), camera)
    if callable(getattr(controller, "reset", None)):
        controller.reset()
    bar = tqdm(total=world.n_max, desc="drive", disable=not progress, leave=False)
    with world, bar:                # observers closed at the end, aborted on any exception
        wall0 = time.perf_counter()
        obs = world.reset()
        while not world.done:
            c0 = time.perf_counter()
            cmd = controller(obs)
            lat = time.perf_counter() - c0 if spec.measured_latency else None
            obs = world.step(cmd, lat)
            bar.update()
        wall = time.perf_counter() - wall0
    return world.result(wall, keeper)
