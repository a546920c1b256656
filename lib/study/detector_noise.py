"""How much of the real PD's roughness a detector disturbance of the real size explains.

The real PD's detector error e jumps about five times more between consecutive frames than the
simulated one's (:mod:`lib.study.detector_view`: the robust sd of e's second difference over
frames at most 60 ms apart). Two causes could make it: the car itself wobbling (its rough
steering moving the camera), or the image (the tape's pixels crossing the HSV window from frame
to frame). This study separates them in closed loop, without touching the renderer:

- :class:`NoisyPD` is the authors' PD (:class:`lib.control.pd.PDController`) with white noise of
  std ``sigma_px`` added to the detector's e before the PD law: a disturbance of the image, not
  of the car;
- :func:`noise_run` drives it on the paper track at 0.6 m/s with the real PD's timing (frame
  intervals and latency, :func:`lib.study.experts.expert_spec`) and measures the labels as a
  recorded set's are read (:func:`lib.study.experts.paired_labels`,
  :func:`lib.study.realstats.label_stats`), the jitter of the e the PD received and the jitter
  of the e in the frames alone (what the car's motion makes);
- :func:`sweep` runs a few ``sigma_px``; :func:`matched_sigma` reads off the sigma whose e
  jitters as much as the real frames' e (:func:`real_e_jitter`, measured on the real PD run's
  stored frames), both measured on frames in the real files' format (224x224 JPEG: the format
  alone roughly doubles the simulated e jitter, docs/DECISIONS.md "What the detector sees"), and
  :func:`matched_run` drives once more at that sigma.

The sigma is calibrated on an image statistic of the real frames, never on the labels: the
label statistics it gives are a prediction to hold against the real ones (notebook 01, section
7; docs/DECISIONS.md, "A detector disturbance of the real size"). Nothing here changes the
recorded sets or the renderer.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lib import config
from lib.control.lane import detect_line, real_to_frame
from lib.control.pd import PDController, pd_step
from lib.data.real import read_real_folder
from lib.errors import ConfigError
from lib.sim.world import run_closed_loop
from lib.study.detector_view import MAX_STEP_S, view_stats
from lib.study.experts import expert_spec, paired_labels
from lib.study.format_study import real_format
from lib.study.realstats import frame_jitter, label_stats
from lib.study.spectra import SPECTRUM_BANDS_HZ, band_psd, spectrum_or_none

SIGMAS_PX = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)
"""Std of the white noise added to the detector's e in :func:`sweep`, px."""
DIRECTIONS = ("ccw", "cw")
"""Directions of each sigma's runs (one run each, the same start)."""
MAX_SIGMA_PX = 50.0
"""Largest accepted sigma, px (the ROI is 640 px wide)."""


def check_sigma(sigma_px) -> float:
    """``sigma_px`` as a float if it is finite and within 0..MAX_SIGMA_PX, else ConfigError."""
    try:
        s = float(sigma_px)
    except (TypeError, ValueError):
        raise ConfigError(f"detector noise: sigma {sigma_px!r} is not a number") from None
    if not (math.isfinite(s) and 0.0 <= s <= MAX_SIGMA_PX):
        raise ConfigError(f"detector noise: sigma {sigma_px!r} px must be within 0-{MAX_SIGMA_PX:g}")
    return s


class NoisyPD(PDController):
    """The authors' PD with white noise of std ``sigma_px`` added to the detected e (px) of every
    frame where the line is found, from its own seeded stream (``seed``). ``sigma_px = 0`` gives
    exactly :class:`PDController`'s commands. Keeps, per found frame, the capture time ``t_s``,
    the frame's own e (``e_frame_px``), the noise drawn (``noise_px``) and the e the PD law
    received (``e_used_px``); with ``stored=True`` also the e of the same frame in the real
    files' format (squashed to 224x224, JPEG q85, back in place:
    :func:`lib.study.format_study.real_format`; ``e_kept_px``, nan where it shows no line): the
    real runs' e jitter is measured on such frames, since the real PD's live e was never stored."""

    def __init__(self, sigma_px: float, seed: int = 0, stored: bool = False, **kw):
        self.sigma_px, self.seed, self.stored = check_sigma(sigma_px), int(seed), bool(stored)
        super().__init__(**kw)

    def reset(self) -> None:
        """Forget the past and restart the noise stream."""
        super().reset()
        self._rng = config.make_rng(self.seed, "detector-noise")
        self.t_s, self.e_frame_px, self.noise_px, self.e_kept_px = [], [], [], []

    @property
    def e_used_px(self) -> list[float]:
        """The e the PD law received per found frame: the frame's own e plus the noise, px."""
        return [e + n for e, n in zip(self.e_frame_px, self.noise_px)]

    def __call__(self, obs) -> float:
        self._t = float(obs.t)
        return super().__call__(obs)

    def step(self, frame_bgr: np.ndarray) -> float:
        """Detect the line, add the noise to e, update the command, rad (held when lost)."""
        det = detect_line(frame_bgr)
        self.last_detection = det
        if det.found:
            noise = self.sigma_px * float(self._rng.standard_normal()) if self.sigma_px else 0.0
            e = det.error_px + noise
            self.t_s.append(getattr(self, "_t", float("nan")))
            self.e_frame_px.append(float(det.error_px))
            self.noise_px.append(noise)
            if self.stored:
                kept = detect_line(real_to_frame(real_format(frame_bgr[None])[0]))
                self.e_kept_px.append(float(kept.error_px) if kept.found else float("nan"))
            self.command = pd_step(e, self.e_prev, self.kp, self.kd, self.literal_ts, limit=self.limit)
            self.e_prev = e
        return self.command


