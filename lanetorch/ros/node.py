"""The ``lane_detection`` node: camera image in; annotated image, bird's-eye view, lanes out.

One node for ROS 1 and ROS 2, the version chosen at start (``run_node(ros_version=...)``):

* :class:`LaneNode` is the per-frame logic (decode, detect, publish, count, log), written
  once. It touches neither rospy nor rclpy: its publishers, message classes, logger and
  clock are handed in, so tests drive it with plain objects.
* :class:`FrameInbox` is the ROS 2 node's queue of one: the executor thread puts each
  message in, a worker thread takes the newest out, and a message replaced before it was
  taken is counted as dropped. (rospy's ``queue_size=1`` does this for ROS 1.)
* :func:`run_node` wires the node to rospy (ROS 1) or rclpy (ROS 2); the two private
  functions it calls are the only places those are imported.

Topics (relative, so they follow the node's namespace)::

    in   camera/image_raw             sensor_msgs/Image, any encoding lanetorch.io.rosbag reads
    in   camera/image_raw/compressed  sensor_msgs/CompressedImage, jpeg or png (ROS 2)
    out  lane_detection/annotate      sensor_msgs/Image bgr8, input size, input stamp + frame_id
    out  lane_detection/birdseye      sensor_msgs/Image bgr8, checkpoint's bev_size, same header
    out  lane_detection/lanes         std_msgs/String, one JSON lane record (lanes_msg.py)
"""

from __future__ import annotations

import copy
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lanetorch.errors import InputError
from lanetorch.ros.image_msg import bgr8_image, decode_bgr, describe, problem_kind, stamp_ns
from lanetorch.ros.lanes_msg import lane_json

NODE_NAME = "lane_detection"
DEFAULT_INPUT_TOPIC = "camera/image_raw"
COMPRESSED_SUFFIX = "/compressed"  # image_transport's name for the compressed stream
ANNOTATE_TOPIC = "lane_detection/annotate"
BIRDSEYE_TOPIC = "lane_detection/birdseye"
LANES_TOPIC = "lane_detection/lanes"
# The subscriber keeps only the newest frame (queue_size=1) so a slow node drops frames
# instead of falling behind. rospy can only drop whole messages it has read: its socket
# buffer must hold several frames, or old frames pile up in the kernel and the lag grows.
# 64 MiB holds about eight 1920x1080 bgr8 frames.
SUBSCRIBER_BUFF_SIZE = 64 * 1024 * 1024
DEFAULT_LOG_EVERY_S = 5.0
# ROS 2 reader history (best effort, keep last 5, as ROS 2's sensor-data QoS): the executor
# thread empties it into the FrameInbox (the queue of one) as frames come, so it adds no lag;
# it only holds frames that arrive while the executor waits for the GIL. A longer wait
# overwrites frames inside DDS, unreported (seen: 5 of 45 at 30 Hz on a loaded 2-core
# machine); PublicationGaps counts them from the publisher's sequence numbers.
ROS2_INPUT_DEPTH = 5
# rmw's value for "this middleware gives no sequence numbers" (UINT64_MAX)
RMW_SEQUENCE_NUMBER_UNSUPPORTED = 2**64 - 1
ROS2_OUTPUT_DEPTH = 5


@dataclass
class NodeStats:
    """Counters since start: ``processed`` frames, ``skipped`` malformed messages by kind,
    ``dropped`` frames the queue of one threw away (ROS 1: header.seq gaps; ROS 2: frames
    replaced in the FrameInbox, and frames DDS overwrote in the reader history, see
    :meth:`LaneNode.count_sequence_gap`) and ``lost`` frames DDS reported lost in transport
    (ROS 2)."""

    processed: int = 0
    dropped: int = 0
    lost: int = 0
    sequence_gaps: int = 0  # ROS 2: frames the publisher sent that never reached the node
    skipped: dict[str, int] = field(default_factory=dict)
    processing_s: float = 0.0


