"""``lanetorch play BAG...``: publish the images of ROS 1 or ROS 2 bags at their recorded rate."""

from __future__ import annotations

import argparse
import sys

HELP = ("publish the images of ROS bags (ROS 1 .bag or ROS 2 folder) at their recorded "
        "rate, to ROS 1 or ROS 2 (--ros2): a bag player for pip-only installs")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="+", metavar="BAG",
                        help="ROS 1 .bag files or ROS 2 bag folders, played one after another")
    version = parser.add_mutually_exclusive_group()
    version.add_argument("--ros1", dest="ros_version", action="store_const", const=1,
                         help="publish to ROS 1 (rospy; the default when rospy imports)")
    version.add_argument("--ros2", dest="ros_version", action="store_const", const=2,
                         help="publish to ROS 2 (rclpy: `make ros2`)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="one message every 1/HZ s instead of the recorded times")
    parser.add_argument("--loop", action="store_true", help="play again and again (Ctrl-C stops)")
    parser.add_argument("--topic", action="append", default=None, metavar="TOPIC",
                        help="play only this image topic (repeatable; default: every "
                             "sensor_msgs/Image and CompressedImage topic)")
    parser.add_argument("--wait-for-subscribers", type=float, default=None, metavar="S",
                        nargs="?", const=60.0,
                        help="start only when every topic has a subscriber (give up after "
                             "S seconds, default 60)")
    parser.add_argument("--restamp", action="store_true",
                        help="set each header stamp to the time it is published (a subscriber "
                             "then measures latency; the lane_detection outputs carry it)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    parser.add_argument("ros_args", nargs="*", metavar="NAME:=VALUE",
                        help="ROS 1 remappings, passed to rospy")
    parser.add_argument("--ros-args", dest="ros2_args", nargs=argparse.REMAINDER, default=None,
                        metavar="ARG", help="ROS 2 arguments for rclpy (-r from:=to, ...); "
                                            "implies --ros2")


def _err(text: str) -> int:
    print(f"lanetorch play: {text}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from lanetorch.cli.ros import ros_version
    from lanetorch.errors import InputError
    from lanetorch.io.progress import Progress
    from lanetorch.io.rosbag import _bag_path
    from lanetorch.ros import player

    version = ros_version(args.ros_version, args.ros2_args is not None)
    if args.rate is not None and not args.rate > 0:
        return _err(f"--rate must be > 0, not {args.rate}")
    bad = [a for a in args.ros_args if ":=" not in a]
    if bad or (version == 2 and args.ros_args):
        return _err(f"unexpected argument {(bad or args.ros_args)[0]!r} (ROS 1 remappings look "
                    "like name:=value; ROS 2 arguments follow --ros-args)")
    try:
        paths = [_bag_path(b) for b in args.bags]
        topic_types = player.bag_topics(paths, args.topic)
    except InputError as exc:
        return _err(str(exc))
    try:
        if version == 2:
            try:
                import rclpy  # noqa: F401
            except ImportError as exc:
                return _err(f"cannot import rclpy in {sys.executable} ({exc}): run `make ros2` "
                            "and use .venv-ros2/bin/lanetorch play --ros2")
            with player.ros2_node("lanetorch_play", args.ros2_args) as node:
                return _play(args, paths, topic_types, player.Ros2Sink(node, topic_types),
                             Progress, player, settle_s=player.ROS2_SETTLE_S)
        try:
            import rospy
        except ImportError as exc:
            return _err(f"cannot import rospy in {sys.executable} ({exc}): run `make ros` and "
                        "use .venv-ros/bin/lanetorch play (or --ros2 for ROS 2)")
        rospy.init_node("lanetorch_play", anonymous=True,
                        argv=[sys.argv[0], *args.ros_args], disable_signals=True)
        try:
            return _play(args, paths, topic_types, player.Ros1Sink(topic_types), Progress,
                         player, settle_s=0.0)
        finally:
            rospy.signal_shutdown("done")
    except InputError as exc:
        return _err(str(exc))


def _play(args, paths, topic_types, sink, Progress, player, settle_s: float) -> int:
    import time

    names = ", ".join(t for t, _ in topic_types)
    if args.wait_for_subscribers is not None:
        if not player.wait_for_subscribers(sink, args.wait_for_subscribers):
            return _err(f"no subscriber on every one of {names} after "
                        f"{args.wait_for_subscribers:.0f} s")
        time.sleep(settle_s)
    total = None if args.loop else _count(paths, topic_types)
    interrupted = False
    with Progress(total, "play", unit="msgs", enabled=None if not args.quiet else False) as bar:
        try:
            stats = player.play(paths, sink, rate_hz=args.rate, loop=args.loop,
                                topics=[t for t, _ in topic_types],
                                on_message=lambda _m: bar.update(),
                                restamp=time.time_ns if args.restamp else None)
        except KeyboardInterrupt:
            interrupted, stats = True, None
    if not interrupted:
        sink.flush(settle_s)
    if not args.quiet and stats is not None:
        rate = stats.total / stats.elapsed_s if stats.elapsed_s > 0 else 0.0
        print(f"played {stats.total} messages on {names} in {stats.elapsed_s:.1f} s "
              f"({rate:.1f} msgs/s), at most {1000 * stats.max_late_s:.0f} ms behind the bag's "
              "times", file=sys.stderr)
    if interrupted and not args.quiet:
        print(f"stopped after {bar.count} messages", file=sys.stderr)
    return 0


def _count(paths, topic_types) -> int:
    from lanetorch.io.rosbag import _open_reader

    wanted = {t for t, _ in topic_types}
    n = 0
    for path in paths:
        with _open_reader(path) as reader:
            n += sum(c.msgcount for c in reader.connections if c.topic in wanted)
    return n
