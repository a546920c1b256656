"""``python -m lib drive``: one closed-loop run with a controller, printed as a summary or JSON."""
from __future__ import annotations

import argparse
import json
import math
import signal
import threading

from lib import config
from lib.control import make_controller
from lib.sim.spec import MAX_DELAY_MS, MAX_LAPS, MAX_RUN_S, MAX_SPEED, RunSpec
from lib.sim.track import load_track
from lib.sim.world import run_closed_loop
from lib.study.recorder import BagRecorder


def _number(kind, test, what: str):
    """An argparse type: ``kind`` parsed, finite, and ``test`` true, else a one-line error."""
    def parse(text: str):
        shown = repr(text if len(text) <= 40 else text[:37] + "...")
        try:
            value = kind(text)
            ok = math.isfinite(value) and test(value)
        except ValueError:          # not a number (or an int of more than 4300 digits)
            raise argparse.ArgumentTypeError(f"{shown} is not a {kind.__name__}") from None
        except OverflowError:       # an int too large for a float
            ok = False
        if not ok:
            raise argparse.ArgumentTypeError(f"{shown}: must be {what}")
        return value
    return parse


def register(subparsers) -> None:
    """Add the ``drive`` command."""
    p = subparsers.add_parser("drive", help="drive a closed-loop run and print its metrics",
                              description=__doc__.splitlines()[0])
    p.add_argument("--track", default="paper", help="built-in track name or track JSON path")
    p.add_argument("--controller", default="manual", help="manual | pd | pd-literal | model:PATH.pt")
    p.add_argument("--speed", type=_number(float, lambda v: 0 < v <= MAX_SPEED,
                                           f"> 0 and at most {MAX_SPEED:g} m/s"),
                   default=config.SPEED_LOW, help=f"set speed, m/s (default 0.6, at most {MAX_SPEED:g})")
    p.add_argument("--laps", type=_number(int, lambda v: 1 <= v <= MAX_LAPS, f">= 1 and at most {MAX_LAPS}"),
                   default=1, help=f"laps (at most {MAX_LAPS}, and a run lasts at most {MAX_RUN_S:g} s)")
    p.add_argument("--start", type=_number(float, lambda v: 0 <= v < 1, "in [0, 1)"), default=0.0,
                   help="start point, fraction of the arc length")
    p.add_argument("--direction", choices=("ccw", "cw"), default="ccw")
    p.add_argument("--lateral", type=_number(float, lambda v: True, "a number"), default=0.0,
                   help="start offset, m left of the line")
    p.add_argument("--heading", type=_number(float, lambda v: abs(v) <= math.pi, "in [-pi, pi]"),
                   default=0.0, help="start heading error, rad")
    p.add_argument("--seed", type=_number(int, lambda v: 0 <= v < 2**63, "in [0, 2^63)"), default=0)
    p.add_argument("--lighting", choices=("constant", "varied"), default="constant")
    delay = _number(float, lambda v: 0 <= v <= MAX_DELAY_MS, f">= 0 and at most {MAX_DELAY_MS:g} ms")
    p.add_argument("--latency-ms", type=delay, default=0.0)
    p.add_argument("--actuation-ms", type=delay, default=0.0)
    p.add_argument("--measured-latency", action="store_true",
                   help="use the controller's measured compute time as the latency")
    p.add_argument("--max-time", type=_number(float, lambda v: 0 < v <= MAX_RUN_S,
                                              f"> 0 and at most {MAX_RUN_S:g} s"), default=None,
                   help=f"time limit, s (default 1.6 x laps x length / speed + 5; at most {MAX_RUN_S:g})")
    p.add_argument("--resets", action="store_true",
                   help="put the car back on the line after an off-track event instead of stopping")
    p.add_argument("--record", default=None, help="write the run as a bag at this path")
    p.add_argument("--record-format", choices=("sqlite3", "mcap", "ros1"), default="sqlite3")
    p.add_argument("--compressed", action="store_true", help="record JPEG CompressedImage frames")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(func=drive)


def _terminate(signum, frame):
    """SIGTERM during a drive: unwind like Ctrl-C, so a half-written bag is aborted."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def drive(args) -> int:
    """Run ``args`` (the parsed ``drive`` options); print the summary; return 0.

    The run is checked (RunSpec) before the controller is built; SIGTERM is handled like SIGINT
    (KeyboardInterrupt) while it runs, so a recording is aborted, not left half-written.
    """
    track = load_track(args.track)
    spec = RunSpec(track, speed=args.speed, laps=args.laps, start=args.start,
                   direction=args.direction, lateral=args.lateral, heading=args.heading,
                   lighting=args.lighting, seed=args.seed, latency_ms=args.latency_ms,
                   actuation_ms=args.actuation_ms, max_time_s=args.max_time, resets=args.resets,
                   measured_latency=args.measured_latency)
    controller = make_controller(args.controller, track=track, seed=args.seed, speed=args.speed)
    observers = ([BagRecorder(args.record, args.record_format, args.compressed)]
                 if args.record else [])
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    try:
        result = run_closed_loop(controller, spec, observers=observers, progress=args.progress)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)
    s = dict(result.summary, ended=result.ended, track=track.name, controller=args.controller,
             direction=args.direction, speed=args.speed, seed=args.seed)
    if args.record:
        s["record"] = str(args.record)
    if args.json:
        print(json.dumps(s))
        return 0
    laps = ", ".join(f"{t:.2f}" for t in s["lap_times_s"]) or "-"
    print(f"{track.name} {args.direction} at {args.speed} m/s, controller {args.controller}: "
          f"ended by {result.ended}")
    print(f"  laps {s['laps_completed']}/{args.laps} (lap times {laps} s), "
          f"progress {s['progress_laps']:.2f} laps, off-track {s['off_track']}, "
          f"collisions {s['collisions']}, autonomy {s['autonomy_pct']:.1f} %")
    print(f"  |CTE| mean {s['mean_abs_cte_m'] * 100:.1f} cm, RMS {s['rms_cte_m'] * 100:.1f} cm, "
          f"max {s['max_abs_cte_m'] * 100:.1f} cm")
    print(f"  steering mean |dw| {s['mean_abs_dsteer']:.4f} rad/step, jerk {s['steer_jerk']:.1f} rad/s^2")
    print(f"  {s['frames']} frames, {s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s "
          f"({s['sim_time_s'] / max(s['wall_time_s'], 1e-9):.1f}x real time)")
    if args.record:
        print(f"  recorded to {args.record} ({args.record_format})")
    return 0
