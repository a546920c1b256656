"""The authors' PD line follower: u = Kp*e + Kd*(e - e_prev), in degrees, then radians.

As in ``line_follower.py``: e_prev starts at 0 (so the first step also adds Kd*e), the
derivative is per sample (the code's dt = 1; ``literal_ts=True`` divides it by the paper's
Ts = 0.04 s, a 25x larger derivative gain), and when the line is lost neither the command nor
e_prev changes. The authors published u unsaturated (the real labels reach +0.80 rad); here the
command is saturated at +-STEER_LIMIT unless ``limit=None``. Sign: e = 320 - cx > 0 when the
line is left of the image centre, which gives u > 0, a left turn; the real PD labels agree (their
fitted slope against e measured on the authors' frames is positive, ~0.9-1.0 x Kp*pi/180).
"""
from __future__ import annotations

import numpy as np

from lib import config
from lib.control.lane import LineDetection, detect_line
from lib.errors import ConfigError, DataError


def pd_step(e, e_prev, kp: float = config.KP, kd: float = config.KD, literal_ts: bool = False,
            ts: float = config.PAPER_TS, limit: float | None = config.STEER_LIMIT):
    """One PD step: errors in pixels (scalars or arrays) -> steering, rad (saturated at +-limit)."""
    d = (np.asarray(e, np.float64) - e_prev) / (ts if literal_ts else 1.0)
    u = np.deg2rad(kp * np.asarray(e, np.float64) + kd * d)
    if limit is not None:
        u = np.clip(u, -limit, limit)
    return float(u) if np.ndim(u) == 0 else u


class PDController:
    """The PD line follower as a closed-loop controller: obs -> steering angle, rad."""

    def __init__(self, kp: float = config.KP, kd: float = config.KD, literal_ts: bool = False,
                 lens: str = "left", limit: float | None = config.STEER_LIMIT):
        if lens not in ("left", "right"):
            raise ConfigError(f"PDController: lens must be 'left' or 'right', got {lens!r}")
        self.kp, self.kd, self.literal_ts, self.lens, self.limit = kp, kd, literal_ts, lens, limit
        self.cameras = (lens,)
        self.reset()

    def reset(self) -> None:
        """Forget the past: e_prev = 0, command 0, no detection."""
        self.e_prev = 0.0
        self.command = 0.0
        self.last_detection: LineDetection | None = None

    def step(self, frame_bgr: np.ndarray) -> float:
        """Detect the line in one BGR frame and update the command, rad (held when lost)."""
        det = detect_line(frame_bgr)
        self.last_detection = det
        if det.found:
            self.command = pd_step(det.error_px, self.e_prev, self.kp, self.kd,
                                   self.literal_ts, limit=self.limit)
            self.e_prev = det.error_px
        return self.command

    def __call__(self, obs) -> float:
        """Steering for an Observation, from its ``left`` (or ``right``) frame, rad."""
        frame = getattr(obs, self.lens, None)
        if frame is None:
            raise DataError(f"PDController: the observation carries no {self.lens} frame "
                            f"(does the world honour .cameras = {self.cameras}?)")
        return self.step(frame)

    def __repr__(self) -> str:
        ts = ", literal_ts=True" if self.literal_ts else ""
        return f"PDController(kp={self.kp}, kd={self.kd}{ts}, lens={self.lens!r})"

