"""The live node against real ROS 2 (Jazzy, from PyPI): node, ``lanetorch play``, a subscriber.

Needs the node's ROS 2 environment (``make ros2`` -> .venv-ros2); skipped with the reason
otherwise. Three processes (the node, the player, the subscriber) talk through Fast DDS on a
ROS domain of their own with the shared-memory profile ``lanetorch/ros/fastdds_shm.xml``: no
network socket is opened (the test checks the node's), so nothing leaves the machine and a
parallel run cannot cross-talk. Everything started here runs in its own process group and
is stopped at the end (SIGINT, then SIGTERM, then SIGKILL) and checked to be gone.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import REPO, shared_path
from test_ros_node import _log_has, _start, _stop, _wait_for

from lanetorch.checkpoint import load_preset
from lanetorch.io.rosbag import ImageBagWriter

pytestmark = pytest.mark.slow

ROS2_VENV = REPO / ".venv-ros2"
ROS2_PYTHON = ROS2_VENV / "bin" / "python"
NODE_BIN = ROS2_VENV / "bin" / "lanetorch"
FASTDDS_PROFILE = REPO / "lanetorch" / "ros" / "fastdds_shm.xml"
START_NS = 1_700_000_000_000_000_000
UNKNOWN_ENCODING = "made-up-encoding"
# environment variables that make rmw_fastrtps replace the profile's transports with UDP
DISCOVERY_OVERRIDES = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY",
                       "ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER", "FASTDDS_BUILTIN_TRANSPORTS")

# The subscriber (rclpy, reliable, keeps everything) records what arrives on the node's three
# topics until a stop file appears; it prints "connected" once each topic has a publisher.
LISTENER = textwrap.dedent('''
    import json, os, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from std_msgs.msg import String
    out_path, stop_path, ns = sys.argv[1], sys.argv[2], sys.argv[3]
    rclpy.init(args=["listener", "--ros-args", "-r", f"__ns:={ns}"])
    node = rclpy.create_node("lane_probe")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    seen = {"annotate": [], "birdseye": [], "lanes": []}
    def image(key):
        def cb(m):
            seen[key].append({"stamp_ns": m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                              "frame_id": m.header.frame_id, "width": m.width,
                              "height": m.height, "encoding": m.encoding, "step": m.step,
                              "bytes": len(m.data), "t": time.monotonic()})
        return cb
    def lanes(m):
        seen["lanes"].append({"record": json.loads(m.data), "t": time.monotonic()})
    subs = [node.create_subscription(Image, "lane_detection/annotate", image("annotate"), qos),
            node.create_subscription(Image, "lane_detection/birdseye", image("birdseye"), qos),
            node.create_subscription(String, "lane_detection/lanes", lanes, qos)]
    while not all(s.get_publisher_count() for s in subs) and not os.path.exists(stop_path):
        rclpy.spin_once(node, timeout_sec=0.05)
    settle = time.monotonic() + 1.0  # the publishers must see this subscriber too
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("connected", flush=True)
    while not os.path.exists(stop_path):
        rclpy.spin_once(node, timeout_sec=0.05)
    deadline = time.monotonic() + 0.5  # what is still in flight
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    with open(out_path + ".tmp", "w") as f:
        json.dump(seen, f)
    os.replace(out_path + ".tmp", out_path)
    node.destroy_node()
    rclpy.try_shutdown()
''')


def missing_ros2() -> str | None:
    """Why the ROS 2 test cannot run here, or None."""
    if not NODE_BIN.exists():
        return f"{NODE_BIN} absent: run `make ros2` first"
    probe = subprocess.run([str(ROS2_PYTHON), "-c", "import rclpy, sensor_msgs.msg"],
                           capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        return f"{ROS2_PYTHON} cannot import rclpy: {probe.stderr.strip()[-300:]}"
    return None


def free_domain_id() -> int:
    """A ROS domain (1-101) no Fast DDS participant of this machine uses now: its
    shared-memory discovery port (7400 + 250 * domain) has no file in /dev/shm."""
    start = os.getpid() % 101
    for k in range(101):
        domain = 1 + (start + k) % 101
        if not glob.glob(f"/dev/shm/fastrtps_port{7400 + 250 * domain}*"):
            return domain
    return 1 + start


def ros2_env(home: Path) -> dict:
    """The environment of every process of one run: its own domain, shared memory only."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(free_domain_id()),
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
               FASTRTPS_DEFAULT_PROFILES_FILE=str(FASTDDS_PROFILE),
               FASTDDS_DEFAULT_PROFILES_FILE=str(FASTDDS_PROFILE),
               ROS_HOME=str(home), ROS_LOG_DIR=str(home / "log"), PYTHONUNBUFFERED="1",
               RCUTILS_COLORIZED_OUTPUT="0")
    for name in DISCOVERY_OVERRIDES:
        env.pop(name, None)
    env.pop("PYTHONPATH", None)  # the test's .venv must not leak into .venv-ros2
    return env


