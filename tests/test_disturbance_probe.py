"""The disturbance probe: each disturbance does what it says; the signature reads a roll."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from lib.errors import ConfigError
from lib.sim.camera import camera_views
from lib.study import disturbance_probe as dp


@pytest.fixture(scope="module")
def frame():
    return camera_views("paper", s_frac=0.3)["left"]


@pytest.mark.parametrize("kind", dp.KINDS)
def test_level_zero_is_the_frame_and_draws_are_seeded(frame, kind):
    assert np.array_equal(dp.disturb(frame, kind, 0.0, np.random.default_rng(0)), frame)
    a = dp.disturb(frame, kind, 0.2, np.random.default_rng(1))
    b = dp.disturb(frame, kind, 0.2, np.random.default_rng(1))
    c = dp.disturb(frame, kind, 0.2, np.random.default_rng(2))
    assert a.shape == frame.shape and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_chroma_noise_has_its_std(frame):
    mid = np.full((360, 640, 3), 128, np.uint8)
    out = dp.disturb(mid, "chroma", 6.0, np.random.default_rng(0)).astype(float) - 128
    assert out.std() == pytest.approx(6.0, rel=0.02) and abs(out.mean()) < 0.1


def test_tape_saturation_touches_the_red_tape_only(frame):
    out = dp.disturb(frame, "tape_saturation", 0.3, np.random.default_rng(0))
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    red = ((hsv[..., 0] >= 140) | (hsv[..., 0] <= 10)) & (hsv[..., 1] > 25)
    changed = np.any(out != frame, axis=2)
    assert changed[red].mean() > 0.5
    # outside the red window only the HSV round trip's rounding moves a pixel, by a level or two
    assert np.abs(out[~red].astype(int) - frame[~red]).max() <= 3


def test_roll_rotates_about_the_centre():
    img = np.zeros((360, 640, 3), np.uint8)
    img[:, 318:322] = 255                                   # a vertical bar through the centre
    out = dp.disturb(img, "roll", 5.0, np.random.default_rng(0))
    angle = np.random.default_rng(0).normal(0.0, 5.0)       # the draw disturb made, degrees
    cols = [np.flatnonzero(out[r, :, 0] > 128).mean() for r in (40, 320)]
    # counter-clockwise by angle: the bar's top leans left, its foot right
    assert cols[1] - cols[0] == pytest.approx(280 * np.tan(np.radians(angle)), abs=1.0)
    assert out[180, 318:322, 0].min() > 128                 # the centre stays on the bar


def test_bad_kind_and_level(frame):
    with pytest.raises(ConfigError, match="disturbance 'blur'"):
        dp.disturb(frame, "blur", 1.0, np.random.default_rng(0))
    for bad in (float("nan"), -1.0, "much", None):
        with pytest.raises(ConfigError, match="disturbance roll: level"):
            dp.disturb(frame, "roll", bad, np.random.default_rng(0))


def test_signature_sees_a_roll_move_both_rows_together():
    frames = [camera_views("paper", s_frac=0.10 + 0.0005 * k)["left"] for k in range(40)]   # a straight
    stamps = np.arange(len(frames)) * 0.04
    still = dp.signature(dp.disturbed_crops(np.stack(frames), None), stamps)
    shaken = dp.signature(dp.disturbed_crops(np.stack(frames), "roll", 1.5, seed=3), stamps)
    assert still["frames"] == shaken["frames"] == 40
    assert shaken["e_jitter_px"] > still["e_jitter_px"]
    assert shaken["r_centre310_350"] > 0.5


def test_cli_bad_frames_is_one_line(capsys):
    assert dp._cli(["--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --frames 1") and err.count("\n") == 1


def test_signature_needs_three_frames_with_a_stamp_each(frame):
    crops = dp.disturbed_crops(np.stack([frame] * 3), None)
    with pytest.raises(ConfigError, match="signature: 2 frames and 2 stamps"):
        dp.signature(crops[:2], [0.0, 0.04])
    with pytest.raises(ConfigError, match="signature: 3 frames and 2 stamps"):
        dp.signature(crops, [0.0, 0.04])