class LaneNode:
    """The subscriber callback of the node.

    ``detector``: has ``process([bgr], [source]) -> [result]`` (``result.annotated_bgr``,
    ``result.birdseye_bgr``, ``result.record``), e.g. :class:`lanetorch.pipeline.LaneDetector`.
    ``publishers``: ``{"annotate", "birdseye", "lanes"}`` -> objects with ``publish(msg)``.
    ``image_cls`` / ``string_cls``: the ``sensor_msgs/Image`` and ``std_msgs/String`` classes.
    ``log_info`` / ``log_warn``: one-argument loggers. ``clock``: seconds, monotonic.
    ``ros_version``: 1 counts drops from ``header.seq`` gaps; 2 (no seq in ROS 2 headers)
    from :meth:`count_dropped` and :meth:`count_lost`.
    """

    def __init__(self, detector, publishers: dict, image_cls, string_cls,
                 log_info: Callable[[str], None], log_warn: Callable[[str], None],
                 source: str = DEFAULT_INPUT_TOPIC, log_every_s: float = DEFAULT_LOG_EVERY_S,
                 clock: Callable[[], float] = time.monotonic, ros_version: int = 1):
        self.detector = detector
        self.publishers = publishers
        self.image_cls, self.string_cls = image_cls, string_cls
        self.log_info, self.log_warn = log_info, log_warn
        self.source = source
        self.log_every_s = log_every_s
        self.clock = clock
        self.ros_version = ros_version
        self.stats = NodeStats()
        self._last_seq: int | None = None
        self._window_start = clock()
        self._window_frames = 0
        self._lost_hint_given = False

    def callback(self, msg) -> None:
        """Process one image message; a bad one is logged (once per kind) and skipped."""
        where = describe(msg, self.source)
        try:
            bgr = decode_bgr(msg, where)
        except InputError as exc:
            self._skip(problem_kind(msg), str(exc))
            return
        start = self.clock()
        try:
            result = self.detector.process([bgr], [where])[0]
        except InputError as exc:
            # e.g. a frame whose size the checkpoint was not fitted for
            self._skip(f"frame rejected by the detector ({bgr.shape[1]}x{bgr.shape[0]})",
                       str(exc))
            return
        except Exception as exc:  # the node stays up; the traceback is logged once per kind
            self._skip(f"detector error {type(exc).__name__}",
                       f"{where}: detector failed:\n{traceback.format_exc()}")
            return
        header = msg.header
        in_seq = int(getattr(header, "seq", 0) or 0)
        # each output gets its own copy: rospy's publish() overwrites header.seq in place
        # with the publisher's counter (stamp and frame_id are the input's)
        self.publishers["annotate"].publish(
            bgr8_image(self.image_cls, result.annotated_bgr, copy.copy(header)))
        self.publishers["birdseye"].publish(
            bgr8_image(self.image_cls, result.birdseye_bgr, copy.copy(header)))
        self.publishers["lanes"].publish(self.string_cls(data=lane_json(
            result.record, self.stats.processed, self.source, stamp_ns(header))))
        self._count(in_seq, self.clock() - start)

    def count_dropped(self, n: int = 1) -> None:
        """``n`` frames were thrown away by the queue of one before they were processed."""
        self.stats.dropped += n

    def count_sequence_gap(self, n: int) -> None:
        """``n`` more frames of the publisher never reached the subscription callback (gaps in
        its publication sequence numbers, :class:`PublicationGaps`). Those DDS reported lost
        in transport are in ``lost``; the rest it overwrote in the reader history while the
        node fell behind, and :attr:`dropped` counts them."""
        self.stats.sequence_gaps += max(0, n)

    @property
    def dropped(self) -> int:
        """Frames the node threw away unprocessed: replaced in its queue of one, or (ROS 2)
        overwritten in the DDS reader history before the executor took them."""
        s = self.stats
        return s.dropped + max(0, s.sequence_gaps - s.lost)

    def count_lost(self, n: int) -> None:
        """DDS reports ``n`` more frames lost between the camera and this node."""
        if n <= 0:
            return
        self.stats.lost += n
        if not self._lost_hint_given:
            self._lost_hint_given = True
            self.log_warn(f"{n} frame(s) lost in transport before reaching the node (best "
                          "effort over UDP drops large images when socket buffers are small): "
                          "see docs/ros.md, 'Large images over Fast DDS'")

    def _skip(self, kind: str, detail: str) -> None:
        n = self.stats.skipped.get(kind, 0)
        self.stats.skipped[kind] = n + 1
        if n == 0:
            self.log_warn(f"skipping malformed input ({kind}); further messages of this kind "
                          f"are skipped without a log line: {detail}")

    def _count(self, seq: int, processing_s: float) -> None:
        stats = self.stats
        stats.processed += 1
        stats.processing_s += processing_s
        if self.ros_version == 1:
            if self._last_seq is not None and seq > self._last_seq + 1:
                stats.dropped += seq - self._last_seq - 1
            self._last_seq = seq  # a looping bag restarts seq: no gap is counted then
        self._window_frames += 1
        now = self.clock()
        if now - self._window_start >= self.log_every_s:
            self.log_info(self.summary(self._window_frames / (now - self._window_start)))
            self._window_start, self._window_frames = now, 0

    def summary(self, rate_hz: float | None = None) -> str:
        """One log line: frames/s, mean processing time, drops and skips so far."""
        s = self.stats
        mean_ms = 1000.0 * s.processing_s / s.processed if s.processed else 0.0
        parts = [f"{rate_hz:.1f} frames/s" if rate_hz is not None else "",
                 f"{s.processed} frames processed", f"{mean_ms:.0f} ms/frame"]
        if self.ros_version == 1:
            parts.append(f"{s.dropped} dropped by the queue of one (header.seq gaps)")
        else:
            parts.append(f"{self.dropped} dropped by the queue of one, {s.lost} lost in "
                         "transport")
        if s.skipped:
            parts.append("skipped " + ", ".join(f"{n} x {k}" for k, n in s.skipped.items()))
        return ", ".join(p for p in parts if p)


