"""``lanetorch info BAG...``: what is inside ROS bags (topics, types, counts, duration, images)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from lanetorch.errors import InputError, describe_error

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


def _bags(args_bags: list[str]) -> tuple[list[str], list[str]]:
    """The bags the arguments name (a folder of bags: each of them), and the problems."""
    from lanetorch.io.inputs import collect_inputs, is_ros2_folder

    bags, problems = [], []
    for arg in args_bags:
        p = Path(arg)
        if p.is_dir() and not is_ros2_folder(p):
            found, trouble = collect_inputs([p])
            inside = [str(i.path) for i in found if i.kind == "bag"]
            if inside:
                bags += inside
            else:
                problems.append(f"{p}: no ROS bags in this folder (and it is not a ROS2 bag "
                                "folder: no metadata.yaml)")
        else:
            bags.append(arg)  # bag_info refuses, by name, what is not a bag
    return bags, problems


def run(args) -> int:
    from lanetorch.io.rosbag import bag_info  # loads rosbags: not for --help

    bags, problems = _bags(args.bags)
    failed = len(problems)
    for problem in problems:
        print(f"error: {problem}", file=sys.stderr)
    shown = 0
    for bag in bags:
        try:
            info = bag_info(bag)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        except OSError as exc:  # unreadable: this bag alone
            print(f"error: {bag}: {describe_error(exc)}", file=sys.stderr)
            failed += 1
            continue
        if args.json:
            print(json.dumps(info))
        else:
            print(("\n" if shown else "") + format_info(info))
        shown += 1
    return 1 if failed else 0