def e_jitter(e_px, stamps_s, max_step_s: float = MAX_STEP_S) -> float:
    """The detector view's jitter statistic of a series of e (px) at capture times (s):
    :func:`lib.study.realstats.frame_jitter` (the robust sd of e_k - (e_(k-1) + e_(k+1)) / 2 over
    consecutive samples at most ``max_step_s`` apart), nan with fewer than 3 samples."""
    if len(e_px) != len(stamps_s):
        raise ConfigError(f"e_jitter: {len(e_px)} errors and {len(stamps_s)} stamps")
    if len(e_px) < 3:
        return float("nan")
    return frame_jitter(e_px, stamps_s, max_step_s)   # nan terms (no line) drop out


def noise_run(sigma_px: float, seconds: float = 40.0, seed: int = 0, direction: str = "ccw",
              start: float = 0.0) -> dict:
    """One closed-loop run of :class:`NoisyPD` (``stored=True``) on the paper track at 0.6 m/s
    with the real PD's timing, ``seconds`` long -> {"sigma_px", "direction", "labels": (stamps s,
    labels rad), "e_used_jitter_px" (the e the PD received), "e_stored_jitter_px" (that frame in
    the real files' format, plus the same noise), "e_frame_jitter_px" (the stored frames alone,
    no noise: the car's motion and the format), "ended", **label_stats}."""
    ctrl = NoisyPD(sigma_px, seed=seed, stored=True)
    res = run_closed_loop(ctrl, "paper", speed=config.SPEED_LOW, laps=10_000, start=start,
                          direction=direction, lighting="constant", seed=seed,
                          max_time_s=float(seconds), **expert_spec("pd"))
    t, u = paired_labels(res.trace)
    return {"sigma_px": ctrl.sigma_px, "direction": direction, "labels": (t, u),
            "e_used_jitter_px": e_jitter(ctrl.e_used_px, ctrl.t_s),
            "e_stored_jitter_px": e_jitter(np.add(ctrl.e_kept_px, ctrl.noise_px), ctrl.t_s),
            "e_frame_jitter_px": e_jitter(ctrl.e_kept_px, ctrl.t_s), "ended": res.ended,
            **label_stats(t, u)}


def pooled_row(runs: list[dict]) -> dict:
    """One row of several :func:`noise_run` results of one sigma: label statistics weighted by
    their labels, jitters averaged, the runs' labels kept (``runs``)."""
    n = np.array([r["n"] for r in runs], float)
    row = {"sigma_px": runs[0]["sigma_px"], "runs": [r["labels"] for r in runs], "n": int(n.sum()),
           "ended": sorted({r["ended"] for r in runs})}
    for k in ("mean_abs_rate", "ac_0.2s", "std", "big_share"):
        row[k] = float(np.average([r[k] for r in runs], weights=n))
    for k in ("e_used_jitter_px", "e_stored_jitter_px", "e_frame_jitter_px"):
        row[k] = float(np.nanmean([r[k] for r in runs]))
    return row


def sigma_row(sigma_px: float, seconds: float = 40.0, seed: int = 0, directions=DIRECTIONS) -> dict:
    """:func:`pooled_row` of one run per direction at ``sigma_px`` (run i seeded seed + i)."""
    return pooled_row([noise_run(sigma_px, seconds, seed + i, d) for i, d in enumerate(directions)])


def sweep(sigmas=SIGMAS_PX, seconds: float = 40.0, seed: int = 0, directions=DIRECTIONS) -> list[dict]:
    """:func:`sigma_row` for each of ``sigmas`` (px), in the given order."""
    sigmas = [check_sigma(s) for s in sigmas]
    if not sigmas:
        raise ConfigError("detector noise sweep: no sigmas given")
    return [sigma_row(s, seconds, seed, directions) for s in sigmas]


def seconds_for(profile) -> float:
    """Run length per direction for ``profile``: half of its PD training set's frames at the
    control period (the simulated set the label table holds), s."""
    return max(2.0, profile.pd_train_frames * config.DT / 2)


def real_e_jitter(root) -> dict:
    """The detector's e jitter (:func:`lib.study.detector_view.view_stats`) on the left lens of
    each real training folder: {"pd": px, "person": px}."""
    out = {}
    for kind, folder in zip(("pd", "person"), config.REAL_TRAIN_DIRS):
        log = read_real_folder(Path(root) / folder, "left")
        stats = view_stats([real_to_frame(c) for c in log.images], log.stamps_ns / 1e9)
        out[kind] = stats["e_px_jitter"]
    return out


