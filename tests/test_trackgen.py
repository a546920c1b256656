"""Random tracks: valid, deterministic for a seed, different across seeds."""
from __future__ import annotations

import numpy as np
import pytest

from lib.errors import ConfigError
from lib.sim.track import MIN_RADIUS, Track, track_from_dict
from lib.sim.trackgen import LANE_RANGE, random_track, random_tracks, track_spec


def test_random_tracks_are_valid():
    for tr in random_tracks(6, seed=11):
        assert isinstance(tr, Track) and tr.min_radius >= MIN_RADIUS
        assert LANE_RANGE[0] <= tr.lane_width <= LANE_RANGE[1]
        assert tr.lane_width / 2 + tr.border_width < tr.min_radius
        again = track_from_dict(tr.to_dict())       # the validator accepts the saved file
        assert again.length == pytest.approx(tr.length)


def test_deterministic_and_different():
    a, b = random_track(3), random_track(3)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.key == b.key and a.lane_width == b.lane_width
    keys = {random_track(s).key for s in range(5)}
    assert len(keys) == 5
    first = random_tracks(2, seed=7)
    more = random_tracks(4, seed=7)
    assert [t.key for t in more[:2]] == [t.key for t in first]
    assert random_tracks(2, seed=8)[0].key != first[0].key


def test_bad_arguments_and_track_spec():
    with pytest.raises(ConfigError):
        random_track(-1)
    with pytest.raises(ConfigError):
        random_track(0, n_points=3)
    with pytest.raises(ConfigError):
        track_spec("random:x")
    assert track_spec("paper") == "paper"
    assert track_spec("random:4").key == random_track(4).key
