"""The detector-noise study: the noisy PD, the jitter statistic, the matched sigma."""
from __future__ import annotations

import numpy as np
import pytest

from lib import config
from lib.control.pd import PDController, pd_step
from lib.errors import ConfigError
from lib.sim.camera import camera_views
from lib.sim.world import Observation
from lib.study import detector_noise as dn


def _frames(n: int = 6) -> list:
    return [camera_views("paper", s_frac=f)["left"] for f in np.linspace(0.1, 0.4, n)]


def _commands(ctrl, frames) -> list[float]:
    ctrl.reset()
    return [ctrl(Observation(0.04 * k, f, None, None)) for k, f in enumerate(frames)]


def test_zero_noise_is_the_authors_pd():
    frames = _frames()
    assert _commands(dn.NoisyPD(0.0), frames) == _commands(PDController(), frames)


def test_noise_is_seeded_and_changes_the_commands():
    frames = _frames()
    a, b = _commands(dn.NoisyPD(3.0, seed=1), frames), _commands(dn.NoisyPD(3.0, seed=1), frames)
    assert a == b                                             # reset restarts the stream
    assert a != _commands(dn.NoisyPD(3.0, seed=2), frames)
    assert a != _commands(PDController(), frames)
    ctrl = dn.NoisyPD(3.0, seed=1)
    _commands(ctrl, frames)
    noise = np.array(ctrl.e_used_px) - np.array(ctrl.e_frame_px)
    assert len(noise) == len(frames) and np.all(noise != 0) and ctrl.t_s[1] == pytest.approx(0.04)
    assert ctrl.e_kept_px == []                                            # stored=False
    # the commands are the PD law on the e it received (the frame's e plus the noise)
    e_prev, expect = 0.0, []
    for e in ctrl.e_used_px:
        expect.append(pd_step(e, e_prev, ctrl.kp, ctrl.kd, ctrl.literal_ts, limit=ctrl.limit))
        e_prev = e
    assert np.allclose(_commands(dn.NoisyPD(3.0, seed=1), frames), expect)


def test_stored_format_is_measured_alongside():
    frames = _frames(4)
    ctrl = dn.NoisyPD(2.0, seed=5, stored=True)
    commands = _commands(ctrl, frames)
    assert commands == _commands(dn.NoisyPD(2.0, seed=5), frames)   # the PD law is unchanged
    assert len(ctrl.e_kept_px) == 4 and np.all(np.isfinite(ctrl.e_kept_px))
    # the stored format moves e by a few px at most, never to another line
    assert np.max(np.abs(np.subtract(ctrl.e_kept_px, ctrl.e_frame_px))) < 15


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), 51.0, "three", None])
def test_bad_sigma_is_one_clear_error(bad):
    with pytest.raises(ConfigError, match="detector noise: sigma"):
        dn.NoisyPD(bad)


def test_e_jitter_of_white_noise_and_gaps():
    rng = np.random.default_rng(0)
    t = np.arange(20000) * 0.04
    e = 5.0 * rng.standard_normal(t.size)
    # the second difference of white noise has sd sigma * sqrt(1.5)
    assert dn.e_jitter(e, t) == pytest.approx(5.0 * np.sqrt(1.5), rel=0.03)
    # a slow ramp adds nothing; a jump across a gap longer than 60 ms is not counted
    ramp = np.linspace(0, 50, t.size)
    assert dn.e_jitter(ramp, t) == pytest.approx(0.0, abs=1e-9)
    zigzag = np.where(np.arange(t.size) % 2, 100.0, 0.0)
    assert dn.e_jitter(zigzag, t) == pytest.approx(1.4826 * 100.0)
    gapped = np.cumsum(np.where(np.arange(t.size) % 2, 0.1, 0.04))   # every triple spans a gap
    assert np.isnan(dn.e_jitter(zigzag, gapped))
    assert np.isnan(dn.e_jitter([1.0, 2.0], [0.0, 0.04]))
    with pytest.raises(ConfigError, match="2 errors and 3 stamps"):
        dn.e_jitter([1.0, 2.0], [0.0, 0.04, 0.08])


def test_matched_sigma_interpolates_inside_the_sweep_only():
    rows = [{"sigma_px": s, "e_stored_jitter_px": j} for s, j in ((0.0, 0.5), (2.0, 2.5), (4.0, 4.5))]
    assert dn.matched_sigma(rows, 3.5) == pytest.approx(3.0)
    assert dn.matched_sigma(rows, 0.5) == pytest.approx(0.0)
    assert dn.matched_sigma(rows, 5.0) is None and dn.matched_sigma(rows, float("nan")) is None
    rows[1]["e_stored_jitter_px"] = 0.4                          # not increasing: no reading
    assert dn.matched_sigma(rows, 3.5) is None