class PublicationGaps:
    """Frames a ROS 2 publisher sent that never reached the subscription, from the
    ``publication_sequence_number`` of each message's info (1, 2, 3, ... per publisher).

    DDS overwrites unseen, and does not report, what a keep-last reader history cannot hold
    while the executor is late; a best-effort frame lost in transport leaves a gap too. ROS 2
    headers have no ``seq``, so this is how the node counts every frame it missed.
    :meth:`see` returns the frames missed just before this message. Counted only while one
    publisher is matched (the number of another's messages tells nothing) and when the
    middleware gives numbers; a number at or below the last one (a new publisher, say)
    starts again without a gap; nothing is counted before the first message.

    Example:
        >>> gaps = PublicationGaps()
        >>> [gaps.see(n, publishers=1) for n in (1, 2, 5, 6, 1, 3)]
        [0, 0, 2, 0, 0, 1]
    """

    def __init__(self):
        self._last: int | None = None

    def see(self, sequence_number: int | None, publishers: int) -> int:
        if (sequence_number is None or sequence_number <= 0
                or sequence_number >= RMW_SEQUENCE_NUMBER_UNSUPPORTED or publishers != 1):
            self._last = None
            return 0
        last, self._last = self._last, sequence_number
        if last is None or sequence_number <= last:
            return 0
        return sequence_number - last - 1


class FrameInbox:
    """A queue of one between the ROS 2 executor and the detection worker.

    :meth:`put` keeps only the newest message and returns True when it replaced one that
    was never taken (a dropped frame). Raw ``Image`` and ``CompressedImage`` may both be
    published for one camera (image_transport does): the first transport to deliver is
    used and messages of the other are ignored, so no frame is processed twice.
    ``log_info``: told once which transport is used and once that the other is ignored.

    Example:
        >>> box = FrameInbox()
        >>> box.put("a", "raw"), box.put("b", "raw"), box.take(0.0)
        (False, True, 'b')
    """

    def __init__(self, log_info: Callable[[str], None] = lambda _msg: None):
        self._cond = threading.Condition()
        self._msg = None
        self._closed = False
        self.transport: str | None = None
        self.ignored = 0
        self.log_info = log_info

    def put(self, msg, transport: str = "raw") -> bool:
        """Offer ``msg`` (from ``transport``); True when an untaken message was replaced."""
        with self._cond:
            if self.transport is None:
                self.transport = transport
                self.log_info(f"receiving {transport} images")
            elif transport != self.transport:
                self.ignored += 1
                if self.ignored == 1:
                    self.log_info(f"{transport} images arrive too; ignoring them (using "
                                  f"{self.transport}, which came first)")
                return False
            replaced = self._msg is not None
            self._msg = msg
            self._cond.notify()
            return replaced

    def take(self, timeout_s: float):
        """The newest message, waiting up to ``timeout_s``; None when none came or closed."""
        with self._cond:
            if self._msg is None and not self._closed:
                self._cond.wait(timeout_s)
            msg, self._msg = self._msg, None
            return msg

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


