"""``lanetorch play``: publish the images of ROS bags at their recorded rate, ROS 1 or ROS 2.

The ROS 2 command-line tools (``ros2 bag play``) are not on PyPI; this player needs only
rclpy (or rospy) and ``rosbags``. It reads ROS 1 ``.bag`` files and ROS 2 bag folders alike
and publishes every ``sensor_msgs/Image`` and ``CompressedImage`` message as recorded, without
decoding it: a malformed message is played as malformed. To ROS 2 the bytes of a ROS 2 bag
go out as they are (CDR); a ROS 1 bag's messages are rebuilt field by field (a ROS 2 header
has no ``seq``), and the other way round for ROS 1.

:func:`play` is the timing loop and knows no ROS: it hands each message to a *sink*
(:class:`Ros2Sink`, :class:`Ros1Sink`, or a test's stand-in) at its time.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from lanetorch.errors import InputError
from lanetorch.io.rosbag import COMPRESSED_TYPE, IMAGE_TYPE, IMAGE_TYPES, _bag_path, _open_reader
from lanetorch.io.rosbag import _typestore as _bag_typestore

DEFAULT_GAP_S = 0.1  # between the last message of a bag and the first of the next one
# After the publishers see their subscribers, the subscribers may not have seen the
# publishers yet (DDS discovery runs both ways); a best-effort reader drops what comes first.
# At the end, DDS sends the last messages after publish() returns: the player waits as long
# again before its node goes (Ros2Sink.flush).
ROS2_SETTLE_S = 1.0


@dataclass
class BagMessage:
    """One recorded message: ``raw`` as stored (ROS 1 serialisation or CDR, ``fmt`` "ros1" /
    "ros2"); :meth:`decoded` deserialises it (a rosbags message object)."""

    topic: str
    msgtype: str
    bag_time_ns: int
    raw: bytes
    fmt: str
    _reader: object = field(repr=False, default=None)
    restamp_ns: int | None = None  # set: publish with this header stamp instead

    def decoded(self):
        return self._reader.deserialize(self.raw, self.msgtype)


@dataclass
class PlayStats:
    """What :func:`play` did: messages ``sent`` per topic, seconds ``elapsed``, and the
    most it ran behind its schedule (``max_late_s``: publishing slower than the bag)."""

    sent: dict[str, int] = field(default_factory=dict)
    elapsed_s: float = 0.0
    max_late_s: float = 0.0
    loops: int = 0

    @property
    def total(self) -> int:
        return sum(self.sent.values())


def _norm(topic: str) -> str:
    return topic.strip("/")


def bag_topics(bags: list[Path], topics: list[str] | None = None) -> list[tuple[str, str]]:
    """The (topic, message type) pairs to play: the image topics of ``bags``, or only
    ``topics`` (each must be an image topic of at least one bag)."""
    found: dict[str, str] = {}
    for path in bags:
        with _open_reader(path) as reader:
            for conn in reader.connections:
                if conn.msgtype in IMAGE_TYPES:
                    found.setdefault(conn.topic, conn.msgtype)
    if topics:
        by_norm = {_norm(t): t for t in found}
        missing = [t for t in topics if _norm(t) not in by_norm]
        if missing:
            listing = ", ".join(sorted(found)) or "none"
            raise InputError(f"no image topic {missing[0]!r} in {', '.join(map(str, bags))} "
                             f"(image topics: {listing})")
        wanted = {by_norm[_norm(t)] for t in topics}
        found = {t: m for t, m in found.items() if t in wanted}
    if not found:
        raise InputError(f"{', '.join(map(str, bags))}: no sensor_msgs/Image or "
                         "CompressedImage topic to play")
    return sorted(found.items())


def iter_bag(path: Path, topics: set[str]) -> Iterator[BagMessage]:
    """The messages of ``topics`` in ``path``, in the bag's time order, one at a time."""
    fmt = "ros1" if path.suffix == ".bag" else "ros2"
    with _open_reader(path) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        if not conns:
            return
        try:
            for conn, bag_time_ns, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, int(bag_time_ns), bytes(raw), fmt,
                                 reader)
        except InputError:
            raise
        except Exception as exc:
            raise InputError(f"{path}: cannot read, the bag looks truncated or corrupt "
                             f"({type(exc).__name__}: {exc})") from exc