def matched_sigma(rows: list[dict], target_px: float, key: str = "e_stored_jitter_px") -> float | None:
    """The sigma (px) whose e jitter ``key`` (default: on the stored frames, noise included, as
    the real runs' is measured) equals ``target_px``, interpolated linearly between the swept
    rows (sorted by sigma); None when the target lies outside the swept jitters."""
    pts = sorted((r["sigma_px"], r[key]) for r in rows if np.isfinite(r[key]))
    if not pts or not np.isfinite(target_px):
        return None
    s, j = np.array(pts).T
    if not (j.min() <= target_px <= j.max()) or np.any(np.diff(j) <= 0):
        return None
    return float(np.interp(target_px, j, s))


def table(rows: list[dict], real: dict | None = None, real_jitter: dict | None = None) -> list[dict]:
    """Rows for display: one per sigma (its label statistics and jitters), the real PD run last
    when given (``real``: its label_stats; ``real_jitter``: :func:`real_e_jitter`)."""
    out = [{"source": "simulated PD" + (" (matched)" if r.get("matched") else ""),
            "noise_sigma_px": round(r["sigma_px"], 2), "e_received_jitter_px": r["e_used_jitter_px"],
            "e_stored_jitter_px": r["e_stored_jitter_px"], "e_stored_no_noise_jitter_px": r["e_frame_jitter_px"],
            "mean_abs_rate_rad_s": r["mean_abs_rate"],
            "ac_0.2s": r["ac_0.2s"], "std_rad": r["std"], "labels": r["n"]} for r in rows]
    if real:
        jit = (real_jitter or {}).get("pd", float("nan"))
        out.append({"source": "real PD run", "noise_sigma_px": None, "e_received_jitter_px": None,
                    "e_stored_jitter_px": jit, "e_stored_no_noise_jitter_px": jit,
                    "mean_abs_rate_rad_s": real["mean_abs_rate"],
                    "ac_0.2s": real["ac_0.2s"], "std_rad": real["std"], "labels": real["n"]})
    return out


def band_ratios(real_runs, sim_runs) -> list[dict]:
    """Per band of :data:`lib.study.spectra.SPECTRUM_BANDS_HZ`, the real labels' mean power
    density over the simulated ones' (``[]`` where either holds no Welch segment)."""
    real, sim = spectrum_or_none(real_runs), spectrum_or_none(sim_runs)
    if real is None or sim is None:
        return []
    return [{"band_hz": f"{lo:g}-{hi:g}", "real_over_sim": pa / pb if pb > 0 else float("nan")}
            for (lo, hi), pa, pb in zip(SPECTRUM_BANDS_HZ, band_psd(real), band_psd(sim))]


def band_table(rows: list[dict], real_labels) -> list[dict]:
    """Per band, the real PD run's label power over the noiseless simulated PD's (the first
    sigma-0 row) and over the matched run's; ``[]`` without the real labels or segments."""
    if real_labels is None:
        return []
    quiet = next((r for r in rows if r["sigma_px"] == 0 and not r.get("matched")), None)
    match = next((r for r in rows if r.get("matched")), None)
    cols = {name: band_ratios([real_labels], r["runs"]) for name, r in
            (("real / noiseless", quiet), ("real / matched", match)) if r is not None}
    cols = {k: v for k, v in cols.items() if v}
    if not cols:
        return []
    first = next(iter(cols.values()))
    return [{"band_hz": b["band_hz"], **{k: v[i]["real_over_sim"] for k, v in cols.items()}}
            for i, b in enumerate(first)]


def study(seconds: float = 40.0, real_root=None, sigmas=SIGMAS_PX, seed: int = 0) -> dict:
    """The whole study: the :func:`sweep`, the real frames' e jitter (:func:`real_e_jitter`,
    ``{}`` without ``real_root``) and, when it falls inside the sweep, the :func:`matched_run`
    appended to the rows -> {"rows": [...], "real_jitter": {...}, "matched_sigma_px": float or None}."""
    rows = sweep(sigmas, seconds, seed)
    real_jitter = real_e_jitter(real_root) if real_root else {}
    matched = matched_run(rows, real_jitter["pd"], seconds, seed) if "pd" in real_jitter else None
    return {"rows": rows + ([matched] if matched else []), "real_jitter": real_jitter,
            "matched_sigma_px": matched["sigma_px"] if matched else None}


def matched_run(rows: list[dict], target_px: float, seconds: float = 40.0, seed: int = 0,
                directions=DIRECTIONS) -> dict | None:
    """:func:`sigma_row` at :func:`matched_sigma` (flagged ``matched``), or None when the target
    jitter lies outside the sweep."""
    sigma = matched_sigma(rows, target_px)
    if sigma is None:
        return None
    return {**sigma_row(sigma, seconds, seed, directions), "matched": True}
