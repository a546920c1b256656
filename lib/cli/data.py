"""Commands ``info`` (describe a drive log) and ``import-real`` (a real folder -> a bag)."""
from __future__ import annotations

import json
from pathlib import Path

from lib.data import CAMERAS, FORMATS, import_real, log_info


def _format_info(info: dict) -> str:
    """The info dict as aligned text lines."""
    lines = [f"path      {info['path']}", f"format    {info['format']}",
             f"duration  {info['duration_s']:.3f} s",
             f"images    {info['images']} of {info['image_shape'][1]}x{info['image_shape'][0]}"]
    if info["format"] == "real":
        lines.insert(2, f"csv       {info['csv']}")
        for cam, c in info["cameras"].items():
            dt = f", median dt {c['median_dt_s'] * 1e3:.1f} ms" if c["median_dt_s"] else ""
            lines.append(f"  {cam:<6}  {c['frames']} frames, {c['gaps']} gaps{dt}")
        lines += [f"renamed   {info['renamed']} CSV names found only as *_resized.jpg",
                  f"steering  {info['steering_range_rad'][0]:+.3f} .. "
                  f"{info['steering_range_rad'][1]:+.3f} rad, {info['beyond_limit']} labels "
                  "beyond the steering limit (saturated by the dataset)"]
        return "\n".join(lines)
    width = max(len(t["name"]) for t in info["topics"])
    lines.append("topics")
    lines += [f"  {t['name']:<{width}}  {t['type']:<40}  {t['count']}" for t in info["topics"]]
    lines += [f"steering  {info['steering_topic']} "
              f"({info['steering_range_rad'][0]:+.3f} .. {info['steering_range_rad'][1]:+.3f} rad)",
              f"paired    {info['paired']} (latest command at or before each image, within "
              f"{info['max_skew_s']} s)", f"unpaired  {info['unpaired']}"]
    lines += [f"  {cam:<6}  {c['paired']} paired, {c['unpaired']} unpaired"
              for cam, c in info["cameras"].items()]
    return "\n".join(lines)


def add_topic_arguments(p) -> None:
    """``--image-topic`` (repeatable), ``--steering-topic`` and ``--max-skew``: how a bag is read
    (info, train and evaluate share them; :func:`topic_options` turns them into keywords)."""
    p.add_argument("--image-topic", action="append", default=None, metavar="TOPIC",
                   help="image topic (repeat for several; default: the ZED lenses, or the bag's "
                        "one image topic)")
    p.add_argument("--steering-topic", default=None, metavar="TOPIC",
                   help="steering topic (default: the one AckermannDriveStamped topic)")
    p.add_argument("--max-skew", type=float, default=0.1, metavar="S",
                   help="oldest command an image may be paired with, s (default 0.1)")


def topic_options(args) -> dict:
    """The keywords of :func:`lib.data.sources.load_logs` that the topic arguments set."""
    return {"image_topic": args.image_topic, "steering_topic": args.steering_topic,
            "max_skew_s": args.max_skew}


def _info(args) -> int:
    info = log_info(args.path, args.image_topic, args.steering_topic, args.max_skew)
    print(json.dumps(info, indent=2) if args.json else _format_info(info))
    return 0


def _import_real(args) -> int:
    fmt = args.format or ("ros1" if args.out.suffix == ".bag" else "sqlite3")
    out = import_real(args.folder, args.out, fmt=fmt, camera=args.camera,
                      max_frames=args.max_frames)
    info = log_info(out, max_skew_s=0.0)
    print(f"wrote {out} ({fmt}): {info['paired']} frames, JPEG bytes unchanged")
    return 0


def register(subparsers) -> None:
    """Add the ``info`` and ``import-real`` commands."""
    p = subparsers.add_parser("info", help="describe a drive log (bag or real folder)",
                              description="Formats, topics, types, counts, duration, paired and "
                                          "unpaired images of a drive log.")
    p.add_argument("path", type=Path, metavar="BAG_OR_FOLDER")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_topic_arguments(p)
    p.set_defaults(func=_info)

    q = subparsers.add_parser("import-real", help="convert an authors' real folder to a bag",
                              description="Convert a real CSV + JPEG folder to a bag, keeping "
                                          "the JPEG bytes in CompressedImage messages.")
    q.add_argument("folder", type=Path, metavar="FOLDER")
    q.add_argument("out", type=Path, metavar="OUT")
    q.add_argument("--format", choices=FORMATS, default=None,
                   help="bag format (default: ros1 when OUT ends in .bag, else sqlite3)")
    q.add_argument("--camera", choices=CAMERAS, default="both", help="lenses to keep")
    q.add_argument("--max-frames", type=int, default=0, metavar="N",
                   help="keep the first N frames per camera (0 = all)")
    q.set_defaults(func=_import_real)