def test_noise_run_measures_what_the_pd_received():
    quiet, noisy = dn.noise_run(0.0, seconds=3.0), dn.noise_run(4.0, seconds=3.0)
    assert quiet["e_stored_jitter_px"] == quiet["e_frame_jitter_px"]
    assert noisy["e_used_jitter_px"] > 2.0 + quiet["e_used_jitter_px"]
    assert noisy["e_stored_jitter_px"] > noisy["e_frame_jitter_px"] + 2.0
    assert noisy["mean_abs_rate"] > quiet["mean_abs_rate"]
    t, u = noisy["labels"]
    assert len(t) == len(u) == noisy["n"] > 40 and np.all(np.abs(u) <= config.STEER_LIMIT)
    row = dn.pooled_row([quiet, noisy])
    assert row["n"] == quiet["n"] + noisy["n"] and len(row["runs"]) == 2
    assert min(quiet["std"], noisy["std"]) <= row["std"] <= max(quiet["std"], noisy["std"])


def test_band_ratios_of_white_labels():
    rng = np.random.default_rng(3)
    t = np.arange(4000) * 0.05
    loud = [(t, 0.1 * rng.standard_normal(t.size))]
    soft = [(t, 0.05 * rng.standard_normal(t.size))]
    ratios = dn.band_ratios(loud, soft)
    assert [r["band_hz"] for r in ratios][0] == "0-0.5" and len(ratios) == 6
    assert all(r["real_over_sim"] == pytest.approx(4.0, rel=0.25) for r in ratios)
    assert dn.band_ratios(loud, [(t[:10], t[:10])]) == []


def test_table_puts_the_real_run_last():
    row = {"sigma_px": 2.0, "e_used_jitter_px": 2.5, "e_stored_jitter_px": 2.8, "e_frame_jitter_px": 1.4,
           "mean_abs_rate": 0.5,
           "ac_0.2s": 0.9, "std": 0.1, "n": 10}
    real = {"mean_abs_rate": 0.72, "ac_0.2s": 0.8, "std": 0.13, "n": 786}
    out = dn.table([row, {**row, "matched": True}], real, {"pd": 3.7})
    assert [r["source"] for r in out] == ["simulated PD", "simulated PD (matched)", "real PD run"]
    assert out[-1]["e_stored_jitter_px"] == 3.7 and out[-1]["e_received_jitter_px"] is None
    assert out[-1]["noise_sigma_px"] is None and out[0]["e_stored_no_noise_jitter_px"] == 1.4


def test_seconds_for_profiles():
    assert dn.seconds_for(config.get_profile("default")) == pytest.approx(900 * config.DT / 2)
    assert dn.seconds_for(config.get_profile("smoke")) == pytest.approx(2.4)


def test_band_table_columns():
    rng = np.random.default_rng(4)
    t = np.arange(2000) * 0.05
    real = (t, 0.1 * rng.standard_normal(t.size))
    quiet = {"sigma_px": 0.0, "runs": [(t, 0.05 * rng.standard_normal(t.size))]}
    match = {"sigma_px": 2.5, "matched": True, "runs": [(t, 0.1 * rng.standard_normal(t.size))]}
    rows = dn.band_table([quiet, match], real)
    assert list(rows[0]) == ["band_hz", "real / noiseless", "real / matched"] and len(rows) == 6
    assert all(r["real / noiseless"] > 2 * r["real / matched"] for r in rows)
    assert dn.band_table([quiet, match], None) == [] and list(dn.band_table([quiet], real)[0]) == [
        "band_hz", "real / noiseless"]


def test_study_without_real_data_has_no_matched_run():
    out = dn.study(seconds=2.0, real_root=None, sigmas=(0.0, 3.0))
    assert [r["sigma_px"] for r in out["rows"]] == [0.0, 3.0]
    assert out["real_jitter"] == {} and out["matched_sigma_px"] is None
    with pytest.raises(ConfigError, match="no sigmas"):
        dn.sweep(())


def test_real_e_jitter_and_matched_run(real_root):
    jitter = dn.real_e_jitter(real_root)
    assert set(jitter) == {"pd", "person"} and all(2.0 < v < 8.0 for v in jitter.values())
    rows = dn.sweep((0.0, 6.0), seconds=4.0)
    run = dn.matched_run(rows, jitter["pd"], seconds=4.0)
    assert run["matched"] and 0.0 < run["sigma_px"] < 6.0


def test_figure_with_and_without_the_real_run():
    import matplotlib
    matplotlib.use("Agg")
    from lib.study import plots

    rng = np.random.default_rng(5)
    t = np.arange(800) * 0.05
    def row(sigma, matched=False):
        return {"sigma_px": sigma, "e_stored_jitter_px": 1.5 + sigma, "mean_abs_rate": 0.3 + 0.1 * sigma,
                "ac_0.2s": 0.93 - 0.01 * sigma, "runs": [(t, 0.1 * rng.standard_normal(t.size))],
                **({"matched": True} if matched else {})}
    rows = [row(0.0), row(2.0), row(4.0), row(2.2, matched=True)]
    real = {"mean_abs_rate": 0.72, "ac_0.2s": 0.80}
    fig = plots.detector_noise(rows, real, 3.7, (t, 0.1 * rng.standard_normal(t.size)))
    axes = fig.axes
    assert len(axes) == 3 and all(ax.get_xlabel() and ax.get_ylabel() for ax in axes)
    assert "rad/s" in axes[0].get_ylabel() and "Hz" in axes[2].get_xlabel()
    assert len(axes[2].lines) == 3                       # real, noiseless, matched spectra
    bare = plots.detector_noise(rows[:3], None, None, None)
    assert len(bare.axes[2].lines) == 1                  # only the noiseless run's spectrum
