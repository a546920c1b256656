"""Observers of a run: what a :class:`lib.sim.world.World` tells besides the controller.

An observer sees every rendered frame and every issued command, in the world's order:

- ``start(world)`` once, from ``World.reset()``, before the first frame;
- ``on_frame(k, stamp_ns, images, state)`` at each control step k, when its frames are rendered
  (before the controller sees them): ``images`` {lens: (360, 640, 3) uint8 BGR} as captured,
  ``stamp_ns`` the capture's bag time (``EPOCH_NS + k * DT_NS``), ``state`` the CarState;
- ``on_command(stamp_ns, cmd, latency_s, state, car)`` when the command of that step is issued
  (``stamp_ns`` still the capture's; it is published ``latency_s`` later), ``car`` the
  :class:`lib.sim.car.Car` before the physics of the step;
- ``close()`` when the run ended normally, ``abort()`` when it raised (any exception,
  KeyboardInterrupt included); ``run_closed_loop`` calls one of them on every observer.

``lenses`` names the lenses it needs rendered at every step (a bag recorder: both); the world
renders the union of these and the controller's ``cameras``. ``needs_camera`` asks for the
camera even with no lens (a frame keeper renders its own frames). Observers never change the
run: each render draws on its own noise stream.

This module holds the base class and the frame keeper; the bag recorder lives in the study layer
(:mod:`lib.study.recorder`), since the simulator does not depend on lib.data.
"""
from __future__ import annotations

import math
import numbers

import cv2
import numpy as np

from lib.errors import ConfigError

KEEP_FRAME_HW = (90, 160)
"""(height, width) of the frames kept in RunResult.frames, pixels."""
MAX_KEPT_FRAMES = 10_000
"""Most frames a FrameKeeper keeps in one run (10 000 x 43 kB = 432 MB)."""


class Observer:
    """The observer protocol with no-op defaults (subclass and override what you need)."""

    lenses: tuple = ()
    needs_camera: bool = False

    def start(self, world) -> None:
        """The run starts (``world.reset()``); ``world.spec`` is its RunSpec."""

    def on_frame(self, k: int, stamp_ns: int, images: dict, state) -> None:
        """Frames of control step ``k`` as captured."""

    def on_command(self, stamp_ns: int, cmd: float, latency_s: float, state, car) -> None:
        """The command issued on the frames of ``stamp_ns``."""

    def close(self) -> None:
        """The run ended normally."""

    def abort(self) -> None:
        """The run raised; drop anything half-done."""


class FrameKeeper(Observer):
    """Keeps every ``every``-th left frame, downsampled to 160x90 (RunResult.frames).

    When the controller does not look through the left lens, the frame is rendered from the
    world's own "kept" noise stream, so keeping frames never shifts what the controller sees.
    """

    needs_camera = True

    def __init__(self, every: int):
        if not (isinstance(every, numbers.Real) and not isinstance(every, bool)
                and math.isfinite(every) and int(every) == every and every >= 1):
            raise ConfigError(f"keep_frames {every!r}: must be an integer >= 0")
        self.every = int(every)
        self.world = None
        self.frames: list = []
        self.index: list = []

    def start(self, world) -> None:
        n = -(-world.n_max // self.every)
        if n > MAX_KEPT_FRAMES:
            raise ConfigError(f"keep_frames {self.every}: {n} frames of a {world.n_max}-step run, "
                              f"over the {MAX_KEPT_FRAMES} maximum (keep fewer)")
        self.world, self.frames, self.index = world, [], []

    def on_frame(self, k: int, stamp_ns: int, images: dict, state) -> None:
        if k % self.every:
            return
        img = images.get("left")
        if img is None:
            img = self.world.render("left", stream="kept")
        self.frames.append(cv2.resize(img, KEEP_FRAME_HW[::-1], interpolation=cv2.INTER_AREA))
        self.index.append(k)

    def arrays(self):
        """(frames (F, 90, 160, 3) uint8, trace rows (F,) int64), or (None, None)."""
        if not self.frames:
            return None, None
        return np.stack(self.frames), np.asarray(self.index, np.int64)
