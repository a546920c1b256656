"""Ablations of the named models: offline test metrics beside closed-loop success, one row each.

Notebook 03 uses it twice: which part of the CNN-LSTM's gain comes from time (sequence, stacked
image, single frame), and whether the first model's one-way failure comes from the lens or from
the driving direction of its data.
"""
from __future__ import annotations

from lib.config import Profile, get_profile
from lib.study import grids, protocol, zoo
from lib.study.timing import drive_latency_ms


def model_rows(models: dict, test_logs: list, test_key: str, camera: str,
               conds: list, profile: Profile | None = None, by_direction: bool = False,
               labels: dict | None = None) -> list[dict]:
    """One row per model of ``models`` ({row name: zoo key}).

    Each model is trained (or loaded) through :func:`lib.study.zoo.ensure`, scored on
    ``test_logs`` (lenses ``camera``; metrics cached under ``test_key``) and driven over ``conds``
    with its drive latency (lib.study.timing.drive_latency_ms). The grid's label is ``labels[name]`` when given
    (so runs an earlier cell made under that label are reused), else ``"ablation <name>"``.
    Columns: input, the zoo key, test MSE (rad²) and % within 5°, full runs over runs — per
    direction when ``by_direction`` — mean laps and mean |CTE| (m).
    """
    profile = profile or get_profile()
    labels = labels or {}
    rows = []
    for name, key in models.items():
        zoo.ensure(key, profile, progress=False)
        path = zoo.checkpoint_path(key, profile)
        m = protocol.evaluate_cached(path, test_logs, test_key, camera)
        lat = drive_latency_ms(path)
        grid = grids.closed_loop_grid(f"model:{path}", labels.get(name, f"ablation {name}"),
                                      conds, profile, latency_ms=lat, progress=False)
        row = {"input": name, "model": key, "sim test mse_rad2": m["mse"],
               "within_5deg_%": m["within_5deg"]}
        if by_direction:
            for agg in grids.aggregate(grid, by=("direction",)):
                row[f"full runs {agg['direction']}"] = f"{agg['full_runs']} / {agg['runs']}"
        agg = grids.aggregate(grid, by=("controller",))[0]
        row.update({"full runs": f"{agg['full_runs']} / {agg['runs']}",
                    "laps_mean": agg["laps_mean"], "mean_abs_cte_m": agg["mean_abs_cte_m"]})
        rows.append(row)
    return rows
