"""Closed-loop metrics of one run: laps and lap times, cross-track error, steering smoothness, autonomy."""
from __future__ import annotations

import math

import numpy as np

from lib import config

INTERVENTION_S = 6.0
"""Time charged per intervention in PilotNet's autonomy formula, s."""


def lap_times(t: np.ndarray, progress: np.ndarray, length: float) -> list[float]:
    """Durations of the completed laps, s: progress (K,) m crosses k * length at interpolated times."""
    t, p = np.asarray(t, float), np.asarray(progress, float)
    n = int(math.floor(p.max() / length)) if len(p) else 0
    crossings = [0.0]
    for k in range(1, n + 1):
        i = int(np.argmax(p >= k * length))
        if i == 0:
            crossings.append(float(t[0]))
            continue
        f = (k * length - p[i - 1]) / max(p[i] - p[i - 1], 1e-12)
        crossings.append(float(t[i - 1] + f * (t[i] - t[i - 1])))
    return [b - a for a, b in zip(crossings[:-1], crossings[1:])]


def cte_stats(cte: np.ndarray) -> dict:
    """mean |CTE|, RMS and max |CTE| of a (K,) cross-track error, m."""
    a = np.abs(np.asarray(cte, float))
    if a.size == 0:
        return {"mean_abs_cte_m": math.nan, "rms_cte_m": math.nan, "max_abs_cte_m": math.nan}
    return {"mean_abs_cte_m": float(a.mean()), "rms_cte_m": float(np.sqrt((a * a).mean())),
            "max_abs_cte_m": float(a.max())}


def steering_smoothness(steer_cmd: np.ndarray, dt: float = config.DT, t=None) -> dict:
    """mean |delta w| (rad per control step) and jerk, RMS of the second difference / dt^2 (rad/s^2).

    ``steer_cmd`` (K,) rad is the command issued at each control step, clipped to +-STEER_LIMIT
    (what the servo can be asked to do). With the steps' times ``t`` (K,) s that are not evenly
    ``dt`` apart (drawn frame timing), the jerk is the RMS of the second divided difference
    2 ((w2 - w1) / dt2 - (w1 - w0) / dt1) / (dt1 + dt2) over the real intervals.
    """
    w = np.clip(np.asarray(steer_cmd, float), -config.STEER_LIMIT, config.STEER_LIMIT)
    d1 = np.diff(w)
    d2 = np.diff(w, 2)
    out = {"mean_abs_dsteer": float(np.abs(d1).mean()) if d1.size else 0.0,
           "steer_jerk": float(np.sqrt((d2 * d2).mean()) / dt ** 2) if d2.size else 0.0}
    if t is not None and d2.size:
        h = np.diff(np.asarray(t, float))
        if not np.allclose(h, dt, rtol=0, atol=1e-9):
            h = np.maximum(h, 1e-9)
            dd = 2 * (d1[1:] / h[1:] - d1[:-1] / h[:-1]) / (h[1:] + h[:-1])
            out["steer_jerk"] = float(np.sqrt((dd * dd).mean()))
    return out


def autonomy_pct(interventions: int, elapsed_s: float) -> float:
    """PilotNet's autonomy, (1 - n * 6 s / elapsed) * 100, floored at 0 %."""
    if elapsed_s <= 0:
        return 100.0 if interventions == 0 else 0.0
    return float(max(0.0, (1.0 - interventions * INTERVENTION_S / elapsed_s) * 100.0))


def summarize(trace: dict, length: float, off_track: int, collisions: int = 0,
              wall_time_s: float = math.nan) -> dict:
    """The run summary (keys of INTERFACES.md plus ``collisions``, ``progress_laps``).

    trace: (K,) arrays ``t`` s, ``progress`` m (along the driving direction from the start),
    ``cte`` m and ``steer_cmd`` rad; length: the track's length, m.
    """
    t, p = trace["t"], trace["progress"]
    laps = lap_times(t, p, length)
    out = {"laps_completed": len(laps), "lap_times_s": laps}
    out.update(cte_stats(trace["cte"]))
    out["off_track"] = int(off_track)
    out["collisions"] = int(collisions)
    out.update(steering_smoothness(trace["steer_cmd"], t=t))
    sim_time = float(t[-1]) if len(t) else 0.0
    out["autonomy_pct"] = autonomy_pct(int(off_track) + int(collisions), sim_time)
    out["progress_laps"] = float(p[-1] / length) if len(p) else 0.0
    out["sim_time_s"] = sim_time
    out["wall_time_s"] = float(wall_time_s)
    out["frames"] = int(len(t))
    return out
