"""Notebook-level figures: every figure has labelled axes with units and goes out via lib.study.report."""
from __future__ import annotations

import math

import cv2
import matplotlib.pyplot as plt
import numpy as np

from lib import config
from lib.data.dataset import brightness, resize_frame, to_real_format
from lib.study.experts import GOAL
from lib.study.spectra import spectrum_or_none


def rgb(img: np.ndarray) -> np.ndarray:
    """A BGR uint8 image as RGB for matplotlib."""
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def image_grid(images: list, titles: list[str], ncols: int = 3, size: float = 3.2,
               suptitle: str = ""):
    """BGR images in a grid, one title each; returns the Figure."""
    nrows = math.ceil(len(images) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(size * ncols, size * 0.75 * nrows),
                             squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, img, title in zip(axes.flat, images, titles):
        ax.imshow(rgb(img))
        ax.set_title(title, fontsize=9)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


def detector_scatter(results: dict[str, dict]):
    """Label vs our detector's error e for each lens, with the fit and the authors' Kp line."""
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.2), squeeze=False)
    for ax, (name, r) in zip(axes.flat, results.items()):
        ok = r["found"]
        ax.scatter(r["e"][ok], r["labels"][ok], s=4, alpha=0.35, label="recorded label")
        xs = np.linspace(np.nanmin(r["e"]), np.nanmax(r["e"]), 50)
        ax.plot(xs, r["a"] * xs + r["b"], "r-", lw=2,
                label=f"fit: {r['a'] * 1e3:.3f} mrad/px · e {r['b']:+.3f}")
        ax.plot(xs, r["kp_rad_per_px"] * xs, "k--", lw=1.5,
                label=f"Kp·π/180 = {r['kp_rad_per_px'] * 1e3:.3f} mrad/px")
        ax.axhline(config.STEER_LIMIT, color="grey", lw=0.8, ls=":")
        ax.axhline(-config.STEER_LIMIT, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("our detector's error e = 320 − cx (px)")
        ax.set_ylabel("recorded steering label (rad)")
        ax.set_title(f"{name}: detected {100 * r['detection_rate']:.1f} %, "
                     f"corr(fit) {r['fit']['corr']:.2f}")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def gain_heatmaps(rows: list[dict], kp_mark: float = config.KP, kd_mark: float = config.KD):
    """Heat maps of laps completed and mean |CTE| over Kp x Kd, one row per speed."""
    speeds = sorted({r["speed"] for r in rows})
    gains = sorted({r["kp"] for r in rows})
    fig, axes = plt.subplots(len(speeds), 2, figsize=(10, 4 * len(speeds)), squeeze=False)
    for i, v in enumerate(speeds):
        laps = np.full((len(gains), len(gains)), np.nan)
        cte = np.full_like(laps, np.nan)
        for r in rows:
            if r["speed"] == v:
                a, b = gains.index(r["kd"]), gains.index(r["kp"])
                laps[a, b] = r["laps_completed"]
                cte[a, b] = r["mean_abs_cte_m"] * 100
        for ax, data, name, cmap in ((axes[i, 0], laps, "laps completed", "viridis"),
                                     (axes[i, 1], cte, "mean |CTE| (cm)", "magma_r")):
            im = ax.imshow(data, origin="lower", cmap=cmap)
            for (a, b), val in np.ndenumerate(data):
                ax.text(b, a, f"{val:.0f}" if name.startswith("laps") else f"{val:.1f}",
                        ha="center", va="center", color="w", fontsize=8)
            ax.set_xticks(range(len(gains)), [f"{g:g}" for g in gains])
            ax.set_yticks(range(len(gains)), [f"{g:g}" for g in gains])
            ax.set_xlabel("Kp (deg / px)")
            ax.set_ylabel("Kd (deg / px per sample)")
            if kp_mark in gains and kd_mark in gains:
                ax.scatter([gains.index(kp_mark)], [gains.index(kd_mark)], marker="s", s=500,
                           facecolors="none", edgecolors="cyan", lw=2)
            ax.set_title(f"{name} at {v} m/s (cyan square: the paper's gains)", fontsize=10)
            fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    return fig


def label_histograms(sets: dict[str, list]):
    """Histogram of steering labels (rad) per recorded set of DriveLogs."""
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(-config.STEER_LIMIT, config.STEER_LIMIT, 35)
    for name, logs in sets.items():
        y = np.concatenate([lg.steering for lg in logs])
        ax.hist(np.clip(y, -config.STEER_LIMIT, config.STEER_LIMIT), bins=bins, histtype="step",
                lw=1.5, label=f"{name} (n = {len(y)})", density=True)
    ax.set_xlabel("steering label (rad, + = left)")
    ax.set_ylabel("density (1/rad)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def error_signals(e: np.ndarray, labels: np.ndarray, dt: float = config.DT, n: int = 400):
    """e(k), e(k) - e(k-1) and the label over time: the PD analogy for temporal context."""
    e, labels = e[:n], labels[:n]
    t = np.arange(len(e)) * dt
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax1.plot(t, e, label="e(k)")
    ax1.plot(t, np.r_[np.nan, np.diff(e)], label="e(k) − e(k−1)", alpha=0.8)
    ax1.set_ylabel("error (px)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(t, labels, color="k", label="label")
    ax2.set_ylabel("steering (rad)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def augmentation_examples(frame: np.ndarray, size_hw, delta: int = config.BRIGHTNESS_DELTA):
    """A 640x360 frame, its 224x224 crop, the model input, and the brighter and darker copies."""
    crop = to_real_format(frame)
    small = resize_frame(crop, size_hw)
    images = [frame, crop, small, brightness(small, delta), brightness(small, -delta)]
    titles = ["640x360 frame", "rows 180:360 → 224x224", f"model input {size_hw[0]}x{size_hw[1]}",
              f"brighter (+{delta})", f"darker (−{delta})"]
    return image_grid(images, titles, ncols=5, size=3.0)


def solver_example(times, exact, trajectories: dict, error_rows: dict, dt: float = config.DT):
    """Left: one component of an ODE solution, exact and per solver at step ``dt``; right: error
    against step size for each example (log-log), one frame interval marked.

    ``exact`` (K,) and ``trajectories`` {method: (K,)} are sampled at ``times`` (s);
    ``error_rows`` {example name: rows of lib.study.odes.solver_errors}.
    """
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    ax1.plot(times, exact, color="k", lw=2, label="exact")
    for (method, h), style in zip(trajectories.items(), ("o--", "s-")):
        ax1.plot(times, h, style, ms=4, label=f"{method}, step {dt * 1000:.0f} ms")
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("h₁ (state component)")
    ax1.set_title("damped rotation dh/dt = A h")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    for (name, rows), marker in zip(error_rows.items(), ("o", "^", "s")):
        for method, style in (("euler", "--"), ("rk4", "-")):
            r = [row for row in rows if row["method"] == method]
            ax2.loglog([1000 * row["step_size_s"] for row in r],
                       [max(row["relative_error"], 1e-16) for row in r],
                       style, marker=marker, label=f"{name}, {method}")
    ax2.axvline(1000 * dt, color="grey", lw=1, ls=":")
    ax2.text(1000 * dt, ax2.get_ylim()[0], "one frame\ninterval ", fontsize=8, va="bottom", ha="right")
    steps = sorted({1000 * row["step_size_s"] for rows in error_rows.values() for row in rows})
    ax2.set_xticks(steps, [f"{v:g}" for v in steps])
    ax2.minorticks_off()
    ax2.set_xlabel("step size (ms)")
    ax2.set_ylabel("error at t = 0.04 s / |h(0.04) − h(0)|")
    ax2.set_title("error over one frame interval")
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def closed_loop_summary(rows: list[dict], order: list[str] | None = None):
    """Bars per controller and speed: share of runs completing every lap (with its 95 % Wilson
    interval as an error bar), and mean |CTE| (cm).

    ``rows`` are lib.study.grids.aggregate rows grouped by ("controller", "speed").
    """
    order = order or list(dict.fromkeys(r["controller"] for r in rows))
    speeds = sorted({r["speed"] for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    width = 0.8 / max(len(speeds), 1)
    x = np.arange(len(order))
    for i, v in enumerate(speeds):
        by = {r["controller"]: r for r in rows if r["speed"] == v}
        full = [100 * by[c]["full_runs"] / by[c]["runs"] if c in by else np.nan for c in order]
        cte = [100 * by[c]["mean_abs_cte_m"] if c in by else np.nan for c in order]
        err = np.array([[f - 100 * by[c]["full_ci95_lo"], 100 * by[c]["full_ci95_hi"] - f]
                        if c in by else [np.nan, np.nan] for c, f in zip(order, full)]).T
        axes[0].bar(x + (i - (len(speeds) - 1) / 2) * width, full, width, label=f"{v:g} m/s",
                    yerr=err, capsize=3, error_kw={"elinewidth": 1})
        axes[1].bar(x + (i - (len(speeds) - 1) / 2) * width, cte, width, label=f"{v:g} m/s")
    for ax, ylabel in zip(axes, ("runs completing every lap (%)", "mean |CTE| (cm)")):
        ax.set_xticks(x, order, rotation=15)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    axes[0].set_ylim(0, 105)
    axes[0].set_title("full runs, with 95 % Wilson intervals")
    axes[1].set_title("mean |CTE| over the driven part of each run")
    fig.tight_layout()
    return fig


def mse_vs_closed_loop(points: list[dict]):
    """Each model's test MSE (rad², log x) against its closed-loop success (%) and mean |CTE| (cm).

    ``points``: dicts with model, mse_rad2, full_runs_%, mean_abs_cte_m.
    """
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    markers = "os^Dv<>Px*"
    for i, p in enumerate(points):
        for ax, y in zip(axes, (p["full_runs_%"], 100 * p["mean_abs_cte_m"])):
            ax.scatter(p["mse_rad2"], y, s=55, marker=markers[i % len(markers)], alpha=0.8,
                       label=p["model"] if ax is axes[1] else None)
    axes[1].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))
    for ax, ylabel in zip(axes, ("runs completing every lap (%)", "mean |CTE| (cm)")):
        ax.set_xscale("log")
        ax.set_xlabel("simulated test MSE (rad²)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylim(-5, 105)
    fig.tight_layout()
    return fig


def shadow_expert(trace: dict, label: str = "learner", train_max: float | None = None):
    """The learner's and the shadow expert's steering (rad) and the CTE (m) over the learner's run."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax1.plot(trace["t"], trace["expert"], color="k", lw=1.2, label="expert (PD) on the same frames")
    ax1.plot(trace["t"], trace["learner"], color="tab:red", lw=1.0, label=f"{label} (driving)")
    if train_max is not None:
        ax1.axhspan(-train_max, train_max, color="tab:blue", alpha=0.08,
                    label=f"training labels' range (±{train_max:.2f} rad)")
    ax1.set_ylabel("steering (rad)")
    ax1.legend(fontsize=8, loc="upper left")
    ax1.grid(alpha=0.3)
    ax2.plot(trace["t"], trace["cte"], color="tab:green")
    ax2.set_ylabel("cross-track error (m)")
    ax2.set_xlabel("time (s)")
    ax2.set_title(f"run ended: {trace['ended']} after {trace['laps']} laps", fontsize=9)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def dagger_progress(runs: dict[str, list[dict]]):
    """DAgger's closed-loop success against the expert labels used, per model and speed.

    ``runs``: {model label: the rows of :func:`lib.study.dagger.run_dagger`}; each point is one
    iteration (iteration 0 = behaviour cloning) with its 95 % Wilson interval; a second panel
    shows the test MSE (rad², log scale).
    """
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4))
    for label, rows in runs.items():
        labels = [r["expert_labels"] for r in rows]
        for v, marker in zip(config.SPEEDS, ("o", "s")):
            key = f"success_{v:g}"
            if key not in rows[0]:
                continue
            y = np.array([100 * r[key] for r in rows])
            ci = np.array([[100 * r[f"{key}_ci95"][0], 100 * r[f"{key}_ci95"][1]] for r in rows])
            ax.errorbar(labels, y, yerr=[y - ci[:, 0], ci[:, 1] - y], marker=marker, capsize=3,
                        label=f"{label}, {v:g} m/s")
        bx.plot(labels, [r["test_mse"] for r in rows], marker="o", label=label)
    ax.set_xlabel("expert labels used (frames)")
    ax.set_ylabel("runs completing every lap (%)")
    ax.set_ylim(-5, 105)
    ax.set_title("closed loop, with 95 % Wilson intervals")
    bx.set_xlabel("expert labels used (frames)")
    bx.set_ylabel("test MSE (rad²)")
    bx.set_yscale("log")
    bx.set_title("offline: the PD test run (left lens)")
    for a in (ax, bx):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig


EXPERT_TITLES = {"pd": "the authors' PD", "person": "a person (real) / the person-like driver"}
"""Panel titles of the real-vs-simulated expert figures (:func:`label_traces`, :func:`label_spectra`)."""


def label_traces(real: dict, sim: dict, seconds: float = 20.0):
    """Steering labels over ``seconds`` of each expert: real training run against simulated set.

    ``real`` and ``sim``: {"pd" | "person": (stamps s, labels rad)}; each trace starts at 0 s.
    Labels are clipped to the steering limit, as for training.
    """
    kinds = [k for k in ("pd", "person") if k in real or k in sim]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(11, 2.6 * len(kinds)), squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds):
        for source, (data, colour) in {"real": (real, "k"), "simulated": (sim, "tab:red")}.items():
            if kind not in data:
                continue
            t, u = data[kind]
            t = np.asarray(t) - t[0]
            keep = t <= seconds
            ax.plot(t[keep], np.clip(u[keep], -config.STEER_LIMIT, config.STEER_LIMIT),
                    color=colour, lw=1.0, marker=".", ms=2, label=source)
        ax.set_title(EXPERT_TITLES[kind])
        ax.set_ylabel("steering label (rad)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time since the start of the run (s)")
    fig.tight_layout()
    return fig


def label_spectra(real: dict, sim: dict):
    """The steering labels' power spectral density (:func:`lib.study.spectra.label_spectrum`),
    real training run against simulated set, one panel per expert, log scale.

    ``real``: {"pd" | "person": (stamps s, labels rad)}; ``sim``: {"pd" | "person": (set name,
    [(stamps, labels), ...])}; sources shorter than one Welch segment are left out. Returns the
    Figure."""
    kinds = [k for k in ("pd", "person") if k in real or k in sim]
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.6 * len(kinds), 3.8), squeeze=False)
    for ax, kind in zip(axes[0], kinds):
        name, runs = sim.get(kind, ("", []))
        spectrum_panel(ax, [("real", [real[kind]] if kind in real else [], "k"),
                            (f"simulated ({name})", runs, "tab:red")])
        ax.set_title(EXPERT_TITLES[kind])
    fig.tight_layout()
    return fig


def spectrum_panel(ax, curves) -> None:
    """Label power spectra (:func:`lib.study.spectra.label_spectrum`) on ``ax``, log scale:
    ``curves`` = [(legend label, [(stamps s, labels rad), ...], colour)]; sources shorter than one
    Welch segment are left out (a note says so when none is left)."""
    for name, runs, colour in curves:
        spec = spectrum_or_none(runs)
        if spec is not None:
            ax.semilogy(spec["freq_hz"][1:], spec["psd_rad2_per_hz"][1:], ".-", color=colour, lw=1.2,
                        label=name)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("label power density (rad²/Hz)")
    ax.grid(alpha=0.3, which="both")
    if ax.lines:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "runs shorter than one segment", transform=ax.transAxes, ha="center")


def detector_noise(rows: list[dict], real: dict | None = None, real_jitter_px: float | None = None,
                   real_labels=None):
    """The PD with white noise on its detector's e (:mod:`lib.study.detector_noise`): mean abs
    steering rate and autocorrelation at 0.2 s against the e jitter on frames in the real files'
    format (noise included, as the real run's is measured), one point per sigma (the matched run ringed), the real PD run's values and e jitter as lines, the
    goal bands shaded; third panel, the label spectra of the real run, the noiseless simulated PD
    and the matched run. ``rows``: :func:`~lib.study.detector_noise.sweep` rows (plus the
    matched one); ``real``: the real run's label_stats; ``real_labels``: its (stamps s, labels
    rad). Returns the Figure."""
    sweep = sorted((r for r in rows if not r.get("matched")), key=lambda r: r["sigma_px"])
    matched = [r for r in rows if r.get("matched")]
    fig, axes = plt.subplots(1, 3, figsize=(15.5, 4.0))
    lo, hi = GOAL["rate_ratio"]
    panels = (("mean_abs_rate", "mean |steering rate| (rad/s)",
               (lambda v: (lo * v, hi * v))),
              ("ac_0.2s", "autocorrelation at 0.2 s",
               (lambda v: (v - GOAL["ac_abs_diff"], v + GOAL["ac_abs_diff"]))))
    for ax, (key, label, band) in zip(axes[:2], panels):
        x = [r["e_stored_jitter_px"] for r in sweep]
        ax.plot(x, [r[key] for r in sweep], "o-", color="tab:red", label="simulated PD + e noise")
        for r, xi in zip(sweep, x):
            ax.annotate(f"σ {r['sigma_px']:g}", (xi, r[key]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
        for r in matched:
            ax.plot(r["e_stored_jitter_px"], r[key], "o", ms=11, mfc="none", mec="k",
                    label=f"matched (σ {r['sigma_px']:.2f} px)")
        if real:
            ax.axhline(real[key], color="k", lw=1.2, label="real PD run")
            ax.axhspan(*band(real[key]), color="k", alpha=0.08, label="goal band")
        if real_jitter_px is not None and np.isfinite(real_jitter_px):
            ax.axvline(real_jitter_px, color="k", ls="--", lw=1, label="real frames' e jitter")
        ax.set_xlabel("e jitter on stored-format frames, noise included (px)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    curves = [("real PD run", [real_labels] if real_labels is not None else [], "k")]
    curves += [(f"simulated, σ {r['sigma_px']:g} px", r["runs"], "tab:red") for r in sweep[:1]]
    curves += [(f"matched, σ {r['sigma_px']:.2f} px", r["runs"], "tab:blue") for r in matched]
    spectrum_panel(axes[2], curves)
    fig.suptitle("the PD with white noise on its detector's error, paper track, 0.6 m/s, real timing")
    fig.tight_layout()
    return fig


def tape_ahead(rows: list[dict]):
    """What the labels follow (:mod:`lib.study.tape_ahead`): per run, how closely the labels follow
    the curvature of the tape ahead (r, x) against the median label where the tape is straight
    (y); the real runs as black stars, the recorded sets and the probes as numbered red dots
    (the legend names them). Returns the Figure."""
    fig, ax = plt.subplots(figsize=(9.0, 4.8))
    k = 0
    for r in rows:
        x, y = r["r"], r["label_straight_median"]
        if r["source"].startswith("real"):
            ax.plot(x, y, "*", ms=13, color="k")
            ax.annotate(r["source"], (x, y), fontsize=8, xytext=(5, 3), textcoords="offset points")
            continue
        k += 1
        ax.plot(x, y, "o", ms=6, color="tab:red", label=f"{k}: {r['source'].removeprefix('sim ')}")
        ax.annotate(str(k), (x, y), fontsize=7, xytext=(3, 2 + 7 * (k % 2)), textcoords="offset points")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("correlation of the label with the tape's curvature ahead, r (best lag)")
    ax.set_ylabel("median label where the tape is straight (rad, + = left)")
    ax.set_xlim(0.3, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), handlelength=0.8)
    ax.set_title("what the steering follows: real runs (stars), recorded sets and probes (dots)")
    fig.tight_layout()
    return fig


def track_gallery(tracks: list, title: str = "", size: float = 3.6):
    """The tracks ``tracks`` (built-in names, ``"random:SEED"`` or Track objects) from above, side
    by side, each titled with its name and length; axes in m. Returns the Figure."""
    from lib.sim.plots import draw_track
    from lib.sim.trackgen import resolve_track

    resolved = [resolve_track(t) for t in tracks]
    fig, axes = plt.subplots(1, len(resolved), figsize=(size * len(resolved), size), squeeze=False)
    for ax, name, track in zip(axes[0], tracks, resolved):
        draw_track(ax, track)
        ax.set_title(f"{name if isinstance(name, str) else track.name}: {track.length:.1f} m", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
