"""The stereo camera: pinhole geometry (per lens, from the calibration), the red line's colour,
lighting, walls, determinism."""
import dataclasses
import itertools
import json
import math

import cv2
import numpy as np
import pytest

from lib import config
from lib.sim import calib
from lib.sim import camera as C
from lib.sim.camera import CALIBRATION, CAM_X, CY_LENS, LENS_Y, VARIED, Lighting, StereoCamera
from lib.sim.texture import paint_tape, tape_colours
from lib.study.realstats import in_tape_window
from lib.sim.track import Track, centerline_from_segments, load_track

cv2.setNumThreads(1)
R0, R1 = config.ROI_ROWS
PLAIN = Lighting()
"""Identity tone, no glare, shadows or noise: for exact geometry checks."""


@pytest.fixture(scope="module")
def straight():
    """A long oval: 10 m straights, the car at its start, centred on the line, heading along it."""
    track = Track(centerline_from_segments([("S", 10.0), ("L", 2.5, 180), ("S", 10.0), ("L", 2.5, 180)]),
                  name="long-oval", source="long-oval")
    # one tape colour (the left lens's, inside the detector's window) and no sheen, for exact
    # geometry: the calibrated patchy tape only partly passes the detector (test_tape_colours_...)
    # and its sheen pales the far tape out of the detector's window (test_tape_pales_...)
    seen = json.loads(calib.PATH.read_text())["tape"]["left"]   # the real tape's mean as seen
    flat = dataclasses.replace(CALIBRATION.look["left"], tape_hue_sd=0.0, tape_sat_sd=0.0, tape_val_sd=0.0,
                               tape_sat=seen["sat"]["mean"], tape_val=seen["val"]["mean"], sheen_k=0.0)
    cam = StereoCamera(track, bumper=False, calibration=dataclasses.replace(
        CALIBRATION, look={lens: flat for lens in LENS_Y}))
    return cam, (1.0, 0.0, 0.0)  # rear axle 1 m into the straight


def red_mask(frame):
    """The detector's HSV test (uint8 0/255), (H, W)."""
    return cv2.inRange(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV), config.HSV_LOWER, config.HSV_UPPER)


def reddish(frame):
    """Red tape pixels (R well above G and B) -> (all of them, the body without the 1 px rim where
    the tape blends with the grey floor, whose pixels fail the real detector too), bool (H, W)."""
    f = frame.astype(int)
    red = ((f[..., 2] > f[..., 1] + 20) & (f[..., 2] > f[..., 0] + 15)).astype(np.uint8)
    return red > 0, cv2.erode(red, np.ones((3, 3), np.uint8)) > 0


# --- geometry --------------------------------------------------------------------------------
def test_line_sits_where_the_pinhole_model_puts_it(straight):
    cam, pose = straight
    centroids = {}
    for lens in ("left", "right"):
        frame = cam.render(*pose, lens, PLAIN)
        m = red_mask(frame)[R0:R1] > 0   # the fixture's tape is one colour, inside the window
        rows = np.nonzero(m.sum(axis=1) >= 3)[0]
        v = rows + R0
        cy = CY_LENS[lens]
        # the line crosses the whole ROI, except within 20 rows of the horizon (there far tape
        # fades, as in a real camera; for the left lens those rows are above the ROI)
        assert len(rows) > 0.9 * (R1 - max(R0, cy + 20))
        measured = np.array([np.nonzero(m[r])[0].mean() for r in rows])
        # a floor point LENS_Y to the lens's right at depth Z = FY h / (v - cy): u = CX + FX LENS_Y / Z
        predicted = C.CX + C.FX * LENS_Y[lens] * (v - cy) / (C.FY * C.CAM_HEIGHT)
        err = np.abs(measured - predicted)
        assert err[v >= C.MIP_ROWS[2] + cy - C.CY].max() < 1.0  # rows from the 5-20 mm texture levels
        assert err.max() < 2.0                                    # the farthest rows read 40-80 mm texels
        det = red_mask(frame)[R0:R1] > 0
        centroids[lens] = np.nonzero(det)[1].mean()
        # the detector's centroid: the left lens sees the line right of centre, the right lens left
        # of it, by ≈ (B/2)/h times the width-weighted mean of (v - cy) over the ROI's floor rows
        # (≈ 121 px left, ≈ 104 px right, whose horizon is ≈ 20.7 px lower) ≈ 33 / 27 px
        t = np.arange(max(R0, int(cy) + 1), R1) - cy
        shift = LENS_Y[lens] / C.CAM_HEIGHT * np.sum(t * t) / np.sum(t)
        assert centroids[lens] - 320 == pytest.approx(shift, abs=3)
    assert centroids["left"] > 320 > centroids["right"]