def play(bags: list[str | Path], sink, rate_hz: float | None = None, loop: bool = False,
         topics: list[str] | None = None, clock: Callable[[], float] = time.monotonic,
         sleep: Callable[[float], None] = time.sleep, on_message=None,
         should_stop: Callable[[], bool] = lambda: False,
         restamp: Callable[[], int] | None = None) -> PlayStats:
    """Publish the images of ``bags`` (in turn) through ``sink`` at their recorded times.

    ``sink.publish(msg: BagMessage)`` sends one message. ``rate_hz``: one message every
    ``1 / rate_hz`` seconds instead of the recorded times. ``loop``: start again after the
    last bag until ``should_stop()`` (or Ctrl-C). Each bag starts one message period after
    the previous one ended. ``on_message(msg)`` is told after each message (progress).
    ``restamp``: each message's header stamp becomes ``restamp()`` (ns, e.g.
    ``time.time_ns``) when it is published, so a subscriber measures its latency.
    Times are kept against a schedule, not slept one gap after another, so the rate holds
    when publishing takes time; how late it got is ``max_late_s``.
    """
    paths = [_bag_path(b) for b in bags]
    wanted = {t for t, _ in bag_topics(paths, topics)}
    stats = PlayStats()
    start = clock()
    offset_s = 0.0  # schedule time of the current bag's first message
    period_s = 1.0 / rate_hz if rate_hz else DEFAULT_GAP_S
    while True:
        for path in paths:
            first_ns = None
            last_t = 0.0
            count = 0
            for msg in iter_bag(path, wanted):
                if should_stop():
                    stats.elapsed_s = clock() - start
                    return stats
                if rate_hz:
                    t = offset_s + count / rate_hz
                else:
                    first_ns = msg.bag_time_ns if first_ns is None else first_ns
                    t = offset_s + (msg.bag_time_ns - first_ns) / 1e9
                    if count:
                        period_s = max(t - last_t, 0.0) or period_s
                wait_s = start + t - clock()
                if wait_s > 0:
                    sleep(wait_s)
                else:
                    stats.max_late_s = max(stats.max_late_s, -wait_s)
                if restamp is not None:
                    msg.restamp_ns = restamp()
                sink.publish(msg)
                stats.sent[msg.topic] = stats.sent.get(msg.topic, 0) + 1
                if on_message is not None:
                    on_message(msg)
                last_t, count = t, count + 1
            offset_s = last_t + period_s if count else offset_s
        stats.loops += 1
        if not loop or should_stop():
            break
    stats.elapsed_s = clock() - start
    return stats


# ------------------------------------------------------------------------------ the sinks

def _stamp(msg: BagMessage, src) -> tuple[int, int]:
    if msg.restamp_ns is not None:
        return divmod(int(msg.restamp_ns), 1_000_000_000)
    return int(src.header.stamp.sec), int(src.header.stamp.nanosec)


def ros2_cdr(msg: BagMessage) -> bytes:
    """The message as ROS 2 CDR bytes: a ROS 2 bag's as stored, a ROS 1 bag's (or a
    restamped one) rebuilt."""
    if msg.fmt == "ros2" and msg.restamp_ns is None:
        return msg.raw
    src = msg.decoded()
    store = _bag_typestore("ros2")
    types = store.types
    sec, nanosec = _stamp(msg, src)
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
        frame_id=str(src.header.frame_id))
    if msg.msgtype == COMPRESSED_TYPE:
        out = types[COMPRESSED_TYPE](header=header, format=src.format, data=src.data)
    else:
        out = types[IMAGE_TYPE](header=header, height=src.height, width=src.width,
                                encoding=src.encoding, is_bigendian=src.is_bigendian,
                                step=src.step, data=src.data)
    return bytes(store.serialize_cdr(out, msg.msgtype))


