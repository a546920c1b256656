"""The PD on every camera frame, a recorder keeping fewer: recording a PD set at the camera's rate.

In the calibrated sets (:mod:`lib.study.recording`) the World steps once per recorded frame and
the PD runs on the recorded frames alone. Here, as a candidate model of the real car (the paper:
the ZED "captures 1080p HD video and depth data at 30FPS", while "images are captured at 25 Hz
from the left ZED camera using ROS"):

- :class:`CameraRateWorld` steps at the camera's rate, in whole physics substeps that add up to
  it (:func:`camera_substeps`; 30 FPS: 7, 6, 7 substeps of 5 ms = 100 ms per three frames); the
  PD (left lens) runs on every camera frame, each command published after the spec's latency
  (the real PD's distribution in :func:`record_async_set`);
- :class:`ScheduledRecorder` writes at recording times drawn from the real PD run's left-lens
  intervals (``make_rng(seed, "record-times")``): at each recording time T the latest camera
  frame captured at or before T, both lenses rendered from that frame's pose, stamped T (a
  recorder stamps an image when it takes it, after its capture). A recording time whose latest
  frame is already written is merged into the next one (a camera frame is written once). The
  reader pairs each image with the latest command published at or before its stamp within
  0.1 s, as for every set; an image no command pairs is not written, so a set holds exactly the
  frames asked.

:mod:`lib.study.timing_study` trains and scores on such sets; nothing else uses them.
"""
from __future__ import annotations

import bisect
from pathlib import Path

from lib import config
from lib.errors import ConfigError
from lib.sim import car as carmod
from lib.sim.spec import MAX_RUN_S, RunSpec, timing_samples
from lib.sim.track import load_track
from lib.sim.world import EPOCH_NS, LENSES, SUB_NS, World
from lib.study.experts import expert_spec
from lib.study.grids import build_controller
from lib.study.recorder import BagRecorder
from lib.study.recording import SKEW_NS, RecordSpec

ZED_FPS = 30.0
"""The ZED's capture rate, frames per second (the paper: "captures 1080p HD video and depth data
at 30FPS")."""


def camera_substeps(fps: float = ZED_FPS) -> tuple[int, ...]:
    """Physics substeps of successive camera frames at ``fps``: whole substeps whose running sum
    follows the rate (30 FPS at 200 Hz: (7, 6, 7), 100 ms per three frames).

    >>> camera_substeps(30.0), camera_substeps(50.0)
    ((7, 6, 7), (4,))
    """
    if not 1.0 <= fps <= carmod.PHYSICS_HZ:
        raise ConfigError(f"camera rate {fps!r} FPS: expected 1-{carmod.PHYSICS_HZ:g}")
    per = carmod.PHYSICS_HZ / fps
    for n in range(1, 61):                    # the shortest cycle that closes on whole substeps
        if abs(n * per - round(n * per)) < 1e-6:
            break
    edges = [round(k * per) for k in range(n + 1)]
    return tuple(b - a for a, b in zip(edges, edges[1:]))


def period_substeps(period_ms: float) -> int:
    """A frame period in whole physics substeps (ConfigError unless a multiple of 5 ms in
    5-1000 ms)."""
    n = float(period_ms) * carmod.PHYSICS_HZ / 1000.0
    if not (1 <= round(n) <= carmod.PHYSICS_HZ and abs(n - round(n)) < 1e-9):
        raise ConfigError(f"frame period {period_ms!r} ms: expected a multiple of "
                          f"{1000 / carmod.PHYSICS_HZ:g} ms up to 1000 ms")
    return int(round(n))


class CameraRateWorld(World):
    """A World whose control steps are camera frames at a fixed rate (``substeps`` per frame, in
    turn) instead of drawn recording intervals; the spec's drawn latency and stereo offsets stay."""

    def __init__(self, spec: RunSpec, lenses, observers=(), camera=None,
                 substeps: tuple[int, ...] = camera_substeps()):
        if spec.frame_timing == "uniform":
            raise ConfigError("CameraRateWorld: give a drawn frame_timing ('pd' or 'person')")
        super().__init__(spec, lenses, observers, camera)
        self.substeps, self._frame_i = tuple(int(n) for n in substeps), 0

    def reset(self):
        self._frame_i = 0
        return super().reset()

    def next_capture_ns(self) -> int:
        """Bag time of the next camera frame's capture, ns."""
        return EPOCH_NS + (self.n_sub + self.substeps[self._frame_i % len(self.substeps)]) * SUB_NS

    def _interval_substeps(self) -> int:
        n = self.substeps[self._frame_i % len(self.substeps)]
        self._frame_i += 1
        return n


