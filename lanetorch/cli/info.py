"""``lanetorch info BAG...``: what is inside ROS bags (topics, types, counts, duration, images)."""

from __future__ import annotations

import json
import sys

from lanetorch.errors import InputError

HELP = "show the topics, message types, counts, duration and image sizes of ROS bags"


def add_arguments(parser) -> None:
    parser.add_argument("bags", nargs="+", metavar="BAG",
                        help="ROS1 .bag files or ROS2 bag folders (sqlite3 or mcap)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object per bag instead of a table")


def format_info(info: dict) -> str:
    """Human-readable summary of one :func:`bag_info` dict."""
    lines = [f"path:      {info['path']}",
             f"format:    {info['format']}",
             f"duration:  {info['duration_s']:.3f} s",
             f"messages:  {info['messages']}",
             "topics:"]
    width = max([len(t["topic"]) for t in info["topics"]] + [5])
    for t in info["topics"]:
        line = f"  {t['topic']:<{width}}  {t['count']:>7} msgs  {t['type']}"
        if "width" in t:
            line += f"  {t['width']}x{t['height']} {t['encoding']}"
        if "error" in t:
            line += f"  (first image unreadable: {t['error']})"
        lines.append(line)
    if not info["topics"]:
        lines.append("  (none)")
    return "\n".join(lines)


def run(args) -> int:
    from lanetorch.io.rosbag import bag_info  # loads rosbags: not for --help

    failed = 0
    for i, bag in enumerate(args.bags):
        try:
            info = bag_info(bag)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        if args.json:
            print(json.dumps(info))
        else:
            print(("\n" if i else "") + format_info(info))
    return 1 if failed else 0
