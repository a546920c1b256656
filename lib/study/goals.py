"""Goals of the real-data Table I, checked on the notebooks' own checkpoints (notebook 04).

The goals are the project's targets for the reproduction, not results: each row of
:func:`table_i_goals` puts a checkpoint's measured scores beside them and says met or missed.
"""
from __future__ import annotations

from pathlib import Path

from lib import config
from lib.study import protocol

TEST_GOALS = {"CNN": (2.8e-3, 95.0), "CNN-LSTM": (1.45e-3, None), "CNN-NODE (RK4)": (1.55e-3, None)}
"""Table I row -> (largest test MSE in rad², smallest share within 5° in % or None) on the real
test folder, both lenses."""
CROSSDAY_MAX_RATIO = 2.0
"""Largest October-folder MSE (left lens, another day) as a multiple of the test-folder MSE."""


def _verdict(ok: bool) -> str:
    return "met" if ok else "missed"


def table_i_goals(entries: list[tuple], root: Path, profile: config.Profile) -> list[dict]:
    """One row per ``(name, checkpoint, ...)`` of ``entries`` (Table I's real rows): its test MSE
    and share within 5° (both lenses) against :data:`TEST_GOALS` where the row has one, and its
    October MSE as a multiple of its test MSE against :data:`CROSSDAY_MAX_RATIO`. The scores
    are read through the checkpoints' metric caches (:func:`lib.study.protocol.evaluate_cached`,
    the keys Table I and the seeds use)."""
    paths = protocol.real_paths(root)
    cap = profile.real_max_frames
    rows = []
    for name, path, *_ in entries:
        test = protocol.evaluate_cached(path, [paths["test"]], "test-both", "both", cap)
        other = protocol.evaluate_cached(path, [paths["crossday"]], "crossday", "left", cap)
        ratio = other["mse"] / test["mse"]
        row = {"model": name, "test mse_rad2": test["mse"], "within_5deg_%": test["within_5deg"]}
        goal = TEST_GOALS.get(name)
        if goal is not None:
            max_mse, min_share = goal
            ok = test["mse"] <= max_mse and (min_share is None or test["within_5deg"] >= min_share)
            row.update({"goal mse_rad2": max_mse, "goal within_5deg_%": min_share or "",
                        "test goal": _verdict(ok)})
        else:
            row.update({"goal mse_rad2": "", "goal within_5deg_%": "", "test goal": ""})
        row.update({"october mse_rad2": other["mse"], "october/test": ratio,
                    "goal october/test": CROSSDAY_MAX_RATIO,
                    "other-day goal": _verdict(ratio <= CROSSDAY_MAX_RATIO)})
        rows.append(row)
    return rows