@pytest.fixture(scope="module")
def ros2(tmp_path_factory):
    reason = missing_ros2()
    if reason:
        pytest.skip(reason)
    return ros2_env(tmp_path_factory.mktemp("ros2_home"))


def inet_sockets(pid: int) -> int:
    """How many IPv4/IPv6 sockets (UDP or TCP) the process ``pid`` has open."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    inet = set()
    for table in ("udp", "udp6", "tcp", "tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
                inet.add(line.split()[9])
    return len(inodes & inet)


def write_frames_bag(path: Path, frames: list[np.ndarray], rate_hz: float,
                     compressed: bool = False) -> list[int]:
    """A ROS 2 bag of ``frames`` on camera/image_raw (or .../compressed as jpeg) at
    ``rate_hz``; returns their stamps."""
    period = round(1e9 / rate_hz)
    stamps = [START_NS + i * period for i in range(len(frames))]
    with ImageBagWriter(path, "ros2") as bag:
        for bgr, stamp in zip(frames, stamps, strict=True):
            if compressed:
                bag.write_compressed("camera/image_raw/compressed", bgr, stamp, "camera")
            else:
                bag.write("camera/image_raw", bgr, stamp, "camera")
    return stamps


def write_malformed_bag(path: Path, like: np.ndarray, pairs: int) -> int:
    """A ROS 2 bag of ``pairs`` x (unknown encoding, step too small, step too large) images
    at 10 Hz before ``START_NS``; returns the message count."""
    h, w = like.shape[:2]
    data = like.reshape(-1)
    n = 0
    with ImageBagWriter(path, "ros2") as bag:
        types = bag.typestore.types
        for _ in range(pairs):
            for encoding, step in ((UNKNOWN_ENCODING, 3 * w), ("bgr8", 3 * w - 3),
                                   ("bgr8", 3 * w + 6)):
                stamp = START_NS - (100 - n) * 100_000_000
                msg = types["sensor_msgs/msg/Image"](
                    header=types["std_msgs/msg/Header"](
                        frame_id="camera", stamp=types["builtin_interfaces/msg/Time"](
                            sec=stamp // 10**9, nanosec=stamp % 10**9)),
                    height=h, width=w, encoding=encoding, is_bigendian=0, step=step, data=data)
                bag.write_raw("camera/image_raw", msg, "sensor_msgs/msg/Image", stamp)
                n += 1
    return n


def parse_summary(node_log: str) -> dict:
    """The numbers of the node's last 'stopping; ...' line (ROS 1 or ROS 2)."""
    lines = [ln for ln in node_log.splitlines() if "stopping; " in ln]
    assert lines, f"the node did not log its summary on shutdown:\n{node_log[-3000:]}"
    text = lines[-1]
    numbers = {}
    for key, pattern in (("processed", "frames processed"), ("dropped", "dropped by the queue"),
                         ("lost", "lost in transport")):  # (ROS 1 loses nothing: TCP)
        found = re.search(rf"(\d+) {pattern}", text)
        numbers[key] = int(found.group(1)) if found else 0
    numbers["skipped"] = sum(int(n) for n in re.findall(r"(\d+) x ", text))
    numbers["text"] = text.split("stopping; ", 1)[1]
    return numbers


def stream(env: dict, node_cmd: list[str], bags: list[Path], work: Path, ns: str = "/",
           play_args: tuple[str, ...] = ()) -> tuple[dict, str, float, int]:
    """Start the node and the listener, play ``bags`` once with ``lanetorch play --ros2``,
    stop everything. Returns what the listener saw, the node's log, the seconds the player
    took and how many inet sockets the node had open while frames flowed."""
    node_log, listen_log, play_log = work / "node.log", work / "listener.log", work / "play.log"
    script, seen_path, stop_path = work / "listener.py", work / "seen.json", work / "stop"
    script.write_text(LISTENER)
    logs = [node_log, listen_log, play_log]
    procs = []
    try:
        node = _start(node_cmd, env, node_log)
        procs.append(node)
        _wait_for(lambda: _log_has(node_log, "ready, checkpoint"), 240, "the node", logs)
        procs.append(_start([str(ROS2_PYTHON), str(script), str(seen_path), str(stop_path), ns],
                            env, listen_log))
        _wait_for(lambda: _log_has(listen_log, "connected"), 90, "the listener", logs)
        t0 = time.monotonic()
        play = _start([str(NODE_BIN), "play", "--ros2", *map(str, bags),
                       "--wait-for-subscribers", "90", *play_args], env, play_log)
        procs.append(play)
        try:
            play.wait(180)
        except subprocess.TimeoutExpired:
            pytest.fail(f"lanetorch play did not finish\n{play_log.read_text()}")
        play_s = time.monotonic() - t0
        assert play.returncode == 0, play_log.read_text()
        sockets = inet_sockets(node.pid)
        time.sleep(2.0)  # the last frame is still being processed
        stop_path.touch()
        _wait_for(seen_path.exists, 30, "the listener's results", logs)
    finally:
        stop_path.touch()
        for proc in reversed(procs):
            _stop(proc)
    for proc in procs:
        with pytest.raises(ProcessLookupError):
            os.killpg(proc.pid, 0)
    assert procs[0].returncode == 0, f"node exit status {procs[0].returncode}"
    return (json.loads(seen_path.read_text()), node_log.read_text(errors="replace"), play_s,
            sockets)


