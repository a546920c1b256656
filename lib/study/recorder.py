"""Recording a simulated run as a bag: :class:`BagRecorder`, an observer of lib.sim.world.

What it writes, per control step k (capture stamp t_k: EPOCH_NS + k * DT_NS under uniform frame
timing, the drawn capture time otherwise): both lenses' images as captured (each stamped with
the world's ``lens_stamps`` when ``stereo_offsets``: the right lens a drawn stereo offset later
under drawn timing; else both t_k),
then the steering command stamped t_k + latency (its publication) with the set speed, then the
odometry of the car at t_k (pose, body velocities). The reader pairs each image with the latest
command stamped at or before it (lib.data.log.pair_latest), as the real recorder did: a command
published after the next capture labels that next image, not its own.
The bag is written atomically by :class:`lib.data.DriveLogWriter`: on any exception
(KeyboardInterrupt and a SIGTERM turned into one included) the writer is aborted and no bag is
left behind.
"""
from __future__ import annotations

from pathlib import Path

from lib.data import DriveLogWriter
from lib.sim.observers import Observer
from lib.sim.world import LENSES


class BagRecorder(Observer):
    """Records a run to the bag ``path`` (``fmt`` "sqlite3" | "mcap" | "ros1"; ``compressed``:
    JPEG CompressedImage frames). One recorder records one run."""

    lenses = LENSES

    def __init__(self, path, fmt: str = "sqlite3", compressed: bool = False,
                 stereo_offsets: bool = False):
        """``stereo_offsets``: stamp each lens with the world's ``lens_stamps`` (under drawn
        frame timing the right lens a real stereo offset after the left); off: both lenses
        carry the capture stamp, so both are paired alike and a set has as many of each."""
        self.path, self.fmt, self.compressed = Path(path), fmt, compressed
        self.stereo_offsets = stereo_offsets
        self.writer = self.world = None
        self.speed = 0.0

    def start(self, world) -> None:
        if self.writer is not None:
            raise RuntimeError(f"{self.path}: a BagRecorder records one run")
        self.speed, self.world = world.spec.speed, world
        self.writer = DriveLogWriter(self.path, fmt=self.fmt, compressed=self.compressed)

    def on_frame(self, k: int, stamp_ns: int, images: dict, state) -> None:
        stamps = (getattr(self.world, "lens_stamps", None) or {}) if self.stereo_offsets else {}
        for lens in LENSES:
            self.writer.write_image(lens, stamps.get(lens, stamp_ns), images[lens])

    def on_command(self, stamp_ns: int, cmd: float, latency_s: float, state, car) -> None:
        w = self.writer
        w.write_steering(stamp_ns + int(round(latency_s * 1e9)), cmd, self.speed)
        u, v, r = car.velocity_body()
        w.write_odom(stamp_ns, state.x, state.y, state.yaw, u, v, r)

    def close(self) -> Path | None:
        """Finish the bag; return its path (None if the run never started)."""
        if self.writer is None:
            return None
        try:
            return self.writer.close()
        except BaseException:
            self.writer.abort()
            raise

    def abort(self) -> None:
        """Drop the half-written bag."""
        if self.writer is not None:
            self.writer.abort()
