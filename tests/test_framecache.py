"""lib.data.framecache: frames decoded once, keyed by content, damaged files rebuilt; the bench."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from helpers import make_real_folder
from lib import cache
from lib.data import framecache
from lib.data.dataset import build_frameset
from lib.data.sources import load_logs

SIZE = (16, 24)


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path / "work"))
    return tmp_path / "work"


def misses() -> int:
    return cache.STATS.get("frames", {}).get("misses", 0)


def test_cache_equals_the_decoding_path_and_is_reused(tmp_path, workdir):
    folder = make_real_folder(tmp_path, n=8)
    direct = build_frameset(load_logs([folder]), SIZE, seq_len=3)
    m0 = misses()
    first = framecache.cached_frameset([folder], SIZE, seq_len=3)
    assert misses() == m0 + 1
    files = sorted(framecache.cache_dir().iterdir())
    assert [p.suffix for p in files] == [".npy", ".npz"]
    again = framecache.cached_frameset([folder], SIZE, seq_len=3)
    assert misses() == m0 + 1  # read back, not decoded
    for fs in (first, again):
        assert np.array_equal(fs.frames, direct.frames) and np.array_equal(fs.index, direct.index)
        assert np.array_equal(fs.labels, direct.labels) and list(fs.camera) == list(direct.camera)
        assert fs.description == direct.description and fs.sources == direct.sources
    other = framecache.cached_frameset([folder], (8, 8), seq_len=1)  # another size: another key
    assert misses() == m0 + 2 and other.frames.shape[1:3] == (8, 8)


def test_a_changed_source_rebuilds(tmp_path, workdir):
    folder = make_real_folder(tmp_path, n=6)
    key = framecache.frames_key(folder, SIZE)
    csv = next(folder.glob("*.csv"))
    csv.write_text(csv.read_text().replace(",-0.200000,", ",-0.250000,", 1))
    assert framecache.frames_key(folder, SIZE) != key   # the label changed: the key follows
    jpg = sorted(folder.glob("*.jpg"))[0]
    key2 = framecache.frames_key(folder, SIZE)
    data = bytearray(jpg.read_bytes())
    data[len(data) // 2] ^= 0x01
    jpg.write_bytes(bytes(data))
    assert framecache.frames_key(folder, SIZE) != key2  # one image's bytes: another key
    assert framecache.frames_key(folder, SIZE, camera="left") != framecache.frames_key(folder, SIZE)


@pytest.mark.parametrize("damage", ["truncate", "flip", "meta"])
def test_a_damaged_file_is_rebuilt(tmp_path, workdir, damage):
    folder = make_real_folder(tmp_path, n=6)
    good = framecache.cached_frameset([folder], SIZE).frames.copy()
    key = framecache.frames_key(folder, SIZE)
    npy, meta = framecache.cache_dir() / f"{key}.npy", framecache.cache_dir() / f"{key}.npz"
    if damage == "truncate":
        npy.write_bytes(npy.read_bytes()[:-100])
    elif damage == "flip":
        data = bytearray(npy.read_bytes())
        data[-10] ^= 0xFF
        npy.write_bytes(bytes(data))
    else:
        meta.write_bytes(b"not a zip")
    m0 = misses()
    fs = framecache.cached_frameset([folder], SIZE)
    assert misses() == m0 + 1 and np.array_equal(fs.frames, good)
    assert framecache.cached_frameset([folder], SIZE) is not None and misses() == m0 + 1


def test_bench_train_runs(capsys):
    from lib.bench import train

    assert train.main(argparse.Namespace(frames=16, threads=1)) == 0
    out = capsys.readouterr().out
    assert "samples/s" in out and "cnn_lstm 3x66x200" in out and "before" in out
