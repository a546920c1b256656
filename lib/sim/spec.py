"""What one closed-loop run is: :class:`RunSpec`, its fields and their validation."""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from lib import config
from lib.errors import ConfigError
from lib.sim.track import Track, load_track

LIGHTINGS = ("constant", "varied")
"""Lighting conditions of a run."""
DIRECTIONS = ("ccw", "cw")
"""Driving directions (geometric)."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _is_number(v) -> bool:
    """``v`` is a finite real number (bool excluded)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run; every field is checked on construction (ConfigError naming it).

    ``RunSpec(track="oval", speed=1.2)``; ``dataclasses.replace(spec, seed=3)`` checks again.
    """

    track: Track | str = "paper"
    """The track: a built-in name, a track JSON path or a :class:`Track` (loaded on construction)."""
    speed: float = config.SPEED_LOW
    """Speed set point, m/s, > 0."""
    laps: int = 1
    """Laps to drive, an integer >= 1: the run ends when they are done."""
    start: float = 0.0
    """Start point of the car's centre, arc-length fraction in [0, 1)."""
    direction: str = "ccw"
    """"ccw" | "cw": the geometric driving direction."""
    lateral: float = 0.0
    """Start offset, m left of the line; inside the lane (|lateral| < lane_width / 2)."""
    heading: float = 0.0
    """Start heading, rad relative to the driving direction."""
    lighting: str = "constant"
    """"constant" | "varied" (one Lighting per run, from make_rng(seed, "lighting"))."""
    seed: int = 0
    """Seed of the lighting and of the sensor-noise streams."""
    latency_ms: float = 0.0
    """Delay from a frame's capture to the command's publication, ms, >= 0."""
    actuation_ms: float = 0.0
    """Further delay until the servo's set point changes, ms, >= 0."""
    max_time_s: float | None = None
    """Time limit, s of simulated time, >= 0 (0 = one frame); None: 1.6 x laps x length / speed
    + 5 s (see :attr:`time_limit_s`)."""
    resets: bool = False
    """Put the car back on the line after an off-track event or a collision and go on, instead
    of ending the run."""
    measured_latency: bool = False
    """Use the controller's measured compute time as the latency instead of ``latency_ms``."""
    obstacles: tuple = ()
    """Static circles (x, y, radius), m, the car can collide with."""

    def __post_init__(self):
        track = self.track if isinstance(self.track, Track) else load_track(self.track)
        object.__setattr__(self, "track", track)
        speed, laps = self.speed, self.laps
        _check(_is_number(speed) and speed > 0, f"speed {speed}: must be > 0 m/s")
        _check(_is_number(laps) and int(laps) == laps and laps >= 1,
               f"laps {laps}: must be an integer >= 1")
        object.__setattr__(self, "laps", int(laps))
        _check(_is_number(self.start) and 0.0 <= self.start < 1.0,
               f"start {self.start}: must be an arc-length fraction in [0, 1)")
        _check(self.lighting in LIGHTINGS,
               f"lighting {self.lighting!r}: expected 'constant' or 'varied'")
        _check(_is_number(self.latency_ms) and _is_number(self.actuation_ms)
               and self.latency_ms >= 0 and self.actuation_ms >= 0,
               "latency_ms and actuation_ms must be >= 0")
        _check(_is_number(self.lateral) and abs(self.lateral) < track.lane_width / 2,
               f"lateral {self.lateral}: must lie inside the lane "
               f"(|lateral| < {track.lane_width / 2:g} m)")
        _check(_is_number(self.heading), f"heading {self.heading}: must be a finite angle, rad")
        _check(self.direction in DIRECTIONS,
               f"direction {self.direction!r}: expected 'ccw' or 'cw'")
        _check(isinstance(self.seed, numbers.Integral) and not isinstance(self.seed, bool),
               f"seed {self.seed!r}: must be an integer")
        if self.max_time_s is not None:
            _check(_is_number(self.max_time_s) and self.max_time_s >= 0,
                   f"max_time_s {self.max_time_s}: must be >= 0 (0 = one frame)")
        obstacles = tuple(tuple(o) for o in self.obstacles)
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
                    max_time_s=self.time_limit_s, measured_latency=self.measured_latency)