def check_outputs(seen: dict, stamps: list[int], image_size, bev_size) -> None:
    """Annotated and bird's-eye frames carry input stamps and the right sizes; lanes too."""
    good = set(stamps)
    for key, (w, h) in (("annotate", image_size), ("birdseye", bev_size)):
        msgs = seen[key]
        assert msgs, f"no message on lane_detection/{key}"
        for m in msgs:
            assert m["stamp_ns"] in good, f"{key}: stamp {m['stamp_ns']} is no input's stamp"
            assert (m["width"], m["height"], m["encoding"]) == (w, h, "bgr8"), m
            assert m["bytes"] == m["height"] * m["step"] and m["frame_id"] == "camera"
        got = [m["stamp_ns"] for m in msgs]
        assert got == sorted(got), f"{key}: frames out of order"
    ann = [m["stamp_ns"] for m in seen["annotate"]]
    assert [m["stamp_ns"] for m in seen["birdseye"]] == ann
    assert [m["record"]["stamp_ns"] for m in seen["lanes"]] == ann


def lag_report(seen: dict, n_in: int, rate_hz: float, play_s: float, summary: dict) -> str:
    """One line: frames annotated, output rate and lag (arrival minus camera time, relative
    to the output that came soonest: a node that falls behind shows it growing)."""
    ann = seen["annotate"]
    span_s = ann[-1]["t"] - ann[0]["t"] if len(ann) > 1 else 0.0
    rate = (len(ann) - 1) / span_s if span_s > 0 else 0.0
    offsets = [m["t"] - m["stamp_ns"] / 1e9 for m in ann]
    lags = sorted(o - min(offsets) for o in offsets)
    last = offsets[-1] - min(offsets)
    return (f"{len(ann)}/{n_in} frames annotated at {rate_hz:.0f} Hz input; output "
            f"{rate:.1f} frames/s; lag median {lags[len(lags) // 2]:.2f} s, max {lags[-1]:.2f} s, "
            f"last {last:.2f} s; play {play_s:.1f} s; node: {summary['text']}")


