"""lib.study.spectra: the labels' power spectral density, its bands, the table and figure."""
from __future__ import annotations

import numpy as np
import pytest

from lib.errors import ConfigError
from lib.study import spectra as S


def test_label_spectrum_white_noise_level_and_a_tone():
    """White labels are flat at s² / (fs / 2); a 3 Hz sway peaks in the 3 Hz bin; irregular
    stamps (real-like drops) are resampled first."""
    rng = np.random.default_rng(0)
    t = np.arange(4000) / S.SPECTRUM_HZ
    white = rng.normal(0.0, 0.05, t.size)
    spec = S.label_spectrum([(t, white)])
    inner = spec["psd_rad2_per_hz"][2:-2]
    assert spec["segments"] == 2 * (4000 // 64) - 1
    assert inner.mean() == pytest.approx(0.05 ** 2 / (S.SPECTRUM_HZ / 2), rel=0.05)
    assert inner.max() < 2.5 * inner.min()
    # a sway: irregular frames (25-75 ms) of a 3 Hz sine
    ts = np.cumsum(rng.uniform(0.025, 0.075, 3000))
    tone = S.label_spectrum([(ts, 0.1 * np.sin(2 * np.pi * 3.0 * ts))])
    f = tone["freq_hz"]
    assert abs(f[np.argmax(tone["psd_rad2_per_hz"])] - 3.0) <= f[1]
    lo, *_, hi = S.band_psd(tone)
    mid = S.band_psd(tone)[3]          # the 2-4 Hz band holds the tone
    assert mid > 100 * max(lo, hi)
    # labels are clipped as for training: a constant offset beyond the limit is no power
    clipped = S.label_spectrum([(t, 1.0 + white)])
    assert clipped["psd_rad2_per_hz"].max() == pytest.approx(0.0, abs=1e-12)


def test_label_spectrum_bad_input():
    with pytest.raises(ConfigError, match="no run is 3.2 s long"):
        S.label_spectrum([(np.arange(10) * 0.05, np.zeros(10))])
    with pytest.raises(ConfigError, match="segment"):
        S.label_spectrum([(np.arange(100) * 0.05, np.zeros(100))], segment=4)


def test_spectrum_rows_compare_real_and_simulated():
    rng = np.random.default_rng(1)
    t = np.arange(2000) * 0.05
    real = {"pd": (t, 0.05 * np.sin(0.5 * t) + rng.normal(0, 0.03, t.size))}
    sim = {"pd": ("pd_train", [(t, 0.05 * np.sin(0.5 * t) + rng.normal(0, 0.01, t.size))])}
    rows = S.spectrum_rows(real, sim)
    assert [r["data"] for r in rows] == ["real", "simulated pd_train"]
    assert set(rows[0]) >= {"0-0.5 Hz", "6-10 Hz", "segments"}
    assert rows[1]["top band real / sim"] == pytest.approx(9.0, rel=0.25)   # (0.03 / 0.01)²
    assert rows[0]["top band real / sim"] is None          # every row has the column
    # a set shorter than one segment (the smoke profile's) is left out, not an error
    short = {"person": ("human_ccw", [(t[:40], np.zeros(40))])}
    assert S.spectrum_or_none(short["person"][1]) is None
    assert [r["data"] for r in S.spectrum_rows(real, short)] == ["real"]


def test_label_spectra_figure_has_labelled_log_axes():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lib.study import plots
    t = np.arange(400) * 0.05
    u = 0.05 * np.sin(t)
    fig = plots.label_spectra({"pd": (t, u)}, {"pd": ("pd_train", [(t, u)]), "person": ("human_ccw", [(t, u)])})
    axes = fig.axes
    assert len(axes) == 2 and all(ax.get_yscale() == "log" for ax in axes)
    assert all("Hz" in ax.get_xlabel() and "rad²/Hz" in ax.get_ylabel() for ax in axes)
    assert len(axes[0].lines) == 2 and len(axes[1].lines) == 1     # no real person run given
    plt.close(fig)