def test_lateral_offset_and_heading_move_the_line_the_right_way(straight):
    cam, (x, y, yaw) = straight

    def cx(**kw):
        pose = dict(x=x, y=y, yaw=yaw) | kw
        m = red_mask(cam.render(pose["x"], pose["y"], pose["yaw"], "left", PLAIN))[R0:R1]
        return np.nonzero(m)[1].mean()

    base = cx()
    assert cx(y=0.1) > base + 20     # car left of the line: the line moves right in the image
    assert cx(y=-0.1) < base - 20
    assert cx(yaw=0.1) > base + 20   # car turned left: the line moves right
    # the car is pointed by the rear axle: a lens CAM_X ahead, so a yaw turns the view about it
    assert StereoCamera.lens_pose(0.0, 0.0, math.pi / 2, "left") == pytest.approx((-LENS_Y["left"], CAM_X))


def test_project_and_homography_agree(straight):
    cam, pose = straight
    M = cam.homography(*pose, "right")
    X, Y = np.array([2.0, 3.5, 1.2]), np.array([0.3, -0.4, 0.0])
    u, v, z = cam.project(X, Y, 0.0, *pose, "right")
    col, row = cam.texture.to_px(X, Y)
    back = M @ np.stack([u, v - C.FIRST_FLOOR_ROW["right"], np.ones_like(u)])
    assert np.allclose(back[:2] / back[2], [col, row], atol=1e-6)
    assert np.allclose(z, X - (pose[0] + CAM_X), atol=1e-9)


def test_walls_horizon_and_crop():
    cam = StereoCamera("paper")
    xa, ya, xb, yb = cam.texture.room
    x, y = xb - 3.0 - CAM_X, (ya + yb) / 2  # facing the +x wall, 3 m from the lens
    end = cam.floor_end(x, y, 0.0)
    assert end[320] == pytest.approx(C.CY + C.FY * C.CAM_HEIGHT / 3.0, abs=0.05)
    frame = cam.render(x, y, 0.0, "left", PLAIN)
    assert (frame[:C.WALL_ROW0] == frame[0, 0]).all()  # the plain upper wall
    assert not red_mask(frame)[:C.FIRST_FLOOR_ROW["left"]].any()
    # the right lens's horizon is lower: its plain wall reaches further down, by the same shift
    right = cam.render(x, y, 0.0, "right", PLAIN)
    drop = int(round(CY_LENS["right"] - C.CY))
    assert (right[:C.WALL_ROW0 + drop] == right[0, 0]).all() and C.FIRST_FLOOR_ROW["right"] == math.floor(CY_LENS["right"]) + 1
    assert cam.floor_end(x, y, 0.0, "right")[320] == pytest.approx(CY_LENS["right"] + C.FY * C.CAM_HEIGHT / 3.0,
                                                                   abs=0.05)
    # along the paper track the floor meets the walls ~10 % down the 224x224 crop, as in the
    # real frames (docs/REFERENCE.md: 10-15 %)
    t = cam.track
    fracs = []
    for s in np.arange(0, t.length, 0.5):
        px, py, h = t.pose(s)
        fracs.append((np.median(cam.floor_end(px - CAM_X * math.cos(h), py - CAM_X * math.sin(h), h)) - 180) / 180)
    assert 0.07 <= np.median(fracs) <= 0.16
    # outside the room there are no walls to draw, but the frame still renders
    assert cam.render(xb + 5, y, 0.0).shape == (360, 640, 3)


