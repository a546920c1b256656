"""Profiles and seeding."""
import numpy as np
import pytest
import torch

from lib import config
from lib.errors import ConfigError, RacecarError


def test_profiles_exist_and_paper_is_exact():
    assert set(config.PROFILES) == {"smoke", "default", "paper"}
    p = config.get_profile("paper")
    assert (p.lr, p.cnn_batch, p.cnn_epochs, p.cnn_input) == (1e-3, 128, 15, 224)
    assert (p.seq_batch, p.seq_epochs, p.seq_input) == (256, 100, (66, 200))
    assert (p.pd_train_frames, p.pd_test_frames) == (2000, 1000)


def test_profile_from_environment(monkeypatch):
    monkeypatch.setenv("RACECAR_PROFILE", "smoke")
    assert config.get_profile().name == "smoke"
    monkeypatch.setenv("RACECAR_PROFILE", "bogus")
    with pytest.raises(ConfigError, match="bogus"):
        config.get_profile()
    assert issubclass(ConfigError, RacecarError) and issubclass(RacecarError, ValueError)


def test_seeding_is_repeatable_and_streams_independent():
    config.seed_everything(3)
    a = (np.random.rand(), torch.rand(1).item())
    config.seed_everything(3)
    assert (np.random.rand(), torch.rand(1).item()) == a
    x = config.make_rng(0, "lighting").random(5)
    assert np.array_equal(x, config.make_rng(0, "lighting").random(5))
    assert not np.array_equal(x, config.make_rng(0, "noise").random(5))
    assert not np.array_equal(x, config.make_rng(1, "lighting").random(5))
    g1, g2 = config.torch_generator(0, 1), config.torch_generator(0, 1)
    assert torch.equal(torch.rand(3, generator=g1), torch.rand(3, generator=g2))


def test_set_profile_decides_for_the_process_and_its_children(monkeypatch):
    import os
    import subprocess
    import sys

    monkeypatch.delenv("RACECAR_PROFILE", raising=False)
    assert config.set_profile("smoke").name == "smoke"
    assert os.environ["RACECAR_PROFILE"] == "smoke" and config.get_profile().name == "smoke"
    child = subprocess.run([sys.executable, "-c", "from lib import config; print(config.get_profile().name)"],
                           capture_output=True, text=True, check=True)
    assert child.stdout.strip() == "smoke"
    with pytest.raises(ConfigError, match="unknown profile 'huge'"):
        config.set_profile("huge")
    assert os.environ["RACECAR_PROFILE"] == "smoke"      # a bad name changes nothing
