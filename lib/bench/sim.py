"""``python -m lib bench sim``: closed-loop control steps per second on one core.

Three cases with a privileged pure-pursuit controller on the paper track: physics alone, physics +
one camera, physics + stereo + varied lighting; plus the cost of the physics substeps alone.
Goals: >= 625 steps/s (25x real time) with one camera, >= 375 steps/s (15x) with stereo.
"""
from __future__ import annotations

import time

from lib import config
from lib.control.pursuit import pure_pursuit
from lib.sim.camera import camera_for
from lib.sim.car import Car
from lib.sim.track import load_track
from lib.sim.world import run_closed_loop

GOALS = {"physics": None, "physics + left camera": 625.0, "physics + stereo + varied lighting": 375.0}
"""Steps/s each case should reach (None: no goal)."""


class _Pursuit:
    """Pure pursuit that asks the world for ``cameras`` (it ignores the frames)."""

    def __init__(self, track, cameras: tuple):
        self.pp, self.cameras = pure_pursuit(track), cameras

    def __call__(self, obs) -> float:
        return self.pp(obs)


def _physics_substeps(n: int) -> float:
    """Microseconds per physics substep (servo + tyres + pymunk step)."""
    car = Car(0.0, 0.0, 0.0, config.SPEED_HIGH)
    car.command(0.1)
    t0 = time.perf_counter()
    for _ in range(n):
        car.step()
    return (time.perf_counter() - t0) / n * 1e6


def main(args) -> int:
    """Time the three cases for ``args.frames`` control steps each (default 500); print a table."""
    import cv2
    import torch

    threads = int(getattr(args, "threads", 1) or 1)
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    frames = int(getattr(args, "frames", None) or 500)
    track = load_track("paper")
    t0 = time.perf_counter()
    camera_for(track)                                 # build the floor texture once, untimed
    build_s = time.perf_counter() - t0
    cases = [("physics", (), "constant"), ("physics + left camera", ("left",), "constant"),
             ("physics + stereo + varied lighting", ("left", "right"), "varied")]
    print(f"bench sim: paper track, {frames} control steps per case, {threads} thread(s); "
          f"texture built in {build_s:.2f} s (once per track)")
    print(f"physics substep: {_physics_substeps(20 * frames):.1f} us "
          f"(x8 per control step at 200 Hz)")
    ok = True
    for name, cams, lighting in cases:
        run_closed_loop(_Pursuit(track, cams), track, speed=config.SPEED_HIGH, laps=100,
                        lighting=lighting, max_time_s=10 * config.DT)          # warm-up
        r = run_closed_loop(_Pursuit(track, cams), track, speed=config.SPEED_HIGH, laps=100,
                            lighting=lighting, max_time_s=(frames - 1) * config.DT)
        s = r.summary
        rate = s["frames"] / s["wall_time_s"]
        goal = GOALS[name]
        verdict = "" if goal is None else (" ok" if rate >= goal else f" BELOW the {goal:.0f} goal")
        ok &= goal is None or rate >= goal
        print(f"  {name:36s} {rate:8.0f} steps/s  {rate * config.DT:6.1f}x real time{verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    raise SystemExit(main(parser.parse_args()))
