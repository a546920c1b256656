"""Random valid tracks, seeded: an ellipse with a Fourier perturbation of its radius.

A candidate centerline is an ellipse of semi-axes ``a`` x ``b`` (m) whose radius is multiplied by
``1 + sum_k c_k cos(k theta + phi_k)`` for the harmonics k = 2..``harmonics`` (``|c_k| <=
bumpiness / k``, random phases), sampled at ``n_points`` control points and handed to
:class:`lib.sim.track.Track`, whose validator refuses a curvature radius under MIN_RADIUS
(1.0 m), a self-crossing curve, lanes that overlap or whose edges cross themselves, and a floor
texture over the memory budget. A refused candidate is drawn again from the next keyed stream
``make_rng(seed, "trackgen", attempt)``, up to :data:`MAX_ATTEMPTS` times, so
``random_track(seed)`` is the same track in every process and different seeds give different
tracks.

Limits of the generator (beyond the validator's): semi-axes within :data:`AXIS_RANGE` (tracks
14-21 m long, typically 5-8 m across and at most ~11 m, like the paper's 7.8 x 3.8 m track:
floor textures well within budget),
lane widths within :data:`LANE_RANGE` (the built-ins' 0.9-1.0 m), the default bumpiness 0.25.
"""
from __future__ import annotations

import math

import numpy as np

from lib import config
from lib.errors import ConfigError, TrackError
from lib.sim.track import Track, load_track

AXIS_RANGE = (2.2, 4.2)
"""Range of the ellipse's semi-axes, m."""
LANE_RANGE = (0.8, 1.0)
"""Range of the lane width, m."""
MAX_ATTEMPTS = 200
"""Candidates drawn before giving up (a TrackError)."""


def _candidate(rng: np.random.Generator, n_points: int, harmonics: int, bumpiness: float,
               lane_range: tuple) -> tuple[np.ndarray, float]:
    """(control points (n, 2) m, lane width m) of one candidate."""
    a = rng.uniform(*AXIS_RANGE)
    b = rng.uniform(AXIS_RANGE[0], a)
    theta = np.linspace(0.0, 2 * math.pi, n_points, endpoint=False)
    r = np.ones_like(theta)
    for k in range(2, harmonics + 1):
        r += rng.uniform(-bumpiness / k, bumpiness / k) * np.cos(k * theta + rng.uniform(0, 2 * math.pi))
    rot = rng.uniform(0.0, math.pi)
    x, y = a * r * np.cos(theta), b * r * np.sin(theta)
    c, s = math.cos(rot), math.sin(rot)
    pts = np.stack([c * x - s * y, s * x + c * y], axis=1)
    return np.round(pts, 4), float(round(rng.uniform(*lane_range), 3))


def random_track(seed: int, *, n_points: int = 14, harmonics: int = 4, bumpiness: float = 0.25,
                 lane_range: tuple = LANE_RANGE, name: str | None = None) -> Track:
    """A random valid :class:`Track` for ``seed`` (the same for the same arguments), counter-
    clockwise, named ``random-<seed>`` unless ``name``; TrackError after MAX_ATTEMPTS refusals."""
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        raise ConfigError(f"random_track seed {seed!r}: must be an integer >= 0")
    if not (6 <= n_points <= 64 and 1 <= harmonics <= 8 and 0 <= bumpiness < 0.6):
        raise ConfigError("random_track: need 6 <= n_points <= 64, 1 <= harmonics <= 8, "
                          "0 <= bumpiness < 0.6")
    lo, hi = lane_range
    if not LANE_RANGE[0] / 2 <= lo <= hi <= 2 * LANE_RANGE[1]:
        raise ConfigError(f"random_track lane_range {lane_range!r}: expected 0.4 <= lo <= hi <= 2 m")
    name = name or f"random-{int(seed)}"
    last = None
    for attempt in range(MAX_ATTEMPTS):
        rng = config.make_rng(int(seed), "trackgen", attempt)
        pts, lane = _candidate(rng, n_points, harmonics, bumpiness, (lo, hi))
        try:
            return Track(pts, name=name, lane_width=lane, source=f"{name} (attempt {attempt})")
        except TrackError as exc:
            last = exc
    raise TrackError(f"{name}: no valid track in {MAX_ATTEMPTS} attempts (last: {last})")


def random_tracks(n: int, seed: int, **kwargs) -> list[Track]:
    """``n`` random valid tracks: ``random_track`` of the seeds derived from ``seed`` (keyed, so
    track i is the same whatever ``n``), named ``random-<seed>-<i>``."""
    if not (isinstance(n, (int, np.integer)) and 0 <= n <= 1000):
        raise ConfigError(f"random_tracks n {n!r}: must be an integer in 0..1000")
    seeds = [int(config.make_rng(int(seed), "trackgen-set", i).integers(0, 2**31)) for i in range(n)]
    return [random_track(s, name=f"random-{int(seed)}-{i}", **kwargs) for i, s in enumerate(seeds)]


def resolve_track(track) -> Track:
    """A Track from a Track, a built-in name, a track file path or ``"random:SEED"``."""
    spec = track_spec(track) if isinstance(track, str) else track
    return spec if isinstance(spec, Track) else load_track(spec)


def track_spec(text: str) -> Track | str:
    """``"random:SEED"`` -> that random track; any other text unchanged (a name or a path)."""
    if isinstance(text, str) and text.startswith("random:"):
        try:
            seed = int(text[len("random:"):])
        except ValueError:
            raise ConfigError(f"track {text!r}: expected random:SEED with an integer seed") from None
        return random_track(seed)
    return text
