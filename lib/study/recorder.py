"""Recording a simulated run as a bag: :class:`BagRecorder`, an observer of lib.sim.world.

What it writes, per control step k (stamp t_k = EPOCH_NS + k * DT_NS): both lenses' images as
captured (stamped t_k, before the controller sees them), then the steering command stamped
t_k + latency with the set speed, then the odometry of the car at t_k (pose, body velocities).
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

    def __init__(self, path, fmt: str = "sqlite3", compressed: bool = False):
        self.path, self.fmt, self.compressed = Path(path), fmt, compressed
        self.writer = None
        self.speed = 0.0

    def start(self, world) -> None:
        if self.writer is not None:
            raise RuntimeError(f"{self.path}: a BagRecorder records one run")
        self.speed = world.spec.speed
        self.writer = DriveLogWriter(self.path, fmt=self.fmt, compressed=self.compressed)

    def on_frame(self, k: int, stamp_ns: int, images: dict, state) -> None:
        for lens in LENSES:
            self.writer.write_image(lens, stamp_ns, images[lens])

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
