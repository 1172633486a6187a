"""The lane_detection node's per-frame logic and message conversions, without ROS.

``LaneNode`` gets plain stand-ins for rospy's publishers and message classes, so these tests
run anywhere; tests/test_ros_node.py runs the same node against a real roscore.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.checkpoint import load_preset
from lanetorch.errors import InputError
from lanetorch.io.rosbag import bgr_to_encoding
from lanetorch.pipeline import LaneDetector
from lanetorch.ros.image_msg import bgr8_image, decode_bgr, stamp_ns
from lanetorch.ros.lanes_msg import lane_json
from lanetorch.ros.node import LaneNode


class Msg(SimpleNamespace):
    """Stands in for a genpy message class: keyword fields in, attributes out."""


class Recorder:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def header(seq: int, stamp_ns_: int, frame_id: str = "camera") -> Msg:
    return Msg(seq=seq, stamp=Msg(secs=stamp_ns_ // 10**9, nsecs=stamp_ns_ % 10**9),
               frame_id=frame_id)


def image_msg(bgr: np.ndarray, seq: int, stamp: int, encoding: str = "bgr8",
              pad_bytes: int = 0) -> Msg:
    pixels = np.ascontiguousarray(bgr_to_encoding(bgr, encoding))
    rows = pixels.view(np.uint8).reshape(pixels.shape[0], -1)
    rows = np.pad(rows, ((0, 0), (0, pad_bytes)))
    return Msg(header=header(seq, stamp), height=bgr.shape[0], width=bgr.shape[1],
               encoding=encoding, is_bigendian=0, step=rows.shape[1], data=rows.tobytes())


@pytest.fixture(scope="module")
def gem_frame():
    return cv2.imread(str(shared_path("mp1", "frames", "test.png")))


@pytest.fixture
def node_parts():
    logs = {"info": [], "warn": []}
    pubs = {"annotate": Recorder(), "birdseye": Recorder(), "lanes": Recorder()}
    return logs, pubs


def make_node(detector, node_parts, clock=None, log_every_s=5.0):
    logs, pubs = node_parts
    return LaneNode(detector, pubs, Msg, Msg, logs["info"].append, logs["warn"].append,
                    source="/camera/image_raw", log_every_s=log_every_s,
                    clock=clock or Clock())


def test_frame_in_gives_annotated_birdseye_and_lanes_with_the_input_stamp(gem_frame,
                                                                         node_parts):
    ckpt = load_preset("gem")
    node = make_node(LaneDetector(ckpt, quiet=True), node_parts)
    stamp = 1_700_000_000_123_456_789
    node.callback(image_msg(gem_frame, 7, stamp, encoding="rgb8", pad_bytes=6))
    logs, pubs = node_parts
    (ann,), (bev,), (lanes,) = pubs["annotate"].sent, pubs["birdseye"].sent, pubs["lanes"].sent
    h, w = gem_frame.shape[:2]
    assert (ann.width, ann.height, ann.encoding, ann.step) == (w, h, "bgr8", 3 * w)
    assert (bev.width, bev.height) == tuple(ckpt.bev_size)
    for out in (ann, bev):
        assert stamp_ns(out.header) == stamp and out.header.frame_id == "camera"
        assert len(out.data) == out.height * out.step
    # the annotated picture is the input with lanes drawn on, not a blank or another frame
    ann_bgr = decode_bgr(ann, "annotate")
    assert np.mean(np.abs(ann_bgr.astype(int) - gem_frame.astype(int))) < 40
    record = json.loads(lanes.data)
    assert record["stamp_ns"] == stamp and record["source"] == "/camera/image_raw"
    assert {"detected", "left", "right", "curvature_m", "offset_m"} <= record.keys()
    assert logs["warn"] == []


class FakeDetector:
    """Records calls; returns fixed pictures (the node's bookkeeping is under test here)."""

    def __init__(self, fail_with: Exception | None = None):
        self.calls = 0
        self.fail_with = fail_with

    def process(self, frames, sources=None):
        self.calls += 1
        if self.fail_with is not None:
            raise self.fail_with
        (bgr,) = frames
        return [SimpleNamespace(annotated_bgr=bgr, birdseye_bgr=np.zeros((40, 20, 3), np.uint8),
                                record={"detected": False, "left": None, "right": None,
                                        "curvature_m": float("nan"), "offset_m": None})]


def test_malformed_messages_are_logged_once_per_kind_and_skipped(node_parts):
    det = FakeDetector()
    node = make_node(det, node_parts)
    good = np.full((6, 8, 3), 90, np.uint8)
    unknown = image_msg(good, 1, 10)
    unknown.encoding = "yuv-made-up"
    short = image_msg(good, 2, 20)
    short.data = short.data[:-5]
    other_unknown = image_msg(good, 3, 30)
    other_unknown.encoding = "another-made-up"
    for msg in (unknown, short, unknown, short, other_unknown, short):
        node.callback(msg)
    node.callback(image_msg(good, 4, 40))  # the node is still up and processes good frames
    logs, pubs = node_parts
    assert det.calls == 1 and len(pubs["annotate"].sent) == 1
    assert node.stats.skipped == {"unknown encoding 'yuv-made-up'": 2,
                                  "image size, step and data length disagree": 3,
                                  "unknown encoding 'another-made-up'": 1}
    assert len(logs["warn"]) == 3  # one line per kind
    assert any("data length" in w and "height*step" in w for w in logs["warn"])
    assert "skipped" in node.summary() and "3 x image size" in node.summary()


def test_detector_errors_are_logged_once_and_the_node_keeps_going(node_parts):
    logs, pubs = node_parts
    det = FakeDetector(fail_with=InputError("frame is 8x6 but checkpoint 'gem' expects 640x480"))
    node = make_node(det, node_parts)
    frame = np.zeros((6, 8, 3), np.uint8)
    node.callback(image_msg(frame, 1, 10))
    node.callback(image_msg(frame, 2, 20))
    det.fail_with = RuntimeError("boom")
    node.callback(image_msg(frame, 3, 30))
    node.callback(image_msg(frame, 4, 40))
    det.fail_with = None
    node.callback(image_msg(frame, 5, 50))
    assert len(logs["warn"]) == 2
    assert "expects 640x480" in logs["warn"][0] and "RuntimeError: boom" in logs["warn"][1]
    assert len(pubs["lanes"].sent) == 1


def test_rate_is_logged_now_and_then_and_seq_gaps_count_as_drops(node_parts):
    clock = Clock()
    node = make_node(FakeDetector(), node_parts, clock=clock, log_every_s=2.0)
    frame = np.zeros((4, 4, 3), np.uint8)
    for i, seq in enumerate([1, 2, 5, 6, 7, 8, 1, 2]):  # 5: two frames dropped; 1: bag loops
        clock.t = 0.5 * (i + 1)
        node.callback(image_msg(frame, seq, i))
    logs, _ = node_parts
    assert node.stats.processed == 8 and node.stats.dropped == 2
    assert len(logs["info"]) == 2  # at t=2.0 and t=4.0
    assert logs["info"][0].startswith("2.0 frames/s")


def test_output_header_is_a_copy_so_publishers_may_rewrite_seq(node_parts):
    class SeqRewriter(Recorder):
        def publish(self, msg):  # what rospy does to a message with a header
            msg.header.seq = 999
            super().publish(msg)

    logs, pubs = node_parts
    pubs["annotate"] = SeqRewriter()
    node = make_node(FakeDetector(), node_parts)
    frame = np.zeros((4, 4, 3), np.uint8)
    node.callback(image_msg(frame, 1, 10))
    node.callback(image_msg(frame, 2, 20))
    assert node.stats.dropped == 0


def test_bgr8_image_round_trips_and_rejects_non_bgr():
    bgr = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    msg = bgr8_image(Msg, bgr, header(1, 5))
    assert np.array_equal(decode_bgr(msg, "t"), bgr)
    with pytest.raises(ValueError, match="uint8 BGR"):
        bgr8_image(Msg, bgr[..., 0], header(1, 5))


def test_lane_json_is_strict_json_with_numpy_values_and_no_nan():
    record = {"detected": True, "left": {"bev_coeffs": np.array([1e-4, 0.5, 120.0])},
              "right": None, "curvature_m": np.float32(math.inf), "offset_m": np.float64(-0.2)}
    text = lane_json(record, 3, "/camera/image_raw", 42)
    back = json.loads(text)
    assert back["left"]["bev_coeffs"] == pytest.approx([1e-4, 0.5, 120.0])
    assert back["curvature_m"] is None and back["offset_m"] == pytest.approx(-0.2)
    assert (back["frame"], back["stamp_ns"]) == (3, 42)
    assert "\n" not in text


def test_lanetorch_works_without_rospy_and_ros_says_what_to_install(capsys):
    import subprocess
    import sys

    probe = subprocess.run(
        [sys.executable, "-c", "import sys, lanetorch.cli, lanetorch.cli.ros, lanetorch.ros.node;"
         "lanetorch.cli.build_parser(); print('rospy' in sys.modules)"],
        capture_output=True, text=True, check=True)
    assert probe.stdout.strip() == "False"  # nothing imports rospy until the node starts
    from lanetorch.cli import main
    assert main(["ros", "--preset", "gem", "not-a-remapping"]) == 2
    assert "name:=value" in capsys.readouterr().err
    try:
        import rospy  # noqa: F401
    except ImportError:
        assert main(["ros", "--preset", "gem"]) == 2
        assert "make ros" in capsys.readouterr().err


# ------------------------------------------------------------ ROS 2 messages and the player

def ros2_header(stamp_ns_: int, frame_id: str = "camera") -> Msg:
    """A ROS 2 header: ``sec`` / ``nanosec``, no ``seq``."""
    return Msg(stamp=Msg(sec=stamp_ns_ // 10**9, nanosec=stamp_ns_ % 10**9), frame_id=frame_id)


def test_ros2_shaped_messages_decode_and_keep_their_stamp(node_parts):
    import array

    logs, pubs = node_parts
    node = LaneNode(FakeDetector(), pubs, Msg, Msg, logs["info"].append, logs["warn"].append,
                    source="/camera/image_raw", clock=Clock(), ros_version=2)
    bgr = np.random.default_rng(1).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    raw = image_msg(bgr, 0, 0)
    # rclpy hands uint8[] over as array.array('B')
    msg = Msg(header=ros2_header(1_700_000_000_000_000_123), height=6, width=8,
              encoding="bgr8", is_bigendian=0, step=24, data=array.array("B", raw.data))
    ok, jpeg = cv2.imencode(".png", bgr)
    comp = Msg(header=ros2_header(1_700_000_000_000_000_456), format="png",
               data=array.array("B", jpeg.tobytes()))
    bad = Msg(header=ros2_header(7), format="jpeg", data=array.array("B", b"not a jpeg"))
    for m in (msg, comp, bad):
        node.callback(m)
    assert [stamp_ns(m.header) for m in pubs["annotate"].sent] == [
        1_700_000_000_000_000_123, 1_700_000_000_000_000_456]
    assert np.array_equal(decode_bgr(pubs["annotate"].sent[1], "t"), bgr)  # png is lossless
    assert node.stats.skipped == {"undecodable compressed image (format 'jpeg')": 1}
    assert "stamped 7 ns" in logs["warn"][0]
    # no header.seq in ROS 2: drops are what the queue of one reports, not seq gaps
    node.count_dropped(3)
    node.count_lost(2)
    assert "3 dropped by the queue of one, 2 lost in transport" in node.summary()
    assert sum("lost in transport" in w for w in logs["warn"]) == 1  # the hint, once
    # frames that never reached the callback (publication sequence gaps): the 2 DDS reported
    # lost are not counted twice; the 4 others it overwrote unseen are dropped
    node.count_sequence_gap(6)
    assert "7 dropped by the queue of one, 2 lost in transport" in node.summary()


def test_publication_gaps_count_frames_the_reader_never_got_from_one_publisher():
    from lanetorch.ros.node import RMW_SEQUENCE_NUMBER_UNSUPPORTED, PublicationGaps

    gaps = PublicationGaps()
    # 18-22 overwritten in the reader history while the executor was late (seen on a loaded
    # 2-core machine at 30 Hz): five frames, counted when 23 arrives
    seen = [*range(1, 18), *range(23, 46)]
    assert sum(gaps.see(n, publishers=1) for n in seen) == 5
    # the node started after the camera: nothing is counted before the first message
    late = PublicationGaps()
    assert [late.see(n, 1) for n in (1000, 1001, 1003)] == [0, 0, 1]
    # a restarted publisher numbers from 1 again: no gap, and counting goes on from there
    assert [late.see(n, 1) for n in (1, 2, 4)] == [0, 0, 1]
    # two publishers interleave their numbers: nothing is counted while both are matched
    both = PublicationGaps()
    assert [both.see(n, 2) for n in (1, 7, 2, 8)] == [0, 0, 0, 0]
    assert [both.see(n, 1) for n in (9, 11)] == [0, 1]
    # a middleware without sequence numbers counts nothing
    none = PublicationGaps()
    assert [none.see(RMW_SEQUENCE_NUMBER_UNSUPPORTED, 1) for _ in range(3)] == [0, 0, 0]
    assert [none.see(v, 1) for v in (None, 0, 5)] == [0, 0, 0]


def test_frame_inbox_keeps_the_newest_counts_replacements_and_uses_one_transport():
    import threading

    from lanetorch.ros.node import FrameInbox

    said = []
    box = FrameInbox(said.append)
    assert box.put("raw 1", "raw") is False
    assert box.put("raw 2", "raw") is True  # raw 1 was never taken: dropped
    assert box.put("jpeg 2", "compressed") is False  # the same frame, other transport
    assert box.take(0.0) == "raw 2" and box.take(0.0) is None
    assert box.ignored == 1 and said == [
        "receiving raw images",
        "compressed images arrive too; ignoring them (using raw, which came first)"]
    # a waiting worker is woken by a frame, and by close()
    got = []
    worker = threading.Thread(target=lambda: got.append(box.take(10.0)))
    worker.start()
    box.put("raw 3", "raw")
    worker.join(5.0)
    assert got == ["raw 3"]
    worker = threading.Thread(target=lambda: got.append(box.take(10.0)))
    worker.start()
    box.close()
    worker.join(5.0)
    assert not worker.is_alive() and got[-1] is None and box.closed


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


class Sink:
    def __init__(self, clock, cost_s=0.0):
        self.clock, self.cost_s, self.sent = clock, cost_s, []

    def publish(self, msg):
        self.sent.append((round(self.clock() - 100.0, 6), msg.topic, msg.msgtype))
        self.clock.t += self.cost_s


def test_player_keeps_the_recorded_times_across_bags_and_loops(tmp_path):
    from lanetorch.io.rosbag import ImageBagWriter
    from lanetorch.ros.player import play

    frame = np.zeros((4, 6, 3), np.uint8)
    a, b = tmp_path / "a", tmp_path / "b.bag"
    with ImageBagWriter(a, "ros2") as bag:  # uneven recorded gaps: 0, 0.1, 0.35 s
        for t_ns in (0, 100_000_000, 350_000_000):
            bag.write("camera/image_raw", frame, 1_600_000_000_000_000_000 + t_ns)
    with ImageBagWriter(b) as bag:  # ROS 1, two topics
        bag.write("camera/image_raw", frame, 1_800_000_000_000_000_000)
        bag.write_compressed("camera/image_raw/compressed", frame, 1_800_000_000_050_000_000)
    clock = FakeClock()
    sink = Sink(clock, cost_s=0.01)
    stats = play([a, b], sink, clock=clock, sleep=clock.sleep)
    # bag b starts one period (the last gap, 0.25 s) after bag a's last message
    assert [t for t, _, _ in sink.sent] == [0.0, 0.1, 0.35, 0.6, 0.65]
    assert sink.sent[-1][2] == "sensor_msgs/msg/CompressedImage"
    assert stats.sent == {"camera/image_raw": 4, "camera/image_raw/compressed": 1}
    # --rate: one message every 1/HZ; publishing slower than that is measured as lateness
    clock, n = FakeClock(), [0]
    sink = Sink(clock, cost_s=0.3)
    stats = play([a], sink, rate_hz=5.0, loop=True, clock=clock, sleep=clock.sleep,
                 on_message=lambda _m: n.__setitem__(0, n[0] + 1),
                 should_stop=lambda: n[0] >= 5)
    assert stats.total == 5 and stats.loops == 1
    assert [t for t, _, _ in sink.sent][:2] == [0.0, 0.3]
    # 0.3 s of work per 0.2 s slot: 0.1 s later with each message, 0.4 s at the fifth
    assert stats.max_late_s == pytest.approx(0.4)
    with pytest.raises(InputError, match="no image topic 'nope'"):
        play([a], sink, topics=["nope"])


def test_player_rebuilds_ros1_messages_as_the_ros2_bytes_of_the_same_frame(tmp_path):
    from lanetorch.io.rosbag import ImageBagWriter
    from lanetorch.ros.player import iter_bag, ros2_cdr

    frame = np.random.default_rng(2).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    for path in (tmp_path / "one.bag", tmp_path / "two"):
        with ImageBagWriter(path) as bag:
            bag.write("camera/image_raw", frame, 1_700_000_000_250_000_000, "cam",
                      encoding="rgb8", row_padding_bytes=3)
            bag.write_compressed("camera/image_raw/compressed", frame,
                                 1_700_000_000_300_000_000, "cam", "png")
    ros1 = [ros2_cdr(m) for m in iter_bag(tmp_path / "one.bag", {"camera/image_raw",
                                                                  "camera/image_raw/compressed"})]
    ros2 = [ros2_cdr(m) for m in iter_bag(tmp_path / "two", {"camera/image_raw",
                                                              "camera/image_raw/compressed"})]
    assert ros1 == ros2 and len(ros1) == 2
    # --restamp: the header stamp becomes the publishing time, the rest stays as recorded
    from lanetorch.io.rosbag import _typestore

    messages = iter_bag(tmp_path / "two", {"camera/image_raw"})  # the bag stays open
    msg = next(messages)
    msg.restamp_ns = 1_800_000_000_123_456_789
    out = _typestore("ros2").deserialize_cdr(ros2_cdr(msg), msg.msgtype)
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (1_800_000_000, 123_456_789)
    assert (out.encoding, out.step, out.header.frame_id) == ("rgb8", 7 * 3 + 3, "cam")


def test_ros_and_play_import_neither_rospy_nor_rclpy_until_they_start(capsys):
    import subprocess
    import sys

    probe = subprocess.run(
        [sys.executable, "-c", "import sys, lanetorch.cli, lanetorch.cli.ros, lanetorch.cli.play,"
         " lanetorch.ros.node, lanetorch.ros.player; lanetorch.cli.build_parser();"
         "print('rospy' in sys.modules, 'rclpy' in sys.modules)"],
        capture_output=True, text=True, check=True)
    assert probe.stdout.strip() == "False False"
    from lanetorch.cli import main
    assert main(["ros", "--ros2", "--preset", "gem", "a:=b"]) == 2
    assert "follow --ros-args" in capsys.readouterr().err
    assert main(["ros", "--ros1", "--preset", "gem", "--ros-args", "-r", "a:=b"]) == 2
    assert "--ros-args is for ROS 2" in capsys.readouterr().err
    assert main(["play", "no-such.bag"]) == 2
    assert "no-such.bag: no such bag" in capsys.readouterr().err
    try:
        import rclpy  # noqa: F401
    except ImportError:
        assert main(["ros", "--ros2", "--preset", "gem"]) == 2
        assert "make ros2" in capsys.readouterr().err


def test_play_lets_the_last_messages_go_out_before_it_exits(tmp_path):
    # DDS sends after publish() returns: a player that shut its node down at once lost the
    # last frame of a bag (45 of 45 published, 44 arrived); it must flush after the last
    import argparse

    from lanetorch.cli.play import _play
    from lanetorch.io.progress import Progress
    from lanetorch.io.rosbag import ImageBagWriter
    from lanetorch.ros import player

    bag = tmp_path / "a"
    with ImageBagWriter(bag, "ros2") as writer:
        for i in range(3):
            writer.write("camera/image_raw", np.zeros((4, 6, 3), np.uint8),
                         1_600_000_000_000_000_000 + i * 10_000_000)
    events = []

    class RecordingSink:
        def publish(self, msg):
            events.append("publish")

        def flush(self, settle_s):
            events.append(("flush", settle_s))

    args = argparse.Namespace(wait_for_subscribers=None, rate=None, loop=False,
                              restamp=False, quiet=True)
    topics = player.bag_topics([bag])
    assert _play(args, [bag], topics, RecordingSink(), Progress, player, settle_s=0.25) == 0
    assert events == ["publish"] * 3 + [("flush", 0.25)]
