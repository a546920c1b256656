"""Shared pytest fixtures."""
from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture
def real_root() -> Path:
    """The authors' real data (RACECAR_REAL_DATA); the test is skipped when it is unset."""
    value = os.environ.get("RACECAR_REAL_DATA", "").strip()
    if not value:
        pytest.skip("RACECAR_REAL_DATA is unset: set it to a clone of the authors' data folder")
    path = Path(value)
    if not path.is_dir():
        pytest.skip(f"RACECAR_REAL_DATA={value} is not a folder")
    return path
