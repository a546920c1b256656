"""What one closed-loop run is: :class:`RunSpec`, its fields and their validation.

Limits (every one refused with a one-line ConfigError naming the field and the limit, by the
library and by ``python -m lib drive`` alike): speed up to :data:`MAX_SPEED` (3 m/s), heading
within +-pi, latency and actuation up to :data:`MAX_DELAY_MS` (1000 ms) each, laps up to
:data:`MAX_LAPS`, and a run's time limit (``max_time_s``, or its default from laps x length /
speed) up to :data:`MAX_RUN_S` (1 hour of simulated time: 90 001 control steps, a trace of a few
tens of MB), at most :data:`MAX_OBSTACLES` obstacles.
"""
from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from lib import config
from lib.errors import ConfigError
from lib.sim.track import Track, load_track

LIGHTINGS = ("constant", "varied")
"""Lighting conditions of a run."""
DIRECTIONS = ("ccw", "cw")
"""Driving directions (geometric)."""
MAX_SPEED = 3.0
"""Highest speed set point, m/s: 2.5x the paper's fast runs; beyond it the car slides off every
bend of the built-in tracks (a_lat = v^2 / r over the tyres' ~6.4 m/s^2 on the 1 m minimum radius)."""
MAX_DELAY_MS = 1000.0
"""Longest latency, and longest actuation delay, ms (25 control steps each)."""
MAX_LAPS = 10_000
"""Most laps of one run (a recording asks for many laps and stops on its time limit)."""
MAX_RUN_S = 3600.0
"""Longest run, s of simulated time: the time limit (max_time_s or its default) may not exceed it."""
MAX_OBSTACLES = 1000
"""Most obstacles of one run."""
FRAME_TIMINGS = ("uniform", "pd", "person")
"""Frame timing of a run: "uniform" = exact 40 ms control steps; "pd" / "person" = each next
capture interval drawn from the real PD / person run's left-lens intervals (calibration
``timing.<kind>.interval_samples_s``), the right lens stamped a drawn stereo offset later."""
LATENCY_DISTS = ("fixed", "pd")
"""Latency of a run: "fixed" = ``latency_ms`` on every frame; "pd" = per frame, drawn from the
calibration's ``pd_latency.samples_s`` (the real PD's capture-to-command lag)."""
CALIBRATION_PATHS = (Path(__file__).with_name("calibration.json"),)
"""Where the timing calibration is read: the committed lib/sim/calibration.json (the file
lib.sim.calib loads; its ``timing`` and ``pd_latency`` sections, written by
lib.study.realstats.calibration_sections from the two training folders)."""


@lru_cache(maxsize=None)
def _calibration() -> dict:
    for path in CALIBRATION_PATHS:
        if path.is_file():
            return json.loads(path.read_text())
    raise ConfigError("no timing calibration: expected lib/sim/calibration.json "
                      "(its timing and pd_latency sections)")


def timing_samples(kind: str) -> dict:
    """Empirical samples of the real runs (s): {"intervals", "stereo_offsets"} of ``kind``
    ("pd" | "person"), and "latency" (the PD's capture-to-command lag)."""
    cal = _calibration()
    t = cal["timing"][kind]
    return {"intervals": np.asarray(t["interval_samples_s"], float),
            "stereo_offsets": np.asarray(t["stereo_offset_samples_s"], float),
            "latency": np.asarray(cal["pd_latency"]["samples_s"], float)}


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _show(v) -> str:
    """``v`` for an error message, at most 40 characters (a 5000-digit int cannot be printed)."""
    try:
        text = repr(v)
    except ValueError:
        text = f"<an int of {v.bit_length()} bits>"
    return text if len(text) <= 40 else text[:37] + "..."