def test_bumper_only_in_the_left_lens_at_the_bottom_right():
    with_b, without = StereoCamera("paper"), StereoCamera("paper", bumper=False)
    x, y, h = load_track("paper").pose(3.0)
    for lens in ("left", "right"):
        diff = np.abs(with_b.render(x, y, h, lens).astype(int) - without.render(x, y, h, lens)).sum(axis=2) > 30
        if lens == "right":
            assert not diff.any()
        else:
            ys, xs = np.nonzero(diff)
            assert ys.min() >= 340 and xs.min() >= 340 and diff.sum() > 2000


# --- colour and lighting ----------------------------------------------------------------------
def test_tape_colours_follow_the_real_distribution_per_lens():
    """The tape's per-texel colours: the real per-lens HSV means, and about the real share inside
    the authors' window (left ≈ 0.71, right ≈ 0.46), under constant lighting and on average over
    the corners of the lighting box (never all of it, never none of it at the box's centre)."""
    noise = np.random.default_rng(0).standard_normal((4000, 3)).astype(np.float32)
    lo_cast, hi_cast = VARIED["cast"]
    for lens in ("left", "right"):
        look = CALIBRATION.look[lens]
        bgr = tape_colours(noise, look)[None]
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)[0].astype(float)
        hue = np.where(hsv[:, 0] < 90, hsv[:, 0] + 180, hsv[:, 0])
        assert hue.mean() == pytest.approx(look.tape_hue, abs=0.5)
        assert hsv[:, 1].mean() == pytest.approx(look.tape_sat, abs=2) and hsv[:, 2].mean() == pytest.approx(
            look.tape_val, abs=2)
        assert in_tape_window(hsv).mean() == pytest.approx(look.tape_share_in_window, abs=0.08)
        shares = []
        for b, c, g, cb, cg, cr in itertools.product(VARIED["brightness"], VARIED["contrast"], VARIED["gamma"],
                                                     *[(1 + lo_cast, 1 + hi_cast)] * 3):
            light = Lighting(brightness=b, contrast=c, gamma=g, cast=(cb, cg, cr))
            shares.append(in_tape_window(cv2.cvtColor(light.apply(bgr), cv2.COLOR_BGR2HSV)).mean())
        assert max(shares) < 0.95 and np.mean(shares) == pytest.approx(look.tape_share_in_window, abs=0.15)
    assert CALIBRATION.look["right"].tape_share_in_window < CALIBRATION.look["left"].tape_share_in_window


