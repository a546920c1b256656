"""Pure pursuit: the steering law of the privileged expert and of the person-like driver."""
from __future__ import annotations

import math

from lib import config


def pursuit_angle(x: float, y: float, yaw: float, tx: float, ty: float) -> float:
    """The pure-pursuit steering angle (rad) from the rear-axle pose (x, y, yaw) to the target (tx, ty)."""
    alpha = math.atan2(ty - y, tx - x) - yaw
    return math.atan2(2.0 * config.WHEELBASE * math.sin(alpha), max(math.hypot(tx - x, ty - y), 1e-6))


def pure_pursuit(track, lookahead: float = 0.4, lookahead_time: float = 0.3):
    """A privileged pure-pursuit expert on obs.state (renders nothing): obs -> steering, rad."""

    def control(obs) -> float:
        st = obs.state
        ld = lookahead + lookahead_time * abs(st.v)
        tx, ty = track.point((st.s + st.direction * ld) % track.length)
        return pursuit_angle(st.x, st.y, st.yaw, tx, ty)

    control.cameras = ()
    return control
