"""Datasets: the preprocessing chain, sequences, cameras, saturation, augmentation, splits."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from helpers import PERIOD, T0, frames, make_log
from lib import config
from lib.data.dataset import (FrameSet, TorchFrames, brightness, build_frameset, check_separate,
                              crop_box, normalize, resize_frame, sequence_index, split_train_val,
                              to_real_format, zscore_stats)
from lib.data.real import read_real_folder
from lib.errors import DataError

SMALL = (12, 16)


def test_to_real_format_is_the_authors_crop_and_resize():
    img = frames(1, config.FRAME_H, config.FRAME_W, seed=4)[0]
    out = to_real_format(img)
    want = cv2.resize(img[180:360], (224, 224), interpolation=cv2.INTER_AREA)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8 and np.array_equal(out, want)
    real = frames(1, 224, 224)[0]
    assert to_real_format(real) is real
    vga = frames(1, 480, 640, seed=5)[0]  # any size: the bottom 32:9 band, full width
    assert np.array_equal(to_real_format(vga),
                          cv2.resize(vga[300:480], (224, 224), interpolation=cv2.INTER_AREA))
    assert crop_box(720, 1280) == (360, 720, 0, 1280) and crop_box(360, 640) == (180, 360, 0, 640)
    assert crop_box(100, 1000) == (0, 100, 322, 678)  # wider than 32:9: full height, centre
    square = frames(1, 448, 448, seed=6)[0]  # a real frame at another resolution: resized
    assert np.array_equal(to_real_format(square),
                          cv2.resize(square, (224, 224), interpolation=cv2.INTER_AREA))
    assert to_real_format(frames(1, 3, 7)[0]).shape == (224, 224, 3)
    with pytest.raises(DataError, match="uint8"):
        to_real_format(np.zeros((224, 224, 3), np.float32))


def test_resize_and_normalize():
    img = frames(1, 224, 224)[0]
    small = resize_frame(img, config.PILOTNET_HW)
    assert small.shape == (66, 200, 3)
    assert np.array_equal(small, cv2.resize(img, (200, 66), interpolation=cv2.INTER_AREA))
    assert resize_frame(img, (224, 224)) is img
    batch = frames(4, 5, 6)
    mean, std = np.array([10.0, 20.0, 30.0]), np.array([2.0, 4.0, 8.0])
    x = normalize(batch, mean, std)
    assert x.shape == (4, 3, 5, 6) and x.dtype == np.float32
    want = (batch.astype(np.float64) - mean) / std
    assert np.allclose(x, np.moveaxis(want, -1, 1), atol=1e-5)


def test_single_frames_saturation_and_storage():
    log = make_log(n=10, cameras=("left", "right"))
    fs = build_frameset(log, SMALL)
    assert fs.frames.shape == (20, 12, 16, 3) and fs.index.shape == (20, 1)
    assert np.all(np.abs(fs.labels) <= config.STEER_LIMIT + 1e-7)
    assert fs.labels.max() == pytest.approx(config.STEER_LIMIT)
    assert np.array_equal(fs.frames[0], resize_frame(log.images[0], SMALL))
    raw = build_frameset(log, SMALL, saturate=False)
    assert np.array_equal(raw.labels, log.steering) and "raw" in raw.description


def test_sim_frames_go_through_to_real_format():
    log = make_log(n=2, h=config.FRAME_H, w=config.FRAME_W)
    fs = build_frameset(log, config.PILOTNET_HW)
    assert np.array_equal(fs.frames[1], resize_frame(to_real_format(log.images[1]),
                                                     config.PILOTNET_HW))


def test_sequence_gap_threshold_is_two_and_a_half_periods():
    dt = int(config.DT * 1e9)
    stamps = T0 + np.cumsum([0, dt, dt * 5 // 2, dt, dt * 5 // 2 + 1, dt, dt])
    idx = sequence_index(stamps, np.zeros(len(stamps), int), 3, config.SEQ_MAX_GAP * config.DT)
    # a gap of exactly 2.5 periods keeps the sequence; one ns more breaks it
    assert idx.tolist() == [[0, 1, 2], [1, 2, 3], [4, 5, 6]]


def test_sequences_break_at_gaps_cameras_and_logs():
    a = make_log(n=10, cameras=("left", "right"), gaps=(4,), run="same", source="/logs/a")
    b = make_log(n=4, cameras=("left",), run="same", source="/logs/b", seed=7)
    fs = build_frameset([a, b], SMALL, seq_len=3)
    # per camera of a: segments 0-4 and 5-9 -> 3 + 3 windows; b: 2 windows
    assert fs.index.shape == (3 + 3 + 3 + 3 + 2, 3)
    for row in fs.index:
        assert len(set(fs.camera[row])) == 1 and len(set(fs.run[row])) == 1
        steps = np.diff(fs.stamps_ns[row])
        assert np.all(steps > 0) and np.all(steps <= config.SEQ_MAX_GAP * PERIOD)
    assert set(np.diff(fs.index, axis=1).ravel()) == {1}  # consecutive frames
    assert len({tuple(fs.frames[r].ravel()[:8]) for r in fs.index[:, -1]}) == len(fs.index)
    with pytest.raises(DataError, match="no sequence of 5"):
        build_frameset(make_log(n=4), SMALL, seq_len=5)


def test_camera_selection():
    log = make_log(n=6, cameras=("left", "right"))
    for cam, n in (("left", 6), ("right", 6), ("both", 12)):
        fs = build_frameset(log, SMALL, camera=cam)
        assert len(fs.frames) == n and (cam == "both" or set(fs.camera) == {cam})
    with pytest.raises(DataError, match="no frames of camera 'right'"):
        build_frameset(make_log(n=3), SMALL, camera="right")
    with pytest.raises(DataError, match="camera 'top'"):
        build_frameset(log, SMALL, camera="top")


def test_brightness_augmentation_is_drawn_per_sample_and_epoch():
    log = make_log(n=5)
    fs = build_frameset(log, SMALL, seq_len=3, augment=True)
    d = config.BRIGHTNESS_DELTA
    assert len(fs.frames) == 5 and len(fs) == 3 and list(fs.shift) == [0] * 3  # no x3 rows
    assert fs.photometric.shifts == (0, d, -d) and "brightness x3" in fs.description
    mean, std = np.zeros(3, np.float32), np.ones(3, np.float32)
    ds = TorchFrames(fs, mean, std, seed=5)
    seen = set()
    for epoch in range(1, 9):
        ds.set_epoch(epoch)
        shifts = ds._draws["shift"]
        seen |= set(shifts.tolist())
        for m in range(len(fs)):
            want = brightness(fs.sample(m), int(shifts[m])).astype(np.float32)
            assert np.array_equal(ds[m][0].numpy(), np.moveaxis(want, -1, -3))
    assert seen == {0, d, -d}
    again = TorchFrames(fs, mean, std, seed=5)
    again.set_epoch(3)
    ds.set_epoch(3)
    assert torch.equal(again.__getitems__([0, 1, 2])[1][0], ds[1][0])  # seeded by (seed, epoch)
    assert np.array_equal(brightness(fs.sample(0), 0), fs.sample(0))


def test_split_is_seeded_85_15():
    fs = build_frameset(make_log(n=40), SMALL, augment=True)
    train, val = split_train_val(fs, seed=3)
    assert len(train) + len(val) == len(fs) and len(val) == 6  # 15 % of 40, rounded
    ends_t, ends_v = set(train.index[:, -1]), set(val.index[:, -1])
    assert not ends_t & ends_v and len(ends_t | ends_v) == 40
    again = split_train_val(fs, seed=3)
    assert np.array_equal(again[0].index, train.index) and np.array_equal(again[1].shift, val.shift)
    other = split_train_val(fs, seed=4)[1]
    assert set(other.index[:, -1]) != ends_v
    assert train.frames is fs.frames  # frames shared, not copied


def test_same_seed_gives_identical_datasets():
    def make():
        fs = build_frameset([make_log(n=12, cameras=("left", "right"), seed=1)], SMALL,
                            seq_len=3, augment=True)
        return fs, *split_train_val(fs, seed=0)
    a, b = make(), make()
    for x, y in zip(a, b):
        assert np.array_equal(x.frames, y.frames) and np.array_equal(x.index, y.index)
        assert np.array_equal(x.shift, y.shift) and np.array_equal(x.labels, y.labels)
        assert x.description == y.description


def test_zscore_uses_the_training_split_and_its_shifts():
    fs = build_frameset(make_log(n=30), SMALL, seq_len=3, augment=True)
    train, _ = split_train_val(fs, seed=0)
    mean, std = zscore_stats(train)
    d = config.BRIGHTNESS_DELTA
    pairs = sorted({(int(f), s) for row in train.index for f in row for s in (0, d, -d)})
    pixels = np.concatenate([brightness(fs.frames[f], s).reshape(-1, 3) for f, s in pairs])
    assert mean.shape == (3,) and mean.dtype == np.float32
    assert np.allclose(mean, pixels.mean(axis=0), atol=1e-3)
    assert np.allclose(std, pixels.std(axis=0), atol=1e-3)
    full = zscore_stats(build_frameset(make_log(n=30), SMALL))
    assert not np.allclose(full[1], std)  # the brightness copies widen the spread


def test_torch_frames_items():
    fs = build_frameset(make_log(n=6), config.PILOTNET_HW, seq_len=3, augment=True)
    mean, std = zscore_stats(fs)
    ds = TorchFrames(fs, mean, std, photometric=None)
    x, y = ds[3]
    assert len(ds) == 4 and x.shape == (3, 3, 66, 200) and x.dtype == torch.float32
    assert y.dtype == torch.float32 and float(y) == pytest.approx(float(fs.targets[3]))
    assert torch.equal(x, torch.from_numpy(normalize(fs.sample(3), mean, std)))  # bit-identical
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=3)))
    assert batch[0].shape == (3, 3, 3, 66, 200)
    assert torch.equal(batch[0][2], ds[2][0])


def test_test_set_must_come_from_a_separate_recording(tmp_path):
    train_log = make_log(n=4, source=str(tmp_path / "train_run"))
    test_log = make_log(n=4, source=str(tmp_path / "test_run"))
    train_fs = build_frameset(train_log, SMALL)
    check_separate(test_log, train_fs)
    check_separate([test_log], [train_log])
    with pytest.raises(DataError, match="train_run: the test log is also a training source"):
        check_separate(make_log(n=2, source=str(tmp_path / "x" / ".." / "train_run")), train_fs)
    with pytest.raises(DataError):
        check_separate(tmp_path / "train_run", [train_log])
    assert isinstance(train_fs, FrameSet)


def test_real_sequences_respect_gaps(real_root):
    log = read_real_folder(real_root / config.REAL_TEST_DIR)
    fs = build_frameset(log, config.PILOTNET_HW, seq_len=config.SEQ_LEN)
    limit = config.SEQ_MAX_GAP * config.DT * 1e9
    steps = np.diff(fs.stamps_ns[fs.index], axis=1)
    assert np.all(steps > 0) and np.all(steps <= limit)
    assert np.all(fs.camera[fs.index[:, 0]] == fs.camera[fs.index[:, -1]])
    n_gaps = sum(int(np.sum(np.diff(log.stamps_ns[log.camera == c]) > limit))
                 for c in ("left", "right"))
    assert n_gaps > 0 and len(fs) < len(log) - 2 * 2  # the gaps cost sequences
    assert np.all(np.abs(fs.labels) <= config.STEER_LIMIT + 1e-7)
    assert np.abs(log.steering).max() > config.STEER_LIMIT