@pytest.mark.parametrize("lighting", ["constant", "varied"])
def test_rendered_red_line_falls_in_the_detector_range(lighting):
    cam = StereoCamera("paper")
    t = cam.track
    rng = config.make_rng(3, "test-lighting")
    passed = body = 0
    for i, s in enumerate(np.linspace(0.5, t.length - 0.5, 5)):
        light = Lighting.sample(rng) if lighting == "varied" else Lighting.constant()
        x, y, h = t.pose(s, 0.05 * (-1) ** i)
        frame = cam.render(x - CAM_X * math.cos(h), y - CAM_X * math.sin(h), h, "left", light, rng)
        roi = frame[R0:R1]
        (red, tape), hits = reddish(roi), red_mask(roi) > 0
        assert tape.sum() > (1500 if lighting == "constant" else 1000)  # dim lightings: less of it is reddish
        share = (hits & tape).sum() / tape.sum()
        assert 0.1 < share < 0.98       # per frame: the sheen pales a view of far tape more
        passed, body = passed + (hits & tape).sum(), body + tape.sum()
        near = cv2.dilate(red.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        assert (hits & ~near).sum() < 0.01 * tape.sum()  # nothing but the tape looks like it
    if lighting == "constant":
        # the patchy, sheened tape: over the frames about the real share of its body passes the
        # detector (the real left lens's core: calibration tape.left, 0.71)
        assert passed / body == pytest.approx(CALIBRATION.look["left"].tape_share_in_window, abs=0.1)


def test_lighting_is_seeded_strong_and_switchable(straight):
    cam, pose = straight
    assert (Lighting.constant().lut()[0] == np.arange(256)[:, None]).all()
    a, b = Lighting.sample(config.make_rng(5, "l")), Lighting.sample(config.make_rng(5, "l"))
    assert a == b and a != Lighting.sample(config.make_rng(6, "l"))
    means = [cam.render(*pose, "left", Lighting.sample(config.make_rng(k, "l"))).mean() for k in range(8)]
    assert np.std(means) > 6  # the varied lighting matters
    const = cam.render(*pose, "left", rng=config.make_rng(2, "n"))
    assert np.array_equal(const, cam.render(*pose, "left", Lighting.constant(), config.make_rng(2, "n")))


def test_glare_is_a_mirror_image_of_world_fixed_lights(straight):
    cam, (x, y, yaw) = straight
    lx, ly = cam.lens_pose(x, y, yaw, "left")
    light = Lighting(glare=200.0, glare_spacing=12.0, glare_offset=(lx + 12.0, ly), ceiling=2.8)
    for ahead in (0.0, 1.0):  # drive 1 m towards the light: its reflection moves down the image
        frame = cam.render(x + ahead, y, yaw, "left", light)
        d = 12.0 - ahead
        v = int(round(C.CY + C.FY * (C.CAM_HEIGHT + 2.8) / d))
        u = int(round(C.CX))  # the light is straight ahead of the lens
        added = frame.astype(int) - cam.render(x + ahead, y, yaw, "left")
        assert frame[v, u].min() >= 250  # a saturated core
        ys, xs = np.nonzero(added.max(axis=2) > 60)
        assert abs(ys.mean() - v) < 2 and abs(xs.mean() - u) < 2


def test_rendering_is_deterministic_for_a_seed(straight):
    cam, pose = straight
    light = Lighting.sample(config.make_rng(1, "l"))
    f1 = cam.render(*pose, "right", light, config.make_rng(9, "noise"))
    f2 = cam.render(*pose, "right", light, config.make_rng(9, "noise"))
    f3 = cam.render(*pose, "right", light, config.make_rng(10, "noise"))
    assert f1.dtype == np.uint8 and f1.shape == (360, 640, 3)
    assert np.array_equal(f1, f2) and not np.array_equal(f1, f3)
    x, y, h = load_track("oval").pose(1.0)
    a = StereoCamera("oval", seed=0).render_stereo(x, y, h, light)
    b = StereoCamera("oval", seed=0).render_stereo(x, y, h, light)
    c = StereoCamera("oval", seed=1).render(x, y, h, "left")
    assert all(np.array_equal(p, q) for p, q in zip(a, b))
    assert not np.array_equal(StereoCamera("oval", seed=0).render(x, y, h, "left"), c)
    with pytest.raises(ValueError, match="lens"):
        cam.render(*pose, "middle")


def test_camera_views_match_a_fresh_camera():
    """camera_views uses the cached camera_for yet renders what a fresh StereoCamera would."""
    track = load_track("oval")
    for lighting, seed in (("constant", 0), ("varied", 4)):
        views = C.camera_views("oval", s_frac=0.6, lighting=lighting, seed=seed)
        cam = StereoCamera(track, seed=seed)
        light = (Lighting.constant() if lighting == "constant"
                 else Lighting.sample(config.make_rng(seed, "lighting")))
        pose = track.pose(0.6 * track.length)
        for lens in ("left", "right"):
            np.testing.assert_array_equal(views[lens], cam.render(*pose, lens=lens, lighting=light))
