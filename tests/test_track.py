"""Tracks: loading, the built-in tracks, rejection of bad files, geometry against circles."""
import json
import math

import numpy as np
import pytest

from lib.errors import RacecarError, TrackError
from lib.sim.track import (BUILTIN_TRACKS, CAR_MIN_RADIUS, MIN_RADIUS, Track,
                           centerline_from_segments, load_track, read_track_file)


def circle(radius, n=48, cx=0.0, cy=0.0, ccw=True):
    """n points on a circle, counter-clockwise (or clockwise) from angle 0."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False) * (1 if ccw else -1)
    return np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a)], axis=1).tolist()


def write(tmp_path, content, name="t.json"):
    path = tmp_path / name
    if isinstance(content, (bytes, bytearray)):
        path.write_bytes(content)
    else:
        path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


# --- built-in tracks -------------------------------------------------------------------------
def test_builtins_load_by_name_and_meet_their_specs():
    assert {"paper", "oval", "kidney"} <= set(BUILTIN_TRACKS)
    for name in BUILTIN_TRACKS:
        t = load_track(name)
        assert t.name == name and load_track(name) is t  # cached
        assert MIN_RADIUS <= t.min_radius and 15 <= t.length <= 25
        assert load_track(BUILTIN_TRACKS[name]).key == t.key  # by path too
    paper, oval = load_track("paper"), load_track("oval")
    assert 1.2 <= paper.min_radius <= 1.6
    assert oval.min_radius >= 2.0
    assert CAR_MIN_RADIUS == pytest.approx(0.918, abs=1e-3)


@pytest.mark.parametrize("name", ["paper", "kidney"])
def test_both_directions_turn_both_ways_in_different_proportions(name):
    t = load_track(name)
    r = t.reversed()
    assert r.orientation == -t.orientation and r.length == pytest.approx(t.length)
    assert r.min_radius == pytest.approx(t.min_radius) and r.key == t.key
    for tr in (t, r):
        k = tr.curvatures
        left, right = np.mean(k > 0.2), np.mean(k < -0.2)
        assert left > 0.05 and right > 0.05 and abs(left - right) > 0.2
    # the reversed track is the same curve run backwards: s -> length - s, heading + pi
    for s in (0.3, 5.0, 12.7):
        assert np.allclose(r.point(s), t.point(t.length - s), atol=1e-9)
        assert abs(math.remainder(r.heading(s) - t.heading(t.length - s) - math.pi, 2 * math.pi)) < 1e-6
        assert r.curvature(s) == pytest.approx(-t.curvature(t.length - s), abs=1e-6)
    assert r.project(*t.point(7.0))[0] == pytest.approx(t.length - 7.0, abs=1e-6)


def test_load_track_accepts_a_track_and_unknown_names_fail():
    t = load_track("oval")
    assert load_track(t) is t
    with pytest.raises(TrackError, match="no such track file.*paper"):
        load_track("nonexistent-track")


# --- geometry against circles ----------------------------------------------------------------
@pytest.mark.parametrize("ccw", [True, False])
def test_circle_length_curvature_offset_heading(ccw):
    R = 3.0
    t = Track(circle(R, ccw=ccw), name="circle", source="circle")
    sign = 1 if ccw else -1
    assert t.orientation == sign
    assert t.length == pytest.approx(2 * math.pi * R, rel=1e-4)
    assert np.allclose(t.curvatures, sign / R, rtol=2e-3)  # spline through 48 points
    assert t.min_radius == pytest.approx(R, rel=2e-3)
    for a in np.linspace(0.1, 6.0, 7):
        for d in (-0.4, 0.0, 0.25):
            x, y = (R + d) * math.cos(a), (R + d) * math.sin(a)
            s, off = t.project(x, y)
            assert off == pytest.approx(-sign * d, abs=1e-4)  # outside is right of a ccw tangent
            assert s == pytest.approx((a if ccw else 2 * math.pi - a) * R, abs=1e-3)
            assert t.project(x, y, hint=s + 0.3) == pytest.approx((s, off), abs=1e-9)
            h = t.heading(s)
            assert abs(math.remainder(h - (a + sign * math.pi / 2), 2 * math.pi)) < 1e-3
            assert t.curvature(s) == pytest.approx(sign / R, rel=2e-3)
            assert np.allclose(t.point(s), (R * math.cos(a), R * math.sin(a)), atol=1e-4)
    xs = np.array([3.2, -2.9, 0.1]); ys = np.array([0.1, 0.5, -3.3])
    s_many, off_many = t.project_many(xs, ys)
    assert np.allclose(np.c_[s_many, off_many], [t.project(x, y) for x, y in zip(xs, ys)])
    assert np.allclose(np.hypot(xs, ys) - R, -sign * off_many, atol=1e-4)
    x, y, h = t.pose(1.0, offset=0.2)
    assert t.project(x, y) == pytest.approx((1.0, 0.2), abs=1e-4)
    assert t.point(1.0 + t.length) == pytest.approx(t.point(1.0))  # periodic


def test_hint_far_from_the_answer_still_finds_the_nearest_point():
    t = load_track("paper")
    x, y = t.point(15.0)
    assert t.project(x, y, hint=2.0)[0] == pytest.approx(15.0, abs=1e-3)


def test_segments_tool_and_closed_files(tmp_path):
    pts = centerline_from_segments([("L", 2.0, 360)], step=0.2)
    t = Track(pts, source="seg")
    assert t.min_radius == pytest.approx(2.0, rel=1e-3) and len(pts) == 63
    closed = circle(2.5) + [circle(2.5)[0]]  # the last point repeats the first: accepted
    t2 = read_track_file(write(tmp_path, {"centerline": closed}))
    assert t2.name == "t" and len(t2.points) == 48
    assert (t2.lane_width, t2.line_width, t2.border_width) == (0.9, 0.05, 0.04)
    with pytest.raises(TrackError, match="segment"):
        centerline_from_segments([("Q", 1.0)])


# --- rejections ------------------------------------------------------------------------------
def peanut():
    """Two lobes whose necks pass 0.4 m apart: a curvature-valid but overlapping track."""
    lobe = [("R", 1.2, 60), ("L", 1.6, 300), ("R", 1.2, 60)]
    return centerline_from_segments(lobe + lobe, step=0.2, blend=0.3).tolist()


BAD = {
    "not_json": ("{centerline: [", "not JSON"),
    "not_object": ([[0, 0], [1, 0], [1, 1], [0, 1]], "JSON object"),
    "no_centerline": ({"lane_width": 0.9}, "missing the required key 'centerline'"),
    "centerline_not_list": ({"centerline": "circle"}, "must be a list"),
    "point_not_pair": ({"centerline": [[0, 0], [1, 0, 2], [1, 1], [0, 1]]}, "point 1 is not an"),
    "point_strings": ({"centerline": [[0, 0], ["1", 0], [1, 1], [0, 1]]}, "point 1 is not an"),
    "point_bool": ({"centerline": [[0, 0], [True, 0], [1, 1], [0, 1]]}, "point 1 is not an"),
    "nan": ('{"centerline": [[0, 0], [NaN, 0], [1, 1], [0, 1]]}', "point 1 is not finite"),
    "three_points": ({"centerline": [[0, 0], [5, 0], [2, 4]]}, "at least 4"),
    "repeated_point": ({"centerline": [[0, 0], [5, 0], [5, 0], [5, 5], [0, 5]]}, "coincide"),
    "negative_width": ({"centerline": circle(3), "lane_width": -0.9}, "lane_width must be a positive"),
    "zero_width": ({"centerline": circle(3), "line_width": 0}, "line_width must be a positive"),
    "width_string": ({"centerline": circle(3), "border_width": "4cm"}, "border_width must be a number"),
    "fat_line": ({"centerline": circle(3), "line_width": 0.5}, "less than half the lane_width"),
    "bad_name": ({"centerline": circle(3), "name": 3}, "'name' must be"),
    "figure_eight": ({"centerline": [[4 * math.cos(a), 2 * math.sin(2 * a)]
                                     for a in np.linspace(0, 2 * np.pi, 40, endpoint=False)]},
                     "crosses itself"),
    "too_tight": ({"centerline": circle(0.8)}, r"curvature radius 0\.80 m .* below the 1\.00 m"),
    "lane_edges": ({"centerline": circle(1.2), "lane_width": 2.4}, "lane edges cross themselves"),
    "overlap": ({"centerline": peanut()}, "comes within 0.4"),
    # what the simulator cannot hold (issue 15): refused before anything big is allocated
    "texture_30m": ({"centerline": circle(30)}, r"floor texture of .* over the 512 MiB budget"),
    "texture_100m": ({"centerline": circle(100)}, r"over the 512 MiB budget"),
    "radius_1e4": ({"centerline": circle(1e4)}, r"beyond the ±1000 m coordinate range"),
    "offset_1e12": ({"centerline": circle(3, cx=1e12)}, r"beyond the ±1000 m coordinate range"),
    "too_many_points": ({"centerline": circle(3, n=10_001)}, r"10001 centerline points, over the 10000"),
    "too_long": ({"centerline": [[0, 0], [900, 0], [900, 900], [0, 900]] * 2},
                 r"long, over the 2000 m maximum"),
    "wide_lane": ({"centerline": circle(3), "lane_width": 6.0}, r"over the 5 m maximum"),
    "int_400_digits": ('{"centerline": [[' + "9" * 400 + ', 0], [1, 0], [1, 1], [0, 1]]}',
                       "point 0 is not a finite number"),
    "width_400_digits": ('{"centerline": [[0, 0], [3, 0], [3, 3], [0, 3]], "lane_width": '
                         + "9" * 400 + "}", "lane_width is not a finite number"),
    "int_5000_digits": ('{"centerline": [[' + "9" * 5000 + ', 0], [1, 0], [1, 1], [0, 1]]}',
                        "not a usable JSON file"),
    "deep_nesting": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    "deep_centerline": ('{"centerline": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested too deeply"),
    "huge_file": ('{"centerline": [[0, 0], [3, 0], [3, 3], [0, 3]], "pad": "' + "x" * 1_000_000 + '"}',
                  "over the 1000000 byte maximum"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_are_rejected_with_one_line_naming_the_file(tmp_path, case):
    content, pattern = BAD[case]
    path = write(tmp_path, content, f"{case}.json")
    with pytest.raises(TrackError, match=pattern) as info:
        load_track(path)
    msg = str(info.value)
    assert msg.startswith(str(path)) and "\n" not in msg
    assert isinstance(info.value, RacecarError)


def test_size_limits_are_checked_before_allocating(tmp_path):
    """A 200 000-point or 100 m track fails in well under a second, the budget sits between a
    usable and a too large floor, and the estimate matches the texture actually built."""
    import time

    from lib.sim import texture

    t0 = time.perf_counter()
    for pts in (circle(5, n=200_000), circle(100), circle(1e4), circle(3, cx=1e12)):
        with pytest.raises(TrackError):
            Track(pts, source="big")
    assert time.perf_counter() - t0 < 2.0
    ok = Track(circle(8))                                   # 8 m radius: within the budget
    est = texture.texture_bytes(ok.bounds, ok.lane_width, ok.border_width)
    assert est <= texture.TEXTURE_BUDGET_BYTES
    paper = load_track("paper")
    h, w = texture.texture_shape(paper.bounds, paper.lane_width, paper.border_width)
    img = texture.floor_texture(paper).image
    assert img.shape[:2] == (h, w)


def test_unreadable_files(tmp_path):
    with pytest.raises(TrackError, match="not a text"):
        read_track_file(write(tmp_path, b"\xff\xfe\x00\x81garbage", "bin.json"))
    with pytest.raises(TrackError, match="cannot read"):
        read_track_file(tmp_path / "missing.json")
    with pytest.raises(TrackError, match="cannot read"):
        read_track_file(tmp_path)  # a folder