class Ros2Sink:
    """Publishes to ROS 2 through an rclpy node: reliable, keep last 10, as ``ros2 bag
    play`` does by default (best-effort subscribers, like the lane_detection node, match)."""

    def __init__(self, node, topic_types: list[tuple[str, str]]):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CompressedImage, Image

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        classes = {IMAGE_TYPE: Image, COMPRESSED_TYPE: CompressedImage}
        self.node = node
        self.publishers = {t: node.create_publisher(classes[m], t, qos) for t, m in topic_types}

    def subscribed(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.publishers.values())

    def publish(self, msg: BagMessage) -> None:
        self.publishers[msg.topic].publish(ros2_cdr(msg))  # rclpy publishes bytes as they are

    def flush(self, settle_s: float) -> None:
        """Let the last messages reach the subscribers before the node goes: DDS sends
        them after ``publish`` returns, and a participant destroyed at once takes the
        last one or two with it (seen: the 45th of 45 frames never arrived, and a
        best-effort reader cannot report the loss of a last message). Reliable readers
        are waited for until they acknowledge; best-effort ones get ``settle_s``."""
        from rclpy.duration import Duration

        for pub in self.publishers.values():
            pub.wait_for_all_acked(Duration(seconds=settle_s))
        time.sleep(settle_s)


class Ros1Sink:
    """Publishes to ROS 1 through rospy (the message rebuilt as a rospy message)."""

    def __init__(self, topic_types: list[tuple[str, str]]):
        import rospy
        from sensor_msgs.msg import CompressedImage, Image
        from std_msgs.msg import Header

        self._rospy, self._header_cls = rospy, Header
        self._classes = {IMAGE_TYPE: Image, COMPRESSED_TYPE: CompressedImage}
        self.publishers = {t: rospy.Publisher(t, self._classes[m], queue_size=10)
                           for t, m in topic_types}

    def subscribed(self) -> bool:
        return all(p.get_num_connections() > 0 for p in self.publishers.values())

    def flush(self, settle_s: float) -> None:
        """Nothing to wait for here (rospy is shut down after the last message)."""

    def publish(self, msg: BagMessage) -> None:
        src = msg.decoded()
        sec, nanosec = _stamp(msg, src)
        header = self._header_cls(seq=int(getattr(src.header, "seq", 0)),
                                  stamp=self._rospy.Time(sec, nanosec),
                                  frame_id=str(src.header.frame_id))
        cls = self._classes[msg.msgtype]
        data = bytes(memoryview(src.data))
        if msg.msgtype == COMPRESSED_TYPE:
            out = cls(header=header, format=src.format, data=data)
        else:
            out = cls(header=header, height=src.height, width=src.width, encoding=src.encoding,
                      is_bigendian=src.is_bigendian, step=src.step, data=data)
        self.publishers[msg.topic].publish(out)


def wait_for_subscribers(sink, timeout_s: float, spin: Callable[[], None] = lambda: None,
                         clock: Callable[[], float] = time.monotonic) -> bool:
    """Wait until every publisher of ``sink`` has a subscriber; False after ``timeout_s``."""
    deadline = clock() + timeout_s
    while not sink.subscribed():
        if clock() > deadline:
            return False
        spin()
        time.sleep(0.05)
    return True


@contextlib.contextmanager
def ros2_node(name: str, ros_args: list[str] | None) -> Iterator:
    """An rclpy node for the player; shut down on exit."""
    import rclpy

    rclpy.init(args=["lanetorch-play", *(["--ros-args", *ros_args] if ros_args else [])])
    node = rclpy.create_node(name)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
