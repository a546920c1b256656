"""The steering labels' power spectrum: at which frequencies real and simulated labels change.

A mean absolute steering rate (:func:`lib.study.realstats.label_stats`) is made of the labels'
fastest changes, so it cannot tell a loop that sways from a detector whose error jitters from
frame to frame; the power spectral density can (notebook 01, section 7; docs/DECISIONS.md, "The
labels' spectrum"). A sway is a peak; an error independent from frame to frame is a flat floor
up to the top of the band.
"""
from __future__ import annotations

import numpy as np

from lib import config
from lib.errors import ConfigError

SPECTRUM_HZ = 20.0
"""Uniform rate the labels are resampled to for their spectrum, Hz (Nyquist 10 Hz: the real
recorders deliver 20-29 frames a second on average)."""
SPECTRUM_SEGMENT = 64
"""Welch segment, samples (3.2 s at 20 Hz: bins 0.31 Hz apart)."""
SPECTRUM_BANDS_HZ = ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 6.0), (6.0, 10.0))
"""Frequency bands of :func:`spectrum_rows`, Hz ([lo, hi); the last one includes 10 Hz)."""


def label_spectrum(runs, fs_hz: float = SPECTRUM_HZ, segment: int = SPECTRUM_SEGMENT) -> dict:
    """Welch power spectral density of steering labels: at which frequencies they change.

    ``runs``: ``[(stamps s, labels rad), ...]`` in time order, one per run. Each run's labels,
    clipped to ±0.34 rad as in :func:`lib.study.realstats.label_stats`, are interpolated
    linearly onto a uniform ``fs_hz`` grid (irregular real frames, including their drops, become one regular series;
    the interpolation damps the top of the band a little, the same way for real and simulated
    stamps) and cut into Hann-windowed segments of ``segment`` samples with half overlap, each
    with its mean removed; the one-sided densities of all segments of all runs are averaged.
    White labels of variance s² give a flat ``s² / (fs_hz / 2)``.

    Returns ``{"freq_hz": (K,), "psd_rad2_per_hz": (K,), "segments": n}`` with K =
    ``segment // 2 + 1``. A mean absolute steering rate is made of the high end: the rate's own
    density is ``(2 pi f)² x`` the label's.
    """
    fs_hz, segment = float(fs_hz), int(segment)
    if not (fs_hz > 0 and segment >= 8):
        raise ConfigError(f"label_spectrum: fs_hz {fs_hz} must be > 0 and segment {segment} >= 8")
    w = np.hanning(segment)
    acc, n = np.zeros(segment // 2 + 1), 0
    for t, u in runs:
        t = np.asarray(t, float)
        u = np.clip(np.asarray(u, float), -config.STEER_LIMIT, config.STEER_LIMIT)
        if t.size < 2:
            continue
        grid = np.arange(t[0], t[-1], 1.0 / fs_hz)
        y = np.interp(grid, t, u)
        for k in range(0, y.size - segment + 1, segment // 2):
            seg = y[k:k + segment]
            acc += np.abs(np.fft.rfft((seg - seg.mean()) * w)) ** 2
            n += 1
    if n == 0:
        raise ConfigError(f"label_spectrum: no run is {segment / fs_hz:g} s long (one segment)")
    psd = acc / n / (fs_hz * float(np.sum(w ** 2)))
    psd[1:] *= 2.0                     # one-sided: the negative frequencies folded in,
    if segment % 2 == 0:
        psd[-1] /= 2.0                 # except at Nyquist, its own mirror
    return {"freq_hz": np.fft.rfftfreq(segment, 1.0 / fs_hz), "psd_rad2_per_hz": psd,
            "segments": n}


def band_psd(spectrum: dict, bands=SPECTRUM_BANDS_HZ) -> list[float]:
    """The mean density of :func:`label_spectrum` in each band ``(lo, hi)`` Hz, rad²/Hz (the
    last band's upper edge included; the 0 Hz bin, empty after each segment's mean is removed,
    left out)."""
    f, p = spectrum["freq_hz"], spectrum["psd_rad2_per_hz"]
    out = []
    for i, (lo, hi) in enumerate(bands):
        m = (f > 0) & (f >= lo) & ((f <= hi) if i == len(bands) - 1 else (f < hi))
        out.append(float(p[m].mean()) if m.any() else float("nan"))
    return out


def spectrum_or_none(runs, **kw) -> dict | None:
    """:func:`label_spectrum` of ``runs``, or None where no run holds one segment (a smoke
    profile's short sets)."""
    seg = kw.get("segment", SPECTRUM_SEGMENT) / kw.get("fs_hz", SPECTRUM_HZ)
    if not any(len(t) >= 2 and float(t[-1] - t[0]) >= seg for t, _ in runs):
        return None
    return label_spectrum(runs, **kw)


def spectrum_rows(real: dict, sim: dict, bands=SPECTRUM_BANDS_HZ) -> list[dict]:
    """One row per expert and source: the mean label density per band (rad²/Hz, columns named
    by the band) and, for a simulated set, the ratio real / simulated of the top band (None in
    the real rows and without a real run). Sources shorter than one Welch segment are left out.

    ``real``: {"pd" | "person": (stamps s, labels rad)} (one run each); ``sim``: {"pd" |
    "person": (name, [(stamps, labels), ...])}."""
    rows = []
    for kind in ("pd", "person"):
        spec_real = spectrum_or_none([real[kind]]) if kind in real else None
        entries = [("real", spec_real)]
        if kind in sim:
            name, runs = sim[kind]
            entries.append((f"simulated {name}", spectrum_or_none(runs)))
        entries = [(source, spec) for source, spec in entries if spec is not None]
        for source, spec in entries:
            dens = band_psd(spec, bands)
            row = {"expert": kind, "data": source, "segments": spec["segments"]}
            row.update({f"{lo:g}-{hi:g} Hz": d for (lo, hi), d in zip(bands, dens)})
            row["top band real / sim"] = (band_psd(spec_real, bands)[-1] / dens[-1]
                                          if source != "real" and spec_real is not None else None)
            rows.append(row)
    return rows