def _warm_up(detector, image_size: tuple[int, int]) -> None:
    """Run one black frame so the first camera frame is not slowed by lazy set-up."""
    width, height = image_size
    quiet = getattr(detector, "quiet", None)
    if quiet is not None:  # a black frame has no lanes: no "unable to detect lanes" for it
        detector.quiet = True
    try:
        detector.process([np.zeros((height, width, 3), np.uint8)], ["warm-up"])
    finally:
        if quiet is not None:
            detector.quiet = quiet
        detector.reset()


def _load_checkpoint(preset: str | None, checkpoint: str | None):
    from lanetorch.checkpoint import load, load_preset
    return load(checkpoint) if checkpoint else load_preset(preset)


@dataclass
class NodeSettings:
    """What the node runs with: the command line's values, else the ROS parameters'."""

    preset: str | None = None
    checkpoint: str | None = None
    input_topic: str = DEFAULT_INPUT_TOPIC
    log_every_s: float = DEFAULT_LOG_EVERY_S
    resize: bool = False


def resolve_settings(preset, checkpoint, input_topic, log_every_s, resize,
                     get_param: Callable[[str, object], object]) -> NodeSettings:
    """Command-line values (not None) win; the others come from ``get_param(name, default)``
    (rospy's private ``~name`` parameters or the ROS 2 node's parameters)."""
    if checkpoint is None and preset is None:
        checkpoint = get_param("checkpoint", "") or None
        preset = get_param("preset", "") or None
    return NodeSettings(
        preset=preset, checkpoint=checkpoint,
        input_topic=input_topic or str(get_param("input_topic", DEFAULT_INPUT_TOPIC)
                                       or DEFAULT_INPUT_TOPIC),
        log_every_s=float(log_every_s if log_every_s is not None
                          else get_param("log_every_s", DEFAULT_LOG_EVERY_S)),
        resize=_as_bool(resize if resize is not None else get_param("resize", False)))


def _as_bool(value) -> bool:
    if isinstance(value, str):  # a launch file's "true" / "false"
        return value.strip().lower() in ("1", "true", "yes", "on")
    return bool(value)


def _build_detector(settings: NodeSettings, detector_factory):
    """(checkpoint, warmed-up detector); InputError / ValueError / OSError when it fails."""
    ckpt = _load_checkpoint(settings.preset, settings.checkpoint)
    if detector_factory is None:
        from lanetorch.pipeline import LaneDetector as detector_factory
    detector = detector_factory(ckpt, resize=settings.resize)
    _warm_up(detector, ckpt.image_size)
    return ckpt, detector


def _ready_line(ckpt, topic_in: str, topics_out: list[str]) -> str:
    return (f"ready, checkpoint {ckpt.name!r} ({ckpt.image_size[0]}x{ckpt.image_size[1]}), "
            f"listening on {topic_in}, publishing {', '.join(topics_out)}")


NO_CHECKPOINT = ("give --preset NAME or --checkpoint FILE (or the preset / checkpoint "
                 "parameter)")


def run_node(preset: str | None = None, checkpoint: str | None = None,
             input_topic: str | None = None, log_every_s: float | None = None,
             resize: bool | None = None, ros_args: list[str] | None = None,
             detector_factory=None, ros_version: int = 1) -> int:
    """Start ROS, build the detector and spin until shutdown; returns the exit status.

    ``ros_version`` 1 (rospy) or 2 (rclpy). Arguments left ``None`` come from the node's
    parameters (ROS 1: private ``~preset``, ``~checkpoint``, ``~input_topic``,
    ``~log_every_s``, ``~resize``, which the launch file sets; ROS 2: the node's parameters
    of the same names). ``resize``: frames of another size are resized to the checkpoint's
    image size (otherwise they are skipped with a log line).
    ``ros_args``: ROS 1 ``name:=value`` remappings and ``__name:=``; ROS 2 the arguments of
    ``--ros-args`` (``-r from:=to``, ``-p name:=value``, ...).
    ``detector_factory(ckpt, resize=...)`` builds the detector (default
    :class:`lanetorch.pipeline.LaneDetector`).
    """
    if ros_version == 2:
        return _run_ros2(preset, checkpoint, input_topic, log_every_s, resize, ros_args,
                         detector_factory)
    return _run_ros1(preset, checkpoint, input_topic, log_every_s, resize, ros_args,
                     detector_factory)