class ScheduledRecorder(BagRecorder):
    """Writes a bag of the frames a recorder running on its own schedule would keep (see the
    module docstring): ``frames`` paired images at most, both lenses, JPEG when ``compressed``.
    Starting, closing and aborting the bag are :class:`lib.study.recorder.BagRecorder`'s."""

    lenses = ("left",)          # the right lens is rendered only for the frames written

    def __init__(self, path, intervals_s, rng, frames: int, compressed: bool = True):
        super().__init__(path, compressed=compressed)
        self.rng, self.quota = rng, int(frames)
        self.intervals_ns = [int(round(float(d) * 1e9)) for d in intervals_s]
        self.written, self.pubs, self.pending, self.next_ns = 0, [], None, None

    def _draw_ns(self) -> int:
        return self.intervals_ns[int(self.rng.integers(len(self.intervals_ns)))]

    def on_frame(self, k: int, stamp_ns: int, images: dict, state) -> None:
        if self.full:
            return
        if self.next_ns is None:
            self.next_ns = stamp_ns             # the first recording time: the first capture
        nxt = self.world.next_capture_ns()
        if self.next_ns >= nxt:                 # a later frame is the latest at that time
            return
        stamp = max(self.next_ns, stamp_ns)
        self.pending = (stamp, images["left"], self.world.render("right"))
        while self.next_ns < nxt:               # times before the next capture: this frame again
            self.next_ns += self._draw_ns()

    def on_command(self, stamp_ns: int, cmd: float, latency_s: float, state, car) -> None:
        super().on_command(stamp_ns, cmd, latency_s, state, car)   # the command and odometry
        self.pubs.append(stamp_ns + int(round(latency_s * 1e9)))
        w = self.writer
        if self.pending is not None:
            # every command published at or before the image is known now: the next frame is
            # captured after it, and publications keep their order
            stamp, left, right = self.pending
            self.pending = None
            j = bisect.bisect_right(self.pubs, stamp) - 1
            if j >= 0 and stamp - self.pubs[j] <= SKEW_NS and not self.full:
                w.write_image("left", stamp, left)
                w.write_image("right", stamp, right)
                self.written += 1

    @property
    def full(self) -> bool:
        """All ``frames`` images written."""
        return self.written >= self.quota


def _record_runs(spec: RecordSpec, folder: Path, kind: str, record_run, track: str,
                 speed: float) -> list[Path]:
    """Runs of ``spec`` as :func:`lib.study.recording.record_set` drives them (seed + 1 and
    start + 0.37 per further run, constant lighting, the ``kind`` expert's timing) until
    ``spec.frames`` images: ``record_run(controller, run_spec, bag_path, frames_left)`` records
    one and returns the images it wrote."""
    trk = load_track(track)
    folder.mkdir(parents=True, exist_ok=True)
    bags, total, run = [], 0, 0
    while total < spec.frames:
        if run >= 20:
            raise RuntimeError(f"{spec.name}: only {total} of {spec.frames} frames after 20 runs")
        seed = spec.seed + run
        controller = build_controller(spec.controller, trk, seed, speed)
        controller.reset()
        path = folder / f"{spec.name}_{run:02d}"
        rs = RunSpec(trk, speed=speed, laps=10_000, start=(spec.start + 0.37 * run) % 1.0,
                     direction=spec.direction, lighting="constant", seed=seed,
                     max_time_s=min(MAX_RUN_S, (spec.frames - total + 2) * 0.2 + 5.0),
                     **expert_spec(kind))
        total += record_run(controller, rs, path, spec.frames - total)
        bags.append(path)
        run += 1
    return bags


def record_async_set(spec: RecordSpec, folder: Path, fps: float = ZED_FPS, track: str = "paper",
                     speed: float = config.SPEED_LOW) -> list[Path]:
    """Record the PD set ``spec`` with the PD on every camera frame at ``fps``: one bag per run
    under ``folder`` until ``spec.frames`` paired images (runs as in
    :func:`lib.study.recording.record_set`: seed + 1 and start + 0.37 per further run)."""
    if spec.controller != "pd":
        raise ConfigError(f"{spec.name}: the camera-rate recording is for PD sets, not "
                          f"{spec.controller!r}")
    steps = camera_substeps(fps)
    intervals = timing_samples("pd")["intervals"]

    def record_run(controller, rs, path, frames):
        rec = ScheduledRecorder(path, intervals, config.make_rng(rs.seed, "record-times"), frames)
        with CameraRateWorld(rs, ("left",), [rec], substeps=steps) as world:
            obs = world.reset()
            while not world.done:
                if rec.full:
                    world.stop()
                obs = world.step(controller(obs))
        return rec.written
    return _record_runs(spec, folder, "pd", record_run, track, speed)


def record_fixed_period_set(spec: RecordSpec, folder: Path, period_ms: float,
                            track: str = "paper", speed: float = config.SPEED_LOW) -> list[Path]:
    """Record the person-like set ``spec`` with every frame ``period_ms`` after the last (whole
    5 ms substeps; the person timing's latency 0, so every image pairs with its own command),
    both lenses, JPEG, every frame written: the calibrated person sets' recording with exact
    intervals of another length than the ablation's 40 ms."""
    if spec.controller != "manual":
        raise ConfigError(f"{spec.name}: the fixed-period recording is for person-like sets, not "
                          f"{spec.controller!r}")
    n = period_substeps(period_ms)

    def record_run(controller, rs, path, frames):
        written = 0
        with CameraRateWorld(rs, LENSES, [BagRecorder(path, compressed=True)],
                             substeps=(n,)) as world:
            obs = world.reset()
            while not world.done:
                written += 1                    # latency 0: this image pairs with its command
                if written >= frames:
                    world.stop()
                obs = world.step(controller(obs))
        return written
    return _record_runs(spec, folder, "person", record_run, track, speed)


__all__ = ["CameraRateWorld", "ScheduledRecorder", "ZED_FPS", "camera_substeps", "record_async_set",
           "period_substeps", "record_fixed_period_set"]
