"""``lanetorch ros``: run the live ROS node ``lane_detection``, ROS 1 or ROS 2 (docs/ros.md)."""

from __future__ import annotations

import argparse
import importlib.util
import sys

from lanetorch.cli import types

HELP = ("run the ROS node lane_detection (ROS 1, or ROS 2 with --ros2): camera/image_raw "
        "in; lane_detection/annotate, /birdseye and /lanes out")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from lanetorch.presets import preset_names

    version = parser.add_mutually_exclusive_group()
    version.add_argument("--ros1", dest="ros_version", action="store_const", const=1,
                         help="ROS 1 (rospy; the default when rospy imports)")
    version.add_argument("--ros2", dest="ros_version", action="store_const", const=2,
                         help="ROS 2 (rclpy: `make ros2`; the default when only rclpy imports)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--preset", metavar="NAME",
                       help=f"shipped checkpoint: {', '.join(preset_names())}; highway is "
                       "the course's 1242x375 camera, gem the GEM simulator's 640x480 "
                       "(default: the preset parameter)")
    which.add_argument("--checkpoint", metavar="FILE",
                       help="checkpoint JSON file (default: the checkpoint parameter)")
    parser.add_argument("--input-topic", metavar="TOPIC", default=None,
                        help="sensor_msgs/Image topic to subscribe to; ROS 2 also takes "
                             "CompressedImage on TOPIC/compressed "
                             "(default: the input_topic parameter, else camera/image_raw)")
    parser.add_argument("--log-every-s", type=types.LOG_EVERY_S, default=None, metavar="S",
                        help="seconds between frames/s log lines (default 5)")
    parser.add_argument("--resize", action="store_true", default=None,
                        help="resize frames of another size to the checkpoint's image size "
                             "(default: the resize parameter; otherwise they are skipped)")
    # ROS 1: roslaunch appends __name:=... and __log:=...; users may add remappings (from:=to)
    parser.add_argument("ros_args", nargs="*", metavar="NAME:=VALUE",
                        help="ROS 1 remappings and special arguments, passed to rospy")
    # ROS 2: everything after --ros-args goes to rclpy, as `ros2 run` and `ros2 launch` do
    parser.add_argument("--ros-args", dest="ros2_args", nargs=argparse.REMAINDER, default=None,
                        metavar="ARG", help="ROS 2 arguments for rclpy (-r from:=to, "
                                            "-p name:=value, --params-file F); implies --ros2")


def ros_version(requested: int | None, has_ros2_args: bool) -> int:
    """The ROS version to run: the one asked for, else ROS 2 for --ros-args, else ROS 1
    unless only rclpy (not rospy) can be imported."""
    if requested is not None:
        return requested
    if has_ros2_args:
        return 2
    if importlib.util.find_spec("rospy") is None and importlib.util.find_spec("rclpy"):
        return 2
    return 1


def run(args: argparse.Namespace) -> int:
    version = ros_version(args.ros_version, args.ros2_args is not None)
    if version == 1 and args.ros2_args is not None:
        print("lanetorch ros: --ros-args is for ROS 2 (drop --ros1)", file=sys.stderr)
        return 2
    if version == 2 and args.ros_args:
        print(f"lanetorch ros --ros2: unexpected argument {args.ros_args[0]!r} (ROS 2 "
              "arguments follow --ros-args, e.g. --ros-args -r __ns:=/car)", file=sys.stderr)
        return 2
    bad = [a for a in args.ros_args if ":=" not in a]
    if bad:
        print(f"lanetorch ros: unexpected argument {bad[0]!r} (ROS arguments look like "
              "name:=value)", file=sys.stderr)
        return 2
    # imports rospy or rclpy when the node starts; the rest of lanetorch imports neither
    from lanetorch.ros.node import run_node
    return run_node(preset=args.preset, checkpoint=args.checkpoint,
                    input_topic=args.input_topic, log_every_s=args.log_every_s, resize=args.resize,
                    ros_args=args.ros2_args if version == 2 else args.ros_args,
                    ros_version=version)
