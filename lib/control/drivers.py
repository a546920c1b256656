"""A person-like driver: pure pursuit on the true centreline, seen with a reaction time, steered
intermittently (dead-band, minimum hold, joystick held in between) at a limited rate, with drifts.

It stands in for the authors' joystick laps ("personal driving data"): it steers from the car's
privileged pose (obs.state), not from frames, so ``cameras = ()`` and the world renders nothing
for it unless it records. Randomness comes from ``config.make_rng(seed, "human-driver")``.

The model (docs/DECISIONS.md "Timing and experts like the real car"): at each frame the driver's
wanted steering is ``gain`` x the pure-pursuit angle to a look-ahead point on the line (shifted
by a drift episode's offset; pure pursuit carries the curvature feed-forward, the angle a bend
needs) plus smooth OU perception noise. It acts on what it wanted ``reaction_time`` ago (a delay
line); it starts a new correction only when that differs from the joystick's current target by
more than ``deadband`` rad and the last correction is at least ``min_hold`` s old; the stick then
moves to the new target at most ``rate_limit`` rad/s and is held there. The defaults are the
values fitted to the real person run by :func:`lib.study.experts.fit_person_driver`
(``lib/control/person_driver.json``).
"""
from __future__ import annotations

import json
import math
from collections import deque
from pathlib import Path

from lib import config
from lib.control.pursuit import pursuit_angle
from lib.errors import ConfigError
from lib.sim.track import load_track

PERSON_DRIVER_JSON = Path(__file__).with_name("person_driver.json")
"""The fitted person-driver parameters (written by lib.study.experts.fit_person_driver)."""
PERSON_DEFAULTS = {"reaction_time": 0.14, "rate_limit": 2.5, "deadband": 0.072, "min_hold": 0.20,
                   "gain": 1.0, "lookahead_time": 0.6, "noise": math.radians(2.0)}
"""The model's parameters before a fit: reaction time s, rate limit rad/s, dead-band rad, minimum
hold s and gain (docs/DECISIONS.md; from the open-loop fit on the real person run), preview time
s and perception noise rad."""


def person_defaults() -> dict:
    """The person driver's parameters: the fitted file's ``params`` over :data:`PERSON_DEFAULTS`."""
    out = dict(PERSON_DEFAULTS)
    if PERSON_DRIVER_JSON.is_file():
        params = json.loads(PERSON_DRIVER_JSON.read_text()).get("params", {})
        out.update({k: float(v) for k, v in params.items() if k in PERSON_DEFAULTS})
    return out


class HumanDriver:
    """Pure pursuit seen late and steered intermittently at a limited rate, + drifts (see module)."""

    cameras: tuple = ()

    def __init__(self, track, seed: int = 0, lookahead: float = 0.5,
                 lookahead_time: float | None = None, noise: float | None = None,
                 noise_tau: float = 0.5, drift: float = 10.0,
                 drift_offset: tuple = (0.10, 0.25), speed: float = config.SPEED_LOW,
                 reaction_time: float | None = None, rate_limit: float | None = None,
                 deadband: float | None = None, min_hold: float | None = None,
                 gain: float | None = None):
        """track: a Track or a track name/path; lookahead (m) + lookahead_time (s) * v gives the
        lookahead distance (a preview of 0.25 s, the old continuous driver's, oscillates off
        the track at 1.2 m/s with the reaction time and the hold); noise: OU perception noise std (rad) with correlation time noise_tau
        (s); drift: mean time between drift episodes (s, 0 = none), each taking the car
        drift_offset[0]..[1] m off the line and back; speed: nominal m/s when obs.state has no v;
        reaction_time s, rate_limit rad/s, deadband rad (0 = steer continuously), min_hold s and
        gain: the intermittent steering. None: :func:`person_defaults` (the fitted values)."""
        if track is None:
            raise ConfigError("HumanDriver: a track (Track, name or path) is required")
        if isinstance(track, (str, Path)):
            track = load_track(track)
        given = dict(reaction_time=reaction_time, rate_limit=rate_limit, deadband=deadband,
                     min_hold=min_hold, gain=gain, lookahead_time=lookahead_time, noise=noise)
        p = {k: (v if given[k] is None else float(given[k])) for k, v in person_defaults().items()}
        lookahead_time, noise = p["lookahead_time"], p["noise"]
        lo, hi = drift_offset
        if not (0 <= lo <= hi) or lookahead <= 0 or noise < 0 or noise_tau <= 0 or drift < 0:
            raise ConfigError("HumanDriver: lookahead and noise_tau must be > 0, noise and drift "
                              ">= 0, and 0 <= drift_offset[0] <= drift_offset[1]")
        if not (0 <= p["reaction_time"] <= 1 and p["rate_limit"] > 0 and p["deadband"] >= 0
                and 0 <= p["min_hold"] <= 5 and 0 < p["gain"] <= 3):
            raise ConfigError("HumanDriver: reaction_time in [0, 1] s, rate_limit > 0, deadband "
                              ">= 0, min_hold in [0, 5] s and gain in (0, 3] expected")
        self.reaction_time, self.rate_limit, self.deadband = (p["reaction_time"], p["rate_limit"],
                                                              p["deadband"])
        self.min_hold, self.gain = p["min_hold"], p["gain"]
        self.track, self.seed = track, seed
        self.lookahead, self.lookahead_time, self.speed = lookahead, lookahead_time, speed
        self.noise, self.noise_tau = noise, noise_tau
        self.drift, self.drift_offset = drift, (lo, hi)
        self.reset()

    def reset(self) -> None:
        """Restart the random stream and forget the direction, noise, drift, stick and delay line."""
        self.rng = config.make_rng(self.seed, "human-driver")
        self.sign = None            # +1: driving towards increasing s, -1: decreasing
        self.t_prev = self.s_prev = None
        self.ou = 0.0               # current perception noise, rad
        self.next_drift = None      # time of the next drift episode, s
        self.episode = None         # (t_start, amplitude m, t_up, t_hold, t_down)
        self.offset_target = 0.0    # lateral offset aimed at, m (> 0: left of the track tangent)
        self.seen = deque()         # (t, wanted steering) not yet older than the reaction time
        self.perceived = None       # the wanted steering of reaction_time ago, rad
        self.target = 0.0           # the stick's current goal, rad
        self.stick = 0.0            # the stick's position (the command), rad
        self.t_correction = -math.inf   # start of the last correction, s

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
        a = math.exp(-dt / self.noise_tau)
        self.ou = a * self.ou + self.noise * math.sqrt(1 - a * a) * self.rng.standard_normal()
        return self._steer(t, dt, self.gain * pursuit_angle(x, y, yaw, tx, ty) + self.ou)

    def _steer(self, t: float, dt: float, wanted: float) -> float:
        """The stick after this frame: reaction delay line, dead-band and hold, rate limit."""
        self.seen.append((t, wanted))
        while self.seen and self.seen[0][0] <= t - self.reaction_time + 1e-9:
            self.perceived = self.seen.popleft()[1]
        if self.perceived is not None and t - self.t_correction >= self.min_hold - 1e-9 \
                and abs(self.perceived - self.target) > self.deadband:
            lim = config.STEER_LIMIT
            self.target, self.t_correction = min(max(self.perceived, -lim), lim), t
        step = self.rate_limit * dt
        self.stick += min(max(self.target - self.stick, -step), step)
        return float(min(max(self.stick, -config.STEER_LIMIT), config.STEER_LIMIT))

    def __repr__(self) -> str:
        return f"HumanDriver(track={getattr(self.track, 'name', '?')!r}, seed={self.seed})"