def detect_records(bag: Path, preset: str, out: Path) -> list[dict]:
    """``lanetorch detect`` on ``bag``: its lane records, in bag order."""
    run = subprocess.run([sys.executable, "-m", "lanetorch", "detect", str(bag), "--preset",
                          preset, "--out", str(out)], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return [json.loads(line) for line in (out / "lanes.jsonl").read_text().splitlines()]


def comparable(record: dict) -> dict:
    """A lane record without what differs between the node and ``detect`` by design (the
    node counts its frames and names its topic)."""
    return {k: v for k, v in record.items() if k not in ("frame", "source")}


def kitti_frames() -> list[np.ndarray]:
    folder = shared_path("kitti_road", "training", "image_2")
    frames = [cv2.imread(str(p)) for p in sorted(folder.glob("um_*.png"))]
    assert len(frames) >= 40 and all(f.shape == (375, 1242, 3) for f in frames)
    return frames


def test_ros2_node_annotates_a_10hz_1242x375_bag_like_detect_and_skips_malformed(
        ros2, tmp_path, capsys):
    ckpt = load_preset("highway")
    frames = kitti_frames()
    bad_bag, good_bag = tmp_path / "malformed", tmp_path / "kitti"
    n_bad = write_malformed_bag(bad_bag, frames[0], pairs=2)
    stamps = write_frames_bag(good_bag, frames, rate_hz=10.0)
    expected = detect_records(good_bag, "highway", tmp_path / "detect")
    seen, node_log, play_s, sockets = stream(
        ros2, [str(NODE_BIN), "ros", "--ros2", "--preset", "highway", "--log-every-s", "2"],
        [bad_bag, good_bag], tmp_path)
    summary = parse_summary(node_log)
    check_outputs(seen, stamps, ckpt.image_size, ckpt.bev_size)
    assert sockets == 0, "the node opened network sockets: the profile was not applied"
    # every message the player sent is accounted for: processed, skipped, dropped or lost
    assert len(seen["annotate"]) == summary["processed"], (summary, len(seen["annotate"]))
    annotated = {m["stamp_ns"] for m in seen["annotate"]}
    assert (summary["processed"] + summary["skipped"] + summary["dropped"] + summary["lost"]
            == len(frames) + n_bad), (summary, [i for i, s in enumerate(stamps)
                                               if s not in annotated])
    # each kind of malformed message is logged once, and the node went on with the frames
    assert node_log.count(f"skipping malformed input (unknown encoding "
                          f"'{UNKNOWN_ENCODING}')") == 1, node_log
    assert node_log.count("skipping malformed input (image size, step and data length "
                          "disagree)") == 1, node_log
    assert summary["processed"] > 0 and "frames/s" in node_log
    # lane records equal those of `lanetorch detect` on the same bag, frame by frame, up to
    # the first frame the node did not see (tracking makes later frames depend on it)
    by_stamp = {r["stamp_ns"]: r for r in expected}
    got = [m["record"] for m in seen["lanes"]]
    compared = 0
    for i, rec in enumerate(got):
        if rec["stamp_ns"] != stamps[i]:
            break
        assert comparable(rec) == comparable(by_stamp[rec["stamp_ns"]]), f"frame {i}"
        compared += 1
    assert compared > 0
    assert sum(r["detected"] for r in got[:compared]) == sum(
        r["detected"] for r in expected[:compared])
    if summary["dropped"] + summary["lost"] == 0:
        assert compared == len(frames)
    with capsys.disabled():
        print(f"\n[ros2] highway 1242x375: {lag_report(seen, len(frames), 10.0, play_s, summary)}"
              f"; lane records equal to lanetorch detect on {compared}/{len(frames)} frames "
              f"({sum(r['detected'] for r in got[:compared])} with lanes)")


def test_ros2_node_takes_parameters_namespace_and_compressed_images_at_30hz(
        ros2, tmp_path, capsys):
    ckpt = load_preset("gem")
    frame = cv2.imread(str(shared_path("mp1", "frames", "test.png")))
    assert frame.shape[:2] == (480, 640)
    bag = tmp_path / "gem_compressed"
    stamps = write_frames_bag(bag, [frame] * 45, rate_hz=30.0, compressed=True)
    seen, node_log, play_s, _ = stream(
        ros2, [str(NODE_BIN), "ros", "--ros2", "--ros-args", "-r", "__ns:=/car",
               "-p", "preset:=gem", "-p", "log_every_s:=1"],
        [bag], tmp_path, ns="/car", play_args=("--ros-args", "-r", "__ns:=/car"))
    summary = parse_summary(node_log)
    check_outputs(seen, stamps, ckpt.image_size, ckpt.bev_size)
    assert "checkpoint 'gem' (640x480)" in node_log, node_log
    assert "listening on /car/camera/image_raw" in node_log, node_log
    assert "receiving compressed images" in node_log, node_log
    assert len(seen["annotate"]) == summary["processed"]
    # (on failure: which input frames no output carries, by index, so that a frame lost
    # before the node's reader matched the player (the first) tells itself from one lost
    # at the end or in the middle)
    annotated = {m["stamp_ns"] for m in seen["annotate"]}
    assert summary["processed"] + summary["dropped"] + summary["lost"] == len(stamps), (
        summary, [i for i, s in enumerate(stamps) if s not in annotated])
    assert summary["skipped"] == 0, summary
    # the gem preset finds the lanes of the Gazebo frame
    assert all(m["record"]["detected"] for m in seen["lanes"][1:])
    with capsys.disabled():
        print(f"\n[ros2] gem 640x480 jpeg, --ros-args: "
              f"{lag_report(seen, len(stamps), 30.0, play_s, summary)}")


def test_ros2_node_refuses_without_a_checkpoint_and_says_why(ros2, tmp_path):
    run = subprocess.run([str(NODE_BIN), "ros", "--ros2"], env=ros2, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2
    assert "give --preset NAME or --checkpoint FILE" in run.stderr + run.stdout
    run = subprocess.run([str(NODE_BIN), "ros", "--ros2", "--checkpoint",
                          str(tmp_path / "missing.json")], env=ros2, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and "missing.json" in run.stderr + run.stdout


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v", "-s"]))