def _is_number(v) -> bool:
    """``v`` is a finite real number (bool excluded)."""
    if not isinstance(v, numbers.Real) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:          # an int too large for a float
        return False


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run; every field is checked on construction (ConfigError naming it).

    ``RunSpec(track="oval", speed=1.2)``; ``dataclasses.replace(spec, seed=3)`` checks again.
    """

    track: Track | str = "paper"
    """The track: a built-in name, a track JSON path or a :class:`Track` (loaded on construction)."""
    speed: float = config.SPEED_LOW
    """Speed set point, m/s, in (0, MAX_SPEED = 3]."""
    laps: int = 1
    """Laps to drive, an integer in [1, MAX_LAPS]: the run ends when they are done."""
    start: float = 0.0
    """Start point of the car's centre, arc-length fraction in [0, 1)."""
    direction: str = "ccw"
    """"ccw" | "cw": the geometric driving direction."""
    lateral: float = 0.0
    """Start offset, m left of the line; inside the lane (|lateral| < lane_width / 2)."""
    heading: float = 0.0
    """Start heading, rad relative to the driving direction, in [-pi, pi]."""
    lighting: str = "constant"
    """"constant" | "varied" (one Lighting per run, from make_rng(seed, "lighting"))."""
    seed: int = 0
    """Seed of the lighting and of the sensor-noise streams."""
    latency_ms: float = 0.0
    """Delay from a frame's capture to the command's publication, ms, in [0, MAX_DELAY_MS]
    (with ``latency_dist="pd"`` the drawn latencies replace it)."""
    latency_dist: str = "fixed"
    """"fixed" | "pd": ``latency_ms`` on every frame, or per frame a draw from the real PD's
    latency samples (calibration ``pd_latency``; :data:`LATENCY_DISTS`)."""
    frame_timing: str = "uniform"
    """"uniform" | "pd" | "person": how the capture intervals are drawn (:data:`FRAME_TIMINGS`)."""
    actuation_ms: float = 0.0
    """Further delay until the servo's set point changes, ms, in [0, MAX_DELAY_MS]."""
    max_time_s: float | None = None
    """Time limit, s of simulated time, in [0, MAX_RUN_S] (0 = one frame); None: 1.6 x laps x
    length / speed + 5 s (see :attr:`time_limit_s`), which must not exceed MAX_RUN_S either."""
    resets: bool = False
    """Put the car back on the line after an off-track event or a collision and go on, instead
    of ending the run."""
    measured_latency: bool = False
    """Use the controller's measured compute time as the latency instead of ``latency_ms``."""
    obstacles: tuple = ()
    """Static circles (x, y, radius), m, the car can collide with (at most MAX_OBSTACLES)."""

    def __post_init__(self):
        track = self.track if isinstance(self.track, Track) else load_track(self.track)
        object.__setattr__(self, "track", track)
        speed, laps = self.speed, self.laps
        _check(_is_number(speed) and 0 < speed <= MAX_SPEED,
               f"speed {_show(speed)}: must be > 0 and at most {MAX_SPEED:g} m/s")
        _check(_is_number(laps) and int(laps) == laps and 1 <= laps <= MAX_LAPS,
               f"laps {_show(laps)}: must be an integer >= 1 and at most {MAX_LAPS}")
        object.__setattr__(self, "laps", int(laps))
        _check(_is_number(self.start) and 0.0 <= self.start < 1.0,
               f"start {_show(self.start)}: must be an arc-length fraction in [0, 1)")
        _check(self.lighting in LIGHTINGS,
               f"lighting {_show(self.lighting)}: expected 'constant' or 'varied'")
        _check(_is_number(self.latency_ms) and _is_number(self.actuation_ms)
               and 0 <= self.latency_ms <= MAX_DELAY_MS and 0 <= self.actuation_ms <= MAX_DELAY_MS,
               f"latency_ms {_show(self.latency_ms)} and actuation_ms {_show(self.actuation_ms)}: "
               f"each must be >= 0 and at most {MAX_DELAY_MS:g} ms")
        _check(_is_number(self.lateral) and abs(self.lateral) < track.lane_width / 2,
               f"lateral {_show(self.lateral)}: must lie inside the lane "
               f"(|lateral| < {track.lane_width / 2:g} m)")
        _check(_is_number(self.heading) and abs(self.heading) <= math.pi,
               f"heading {_show(self.heading)}: must be an angle in [-pi, pi] rad")
        _check(self.frame_timing in FRAME_TIMINGS,
               f"frame_timing {_show(self.frame_timing)}: expected one of {', '.join(FRAME_TIMINGS)}")
        _check(self.latency_dist in LATENCY_DISTS,
               f"latency_dist {_show(self.latency_dist)}: expected one of {', '.join(LATENCY_DISTS)}")
        _check(self.direction in DIRECTIONS,
               f"direction {_show(self.direction)}: expected 'ccw' or 'cw'")
        _check(isinstance(self.seed, numbers.Integral) and not isinstance(self.seed, bool),
               f"seed {_show(self.seed)}: must be an integer")
        if self.max_time_s is not None:
            _check(_is_number(self.max_time_s) and 0 <= self.max_time_s <= MAX_RUN_S,
                   f"max_time_s {_show(self.max_time_s)}: must be >= 0 (0 = one frame) and at most "
                   f"{MAX_RUN_S:g} s")
        else:
            _check(self.time_limit_s <= MAX_RUN_S,
                   f"laps {self.laps}: {self.laps} x {track.length:.1f} m at {speed:g} m/s gives a "
                   f"{self.time_limit_s:.0f} s time limit, over the {MAX_RUN_S:g} s maximum "
                   "(fewer laps, or set max_time_s)")
        try:
            obstacles = tuple(tuple(o) for o in self.obstacles)
        except TypeError:
            obstacles = ((),)
        _check(len(obstacles) <= MAX_OBSTACLES,
               f"obstacles: {len(obstacles)} given, at most {MAX_OBSTACLES}")
        _check(all(len(o) == 3 and all(_is_number(v) for v in o) and o[2] > 0 for o in obstacles),
               "obstacles: expected (x, y, radius) m triples with radius > 0")
        object.__setattr__(self, "obstacles", obstacles)

    @property
    def time_limit_s(self) -> float:
        """``max_time_s``, or its default 1.6 x laps x length / speed + 5 s."""
        if self.max_time_s is not None:
            return self.max_time_s
        return 1.6 * self.laps * self.track.length / self.speed + 5.0

    @property
    def sign(self) -> int:
        """+1 if driving ``direction`` runs towards increasing s on the track, else -1."""
        return int(self.track.orientation) * (1 if self.direction == "ccw" else -1)

    def params(self) -> dict:
        """The run's arguments as a JSON-able dict (RunResult.params)."""
        return dict(track=self.track.name, speed=self.speed, laps=self.laps, start=self.start,
                    direction=self.direction, lateral=self.lateral, heading=self.heading,
                    lighting=self.lighting, seed=self.seed, latency_ms=self.latency_ms,
                    actuation_ms=self.actuation_ms, resets=self.resets,
                    max_time_s=self.time_limit_s, measured_latency=self.measured_latency,
                    **({"frame_timing": self.frame_timing} if self.frame_timing != "uniform" else {}),
                    **({"latency_dist": self.latency_dist} if self.latency_dist != "fixed" else {}))
