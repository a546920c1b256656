"""A human-like driver: pure pursuit on the true centreline, smooth noise, drift-and-recover.

It stands in for the authors' joystick laps ("personal driving data"): it steers from the car's
privileged pose (obs.state), not from frames, so ``cameras = ()`` and the world renders nothing
for it unless it records. Randomness comes from ``config.make_rng(seed, "human-driver")``.
"""
from __future__ import annotations

import math
from pathlib import Path

from lib import config
from lib.control.pursuit import pursuit_angle
from lib.errors import ConfigError
from lib.sim.track import load_track


class HumanDriver:
    """Pure pursuit (rear axle, lookahead growing with speed) + OU steering noise + drifts."""

    cameras: tuple = ()

    def __init__(self, track, seed: int = 0, lookahead: float = 0.5, lookahead_time: float = 0.25,
                 noise: float = math.radians(2.0), noise_tau: float = 0.5, drift: float = 10.0,
                 drift_offset: tuple = (0.10, 0.25), speed: float = config.SPEED_LOW):
        """track: a Track or a track name/path; lookahead (m) + lookahead_time (s) * v gives the
        lookahead distance; noise: OU steering noise std (rad) with correlation time noise_tau (s);
        drift: mean time between drift episodes (s, 0 = none), each taking the car
        drift_offset[0]..[1] m off the line and back; speed: nominal m/s when obs.state has no v."""
        if track is None:
            raise ConfigError("HumanDriver: a track (Track, name or path) is required")
        if isinstance(track, (str, Path)):
            track = load_track(track)
        lo, hi = drift_offset
        if not (0 <= lo <= hi) or lookahead <= 0 or noise < 0 or noise_tau <= 0 or drift < 0:
            raise ConfigError("HumanDriver: lookahead and noise_tau must be > 0, noise and drift "
                              ">= 0, and 0 <= drift_offset[0] <= drift_offset[1]")
        self.track, self.seed = track, seed
        self.lookahead, self.lookahead_time, self.speed = lookahead, lookahead_time, speed
        self.noise, self.noise_tau = noise, noise_tau
        self.drift, self.drift_offset = drift, (lo, hi)
        self.reset()

    def reset(self) -> None:
        """Restart the random stream and forget the direction, noise state and drift episode."""
        self.rng = config.make_rng(self.seed, "human-driver")
        self.sign = None            # +1: driving towards increasing s, -1: decreasing
        self.t_prev = self.s_prev = None
        self.ou = 0.0               # current steering noise, rad
        self.next_drift = None      # time of the next drift episode, s
        self.episode = None         # (t_start, amplitude m, t_up, t_hold, t_down)
        self.offset_target = 0.0    # lateral offset aimed at, m (> 0: left of the track tangent)

    def _drift_offset(self, t: float) -> float:
        """The target lateral offset at time t (m): raised-cosine out, hold, raised-cosine back."""
        if self.drift <= 0:
            return 0.0
        if self.next_drift is None:
            self.next_drift = t + 2.0 + self.rng.exponential(self.drift)
        if self.episode is None and t >= self.next_drift:
            amp = self.rng.uniform(*self.drift_offset) * self.rng.choice((-1.0, 1.0))
            self.episode = (t, amp, *self.rng.uniform((1.0, 0.3, 1.5), (2.0, 1.2, 2.5)))
        if self.episode is None:
            return 0.0
        t0, amp, up, hold, down = self.episode
        tau = t - t0
        if tau < up:
            return amp * 0.5 * (1 - math.cos(math.pi * tau / up))
        if tau < up + hold:
            return amp
        if tau < up + hold + down:
            return amp * 0.5 * (1 + math.cos(math.pi * (tau - up - hold) / down))
        self.episode = None
        self.next_drift = t + 2.0 + self.rng.exponential(self.drift)
        return 0.0

    def __call__(self, obs) -> float:
        """Steering for an Observation (uses obs.t, obs.state x, y, yaw, v, direction), rad."""
        st, t = obs.state, float(obs.t)
        dt = config.DT if self.t_prev is None or t <= self.t_prev else t - self.t_prev
        self.t_prev = t
        x, y, yaw = float(st.x), float(st.y), float(st.yaw)
        s, _ = self.track.project(x, y, hint=self.s_prev)
        self.s_prev = s
        if self.sign is None:       # the direction of travel (state.direction, else the heading)
            d = getattr(st, "direction", None)
            self.sign = int(d) if d in (1, -1) else (
                1 if math.cos(yaw - self.track.heading(s)) >= 0 else -1)
        v = abs(float(getattr(st, "v", self.speed) or self.speed))
        ld = self.lookahead + self.lookahead_time * v
        s_t = (s + self.sign * ld) % self.track.length
        px, py = self.track.point(s_t)
        h = self.track.heading(s_t)
        self.offset_target = self._drift_offset(t)
        tx = px - math.sin(h) * self.offset_target
        ty = py + math.cos(h) * self.offset_target
        delta = pursuit_angle(x, y, yaw, tx, ty)
        a = math.exp(-dt / self.noise_tau)
        self.ou = a * self.ou + self.noise * math.sqrt(1 - a * a) * self.rng.standard_normal()
        return float(min(max(delta + self.ou, -config.STEER_LIMIT), config.STEER_LIMIT))

    def __repr__(self) -> str:
        return f"HumanDriver(track={getattr(self.track, 'name', '?')!r}, seed={self.seed})"