def _run_ros1(preset, checkpoint, input_topic, log_every_s, resize, ros_args,
              detector_factory) -> int:
    try:
        import rospy
        from sensor_msgs.msg import Image
        from std_msgs.msg import String
    except ImportError as exc:
        print(f"lanetorch ros: cannot import rospy in {sys.executable} ({exc}). Run "
              "`make ros` and use .venv-ros/bin/lanetorch (Debian: apt-get install ros-core "
              "python3-rospy python3-sensor-msgs), or source /opt/ros/noetic/setup.bash. "
              "For ROS 2: `make ros2` and .venv-ros2/bin/lanetorch ros --ros2.",
              file=sys.stderr)
        return 2
    rospy.init_node(NODE_NAME, argv=[sys.argv[0], *(ros_args or [])])
    settings = resolve_settings(preset, checkpoint, input_topic, log_every_s, resize,
                                lambda name, default: rospy.get_param(f"~{name}", default))
    if settings.checkpoint is None and settings.preset is None:
        rospy.logfatal(f"lane_detection: {NO_CHECKPOINT}")
        return 2
    try:
        ckpt, detector = _build_detector(settings, detector_factory)
    except (InputError, ValueError, OSError) as exc:
        rospy.logfatal(f"lane_detection: {exc}")
        return 2
    publishers = {
        "annotate": rospy.Publisher(ANNOTATE_TOPIC, Image, queue_size=2),
        "birdseye": rospy.Publisher(BIRDSEYE_TOPIC, Image, queue_size=2),
        "lanes": rospy.Publisher(LANES_TOPIC, String, queue_size=10),
    }
    resolved_input = rospy.resolve_name(settings.input_topic)
    node = LaneNode(detector, publishers, Image, String, rospy.loginfo, rospy.logwarn,
                    source=resolved_input, log_every_s=settings.log_every_s)
    rospy.Subscriber(settings.input_topic, Image, node.callback, queue_size=1,
                     buff_size=SUBSCRIBER_BUFF_SIZE, tcp_nodelay=True)
    rospy.on_shutdown(lambda: rospy.loginfo(f"lane_detection: stopping; {node.summary()}"))
    rospy.loginfo("lane_detection: " + _ready_line(
        ckpt, resolved_input, [rospy.resolve_name(t) for t in
                               (ANNOTATE_TOPIC, BIRDSEYE_TOPIC, LANES_TOPIC)]))
    rospy.spin()
    return 0


