"""``lanetorch ros``: run the live ROS 1 node ``lane_detection`` (see docs/ros.md)."""

from __future__ import annotations

import argparse
import sys

from lanetorch.cli import types

HELP = ("run the ROS node lane_detection: camera/image_raw in; lane_detection/annotate, "
        "/birdseye and /lanes out")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from lanetorch.presets import preset_names

    which = parser.add_mutually_exclusive_group()
    which.add_argument("--preset", metavar="NAME",
                       help=f"shipped checkpoint: {', '.join(preset_names())}; highway is "
                       "the course's 1242x375 camera, gem the GEM simulator's 640x480 "
                       "(default: the ~preset parameter)")
    which.add_argument("--checkpoint", metavar="FILE",
                       help="checkpoint JSON file (default: the ~checkpoint parameter)")
    parser.add_argument("--input-topic", metavar="TOPIC", default=None,
                        help="sensor_msgs/Image topic to subscribe to "
                             "(default: the ~input_topic parameter, else camera/image_raw)")
    parser.add_argument("--log-every-s", type=types.LOG_EVERY_S, default=None, metavar="S",
                        help="seconds between frames/s log lines (default 5)")
    parser.add_argument("--resize", action="store_true", default=None,
                        help="resize frames of another size to the checkpoint's image size "
                             "(default: the ~resize parameter; otherwise they are skipped)")
    # roslaunch appends __name:=... and __log:=...; users may add remappings (from:=to)
    parser.add_argument("ros_args", nargs="*", metavar="NAME:=VALUE",
                        help="ROS remappings and special arguments, passed to rospy")


def run(args: argparse.Namespace) -> int:
    bad = [a for a in args.ros_args if ":=" not in a]
    if bad:
        print(f"lanetorch ros: unexpected argument {bad[0]!r} (ROS arguments look like "
              "name:=value)", file=sys.stderr)
        return 2
    from lanetorch.ros.node import run_node  # imports rospy; the rest of lanetorch does not
    return run_node(preset=args.preset, checkpoint=args.checkpoint,
                    input_topic=args.input_topic, log_every_s=args.log_every_s, resize=args.resize,
                    ros_args=args.ros_args)
