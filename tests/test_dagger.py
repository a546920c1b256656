"""DAgger and DART (lib.study.dagger, lib.study.dagger_rollout) and ``python -m lib dagger``:
one tiny run end to end in the smoke profile, interrupted in iteration 1 and resumed; DART's
clean labels under noisy commands; the schedule; the command line's bad arguments."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lib import config
from lib.cli import main
from lib.control import PDController
from lib.data.sources import open_log
from lib.errors import ConfigError
from lib.learning.evaluate import evaluate_checkpoint
from lib.models.checkpoint import load_checkpoint
from lib.sim.gym_env import LineFollowEnv
from lib.sim.spec import MAX_LAPS
from lib.study import dagger, dagger_rollout as ro

SMOKE = config.get_profile("smoke")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """One work dir (data sets, runs) for the module: the smoke sets are recorded once."""
    mp = pytest.MonkeyPatch()
    root = tmp_path_factory.mktemp("dagger-work")
    mp.setenv(config.WORKDIR_ENV, str(root))
    yield root
    mp.undo()


class Interrupt(Exception):
    """Stands in for Ctrl-C inside an iteration."""


def test_schedule_and_conditions():
    assert ro.beta(0, 1.0, 0.5) == 1.0 and ro.beta(1, 1.0, 0.5) == 0.5 and ro.beta(3, 0.8, 0.5) == 0.1
    conds = ro.rollout_conditions(config.get_profile("default"))
    assert len(conds) == 2 * 1 * 2 * 2 and conds[0].track == "paper"
    assert conds[-1].track.startswith("random:")
    assert ro.rollout_tracks(SMOKE) == ["paper"]


def test_rollout_starts_spread_over_the_track():
    """Short rollouts from one start would see one stretch of track in every iteration: the
    starts of each (track, direction) follow frac(k x golden ratio) across iterations."""
    conds = ro.rollout_conditions(config.get_profile("default"))
    moved = [ro.spread_starts(conds, i) for i in range(3)]
    assert [c.start for c in moved[0][:4]] == pytest.approx([0.0, ro.GOLDEN, 0.0, ro.GOLDEN])
    # the pair (paper, cw) has two conditions (both speeds): iteration i holds terms 2i, 2i + 1
    cw = [c.start for m in moved for c in m if c.track == "paper" and c.direction == "cw"]
    assert cw == pytest.approx([(k * ro.GOLDEN) % 1.0 for k in range(6)])
    gaps = np.diff(sorted(cw + [1.0]), prepend=0.0)
    assert gaps.max() < 2.6 / len(cw)     # no stretch of track left out by much more than 1/n
    assert all(m[j].speed == conds[j].speed and m[j].direction == conds[j].direction
               and m[j].track == conds[j].track for m in moved for j in range(len(conds)))
    shifted = ro.spread_starts([ro.RolloutCondition("oval", 0.9, "ccw", 0.6)], 1)[0]
    assert shifted.start == pytest.approx((0.9 + ro.GOLDEN) % 1.0)


def test_rollout_lightings_rotate_per_cycle():
    """Rollouts drive in the evaluation's lightings: half of each cycle's in each of two, every
    condition in both over two cycles, the number of rollouts (the label budget) unchanged."""
    prof = config.get_profile("default")
    conds = ro.rollout_conditions(prof)
    cycles = [ro.cycle_conditions(conds, c, prof.lightings) for c in range(2)]
    assert all(len(cyc) == len(conds) for cyc in cycles)
    for cyc in cycles:
        assert sum(c.lighting == "varied" for c in cyc) == len(conds) // 2
    assert all({cycles[0][j].lighting, cycles[1][j].lighting} == {"constant", "varied"}
               for j in range(len(conds)))
    # the starts are spread_starts' (the rotation moves nothing else)
    assert [c.start for c in cycles[1]] == [c.start for c in ro.spread_starts(conds, 1)]
    assert all(c.lighting == "constant" for c in ro.cycle_conditions(conds, 1, SMOKE.lightings))
    with pytest.raises(ConfigError, match="no lightings"):
        ro.rotate_lightings(conds, ())


def test_rollout_drives_in_its_lighting(tmp_path):
    """A rollout in varied lighting renders other frames than the same rollout in constant light."""
    means = {}
    for light in ("constant", "varied"):
        cond = ro.RolloutCondition("paper", 0.1, "ccw", 0.6, light)
        ro.rollout(cond, tmp_path / light, seed=3, rollout_s=0.2)
        log = open_log(tmp_path / light)
        means[light] = float(log.images[log.camera == "left"].astype(np.float64).mean())
    assert abs(means["constant"] - means["varied"]) > 1.0


def test_dagger_end_to_end_with_resume(workdir, capsys):
    out = workdir / "runs" / "dagger_node.pt"
    calls = []

    def fail_in_one(stage, i):
        calls.append((stage, i))
        if (stage, i) == ("train", 1):
            raise Interrupt

    with pytest.raises(Interrupt):
        dagger.run_dagger("cnn_node", out, SMOKE, workers=1, progress=False, hook=fail_in_one)
    assert calls[:2] == [("train", 0), ("evaluate", 0)] and calls[-2:] == [("rollouts", 1), ("train", 1)]
    assert not out.exists()
    run = dagger.run_dir_for(out)
    state = json.loads((run / dagger.STATE_FILE).read_text())["entries"]
    assert list(state) == ["0"]
    t0 = (run / "iter_00" / "model.pt").stat().st_mtime_ns

    calls.clear()
    lines = []
    rows = dagger.run_dagger("cnn_node", out, SMOKE, workers=1, progress=False,
                             hook=lambda s, i: calls.append((s, i)), log=lines.append)
    assert "resuming at iteration 1" in lines[0]
    assert calls == [("rollouts", 1), ("train", 1), ("evaluate", 1)]    # iteration 0 not redone
    assert (run / "iter_00" / "model.pt").stat().st_mtime_ns == t0
    assert [r["iteration"] for r in rows] == [0, 1]
    r0, r1 = rows
    assert r0["frames_added"] == 0 and r0["expert_labels"] == SMOKE.pd_train_frames
    steps = int(SMOKE.dagger_rollout_s / config.DT) + 1
    assert r1["rollouts"] == 2 and r1["steps"] == 2 * steps and r1["frames_added"] == 2 * (steps - 1)
    assert r1["expert_labels"] == SMOKE.pd_train_frames + r1["frames_added"]
    assert 0 < r1["expert_steps"] < r1["steps"] and r1["beta"] == 0.5
    for r in rows:
        assert np.isfinite(r["test_mse"]) and r["latency_ms"] > 0
        assert 0 <= r["success_0.6"] <= 1 and 0 <= r["success_1.2"] <= 1 and r["runs_0.6"] == 2
    bags = sorted((run / "iter_01" / "bags").iterdir())
    log = open_log(bags[0])
    assert set(log.camera) == {"left", "right"} and len(log.steering) == 2 * (steps - 1)
    # the checkpoint at out: the last iteration's, loadable and scored by evaluate
    model, ckpt = load_checkpoint(out, "cnn_node")
    assert evaluate_checkpoint(out, [bags[0]], camera="left", progress=False)["n"] > 0
    # a finished run is not redone; the command line says so
    capsys.readouterr()
    assert main(["dagger", "--model", "cnn_node", "--out", str(out), "--profile", "smoke",
                 "--workers", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "nothing left to do" in text and f"checkpoint: {out}" in text


def test_dart_labels_clean_commands_noisy(tmp_path):
    cond = ro.RolloutCondition("paper", 0.25, "ccw", 0.6)
    res = ro.rollout(cond, tmp_path / "dart", seed=4, rollout_s=2.0, mode="dart", noise_rad=0.05)
    labels, executed = np.array(res["labels"]), np.array(res["executed"])
    noise = executed - labels
    assert res["frames"] == 51 and res["expert_steps"] == 51
    assert 0.03 < noise.std() < 0.07 and abs(noise.mean()) < 0.02
    # the labels are the clean PD on the frames the noisy car saw: replay the executed commands
    env = LineFollowEnv("paper", speed=0.6, laps=MAX_LAPS, max_time_s=2.0,
                        latency_ms=ro.ROLLOUT_LATENCY_MS, actuation_ms=config.ACTUATION_MS,
                        resets=True)
    pd = PDController()
    obs, info = env.reset(seed=4, options={"start": 0.25, "direction": "ccw"})
    replay = []
    for u in executed:
        replay.append(pd.step(obs["left"]))
        obs, *_ = env.step(np.array([u]))
    np.testing.assert_array_equal(replay, labels)
    np.testing.assert_array_equal(env.world.result().trace["steer_cmd"], executed)
    # the bag carries the labels (image k paired with label k-1), not the executed commands
    log = open_log(tmp_path / "dart")
    left = log.steering[log.camera == "left"]
    np.testing.assert_allclose(left, labels[:-1].astype(np.float32))


def test_record_dart_set_budget(tmp_path):
    bags = ro.record_dart_set(tmp_path / "dart", 30, SMOKE, conds=[ro.RolloutCondition("paper", 0.0, "cw", 0.6)])
    assert [b.name for b in bags] == ["dart_00", "dart_01"]      # 26 + 4 frames
    n = [int(np.sum(open_log(b).camera == "left")) for b in bags]
    assert n == [25, 3]


@pytest.mark.parametrize("argv", [
    ["dagger", "--model", "cnn", "--out", "x.pt", "--iterations", "0"],
    ["dagger", "--model", "cnn", "--out", "x.pt", "--iterations", "many"],
    ["dagger", "--model", "resnet", "--out", "x.pt"],
    ["dagger", "--model", "cnn", "--out", "x.txt"],
    ["dagger", "--model", "cnn", "--out", "x.pt", "--track", "nowhere"],
    ["dagger", "--model", "cnn", "--out", "x.pt", "--workers", "0"],
])
def test_cli_bad_arguments(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err
    assert not (tmp_path / "x.dagger").exists()


def test_headline_grid(workdir):
    from lib.study import dagger_compare as dc
    default = dc.headline_conditions(config.get_profile("default"))
    assert len(default) == 4 * 2 * 2 * 2                        # starts x directions x lightings x speeds
    assert {c.lighting for c in default} == {"constant", "varied"} and len({c.start for c in default}) == 4
    out = workdir / "runs" / "dagger_node.pt"                   # written by the end-to-end test above
    if not out.exists():
        dagger.run_dagger("cnn_node", out, SMOKE, workers=1, progress=False)
    rows = dc.headline_rows({"m": out}, SMOKE, workers=1)
    assert [r["speed"] for r in rows] == list(config.SPEEDS)
    for r in rows:                                              # smoke: one start, one lighting, 1 lap
        assert r["runs"] == 2 and 0 <= r["full_runs"] <= 2 and r["laps_of"] == 1
    by_dir = dc.headline_rows({"m": out}, SMOKE, workers=1, by=("direction", "lighting"))
    assert sorted(r["direction"] for r in by_dir) == ["ccw", "cw"] and "speed" not in by_dir[0]
    assert sum(r["full_runs"] for r in by_dir) == sum(r["full_runs"] for r in rows)   # same runs
    assert all(r["runs"] == 2 for r in by_dir)                  # both speeds in each cell


def test_dart_set_is_recorded_once_and_reused(tmp_path):
    from lib.study import dagger_compare as dc
    folder = tmp_path / "m.dart"
    (folder / "dart_00").mkdir(parents=True)                   # a set of an older layout / code
    bags = dc.dart_bags(folder, 10, SMOKE, workers=1)
    assert not (folder / "dart_00").exists() and len(bags) == 1 and bags[0].exists()
    stamp = bags[0].stat().st_mtime_ns
    assert dc.dart_bags(folder, 10, SMOKE, workers=1) == bags  # reused, not recorded again
    assert bags[0].stat().st_mtime_ns == stamp
    (bags[0].parent / "done.json").unlink()                    # an interrupted recording
    again = dc.dart_bags(folder, 10, SMOKE, workers=1)
    assert again == bags and (bags[0].parent / "done.json").is_file()
    other = dc.dart_bags(folder, 12, SMOKE, workers=1)         # another budget: another key
    assert other[0].parent != bags[0].parent and not bags[0].parent.exists()