def _run_ros2(preset, checkpoint, input_topic, log_every_s, resize, ros_args,
              detector_factory) -> int:
    try:
        import rclpy
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import CompressedImage, Image
        from std_msgs.msg import String
    except ImportError as exc:
        print(f"lanetorch ros --ros2: cannot import rclpy in {sys.executable} ({exc}). Run "
              "`make ros2` and use .venv-ros2/bin/lanetorch ros --ros2, or source your ROS 2 "
              "install (/opt/ros/jazzy/setup.bash) in a Python that has lanetorch.",
              file=sys.stderr)
        return 2
    # Ctrl-C and SIGTERM (ros2 launch's stop) set ``stop``; the spin loop below sees it
    # within 0.2 s and the node says goodbye while its context still works. (rclpy's own
    # handlers would shut the context down first, and the last log line could not go out.)
    rclpy.init(args=[sys.argv[0], *(["--ros-args", *ros_args] if ros_args else [])],
               signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    ros_node = rclpy.create_node(NODE_NAME)
    log = ros_node.get_logger()
    worker: threading.Thread | None = None
    inbox: FrameInbox | None = None
    lane_node: LaneNode | None = None
    try:
        defaults = {"preset": "", "checkpoint": "", "input_topic": DEFAULT_INPUT_TOPIC,
                    "log_every_s": DEFAULT_LOG_EVERY_S, "resize": False}
        any_type = ParameterDescriptor(dynamic_typing=True)  # -p log_every_s:=2 is an int
        for name, default in defaults.items():
            ros_node.declare_parameter(name, default, any_type)
        settings = resolve_settings(
            preset, checkpoint, input_topic, log_every_s, resize,
            lambda name, default: ros_node.get_parameter(name).value)
        if settings.checkpoint is None and settings.preset is None:
            log.fatal(NO_CHECKPOINT)
            return 2
        try:
            ckpt, detector = _build_detector(settings, detector_factory)
        except (InputError, ValueError, OSError) as exc:
            log.fatal(str(exc))
            return 2
        # outputs: reliable, as ROS 2 tools expect by default (rviz2, ros2 topic echo)
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=ROS2_OUTPUT_DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
        publishers = {
            "annotate": ros_node.create_publisher(Image, ANNOTATE_TOPIC, out_qos),
            "birdseye": ros_node.create_publisher(Image, BIRDSEYE_TOPIC, out_qos),
            "lanes": ros_node.create_publisher(String, LANES_TOPIC, out_qos),
        }
        resolved_input = ros_node.resolve_topic_name(settings.input_topic)
        lane_node = LaneNode(detector, publishers, Image, String, log.info, log.warning,
                             source=resolved_input, log_every_s=settings.log_every_s,
                             ros_version=2)
        inbox = FrameInbox(log.info)
        # input: sensor-data QoS (best effort, keep last): a camera publishing best effort
        # or reliable both match
        in_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=ROS2_INPUT_DEPTH,
                            reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)

        subscriptions = {}

        def offer(transport):
            gaps = PublicationGaps()

            def cb(msg, info):
                if inbox.transport in (None, transport):  # (the other transport is ignored)
                    lane_node.count_sequence_gap(gaps.see(
                        info.get("publication_sequence_number"),
                        subscriptions[transport].get_publisher_count()))
                if inbox.put(msg, transport):
                    lane_node.count_dropped(1)
            return cb

        for topic, cls, transport in ((settings.input_topic, Image, "raw"),
                                      (settings.input_topic + COMPRESSED_SUFFIX,
                                       CompressedImage, "compressed")):
            subscriptions[transport] = _subscribe_counting_losses(
                ros_node, cls, topic, offer(transport), in_qos, lane_node.count_lost)
        worker = threading.Thread(target=_detection_worker, args=(inbox, lane_node, log),
                                  name="lane_detection", daemon=True)
        worker.start()
        log.info(_ready_line(ckpt, f"{resolved_input} (+{COMPRESSED_SUFFIX})",
                             [ros_node.resolve_topic_name(t) for t in
                              (ANNOTATE_TOPIC, BIRDSEYE_TOPIC, LANES_TOPIC)]))
        executor = SingleThreadedExecutor()
        executor.add_node(ros_node)
        try:
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=0.2)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return 0
    finally:
        if inbox is not None:
            inbox.close()
        if worker is not None:
            worker.join(10.0)  # the frame in progress finishes
        if lane_node is not None:
            log.info(f"stopping; {lane_node.summary()}")
        ros_node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _subscribe_counting_losses(ros_node, cls, topic, callback, qos, count_lost):
    """A subscription whose DDS 'message lost' events go to ``count_lost(n)`` (where the
    middleware reports them; without the event it is a plain subscription)."""
    try:
        from rclpy.event_handler import SubscriptionEventCallbacks
        events = SubscriptionEventCallbacks(
            message_lost=lambda info: count_lost(int(info.total_count_change)))
        return ros_node.create_subscription(cls, topic, callback, qos, event_callbacks=events)
    except Exception:  # e.g. UnsupportedEventTypeError from another middleware
        return ros_node.create_subscription(cls, topic, callback, qos)


def _detection_worker(inbox: FrameInbox, lane_node: LaneNode, log) -> None:
    """Take the newest frame, process and publish it, until the inbox is closed."""
    while True:
        msg = inbox.take(0.2)
        if msg is None:
            if inbox.closed:
                return
            continue
        try:
            lane_node.callback(msg)
        except Exception as exc:  # publishing after shutdown began: stop quietly
            if inbox.closed:
                return
            log.error(f"publishing failed ({type(exc).__name__}: {exc})")
