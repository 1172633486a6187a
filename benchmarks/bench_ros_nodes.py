"""The live node on ROS 1 and on ROS 2, side by side: frames/s and lag at 1242x375.

For each input rate (10 Hz and 30 Hz by default) and each ROS version, in alternating
rounds: the node (highway preset), a subscriber on its three outputs and ``lanetorch play
--restamp`` as the camera, playing the same bag of real KITTI frames (1242x375) at the
rate. The player stamps each frame with the wall-clock time it publishes it, so the
subscriber's arrival time minus the stamp of an annotated frame is the lag from camera to
annotated picture (publish, transport, queue, detection, drawing, publish, transport).

    ROS 1: roscore on 127.0.0.1 at a free port; .venv-ros (make ros); TCPROS
    ROS 2: Fast DDS over shared memory (lanetorch/ros/fastdds_shm.xml) on a free domain;
           .venv-ros2 (make ros2)

    .venv/bin/python benchmarks/bench_ros_nodes.py [--frames 150] [--rates 10,30] [--rounds 2]

Needs ../shared/data (the KITTI frames), `make ros` with Debian's ROS 1 and `make ros2`;
a version whose set-up is missing is reported as skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import textwrap
import time
import xmlrpc.client
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

import cv2  # noqa: E402
from test_ros2_node import (  # noqa: E402
    ROS2_PYTHON,
    missing_ros2,
    parse_summary,
    ros2_env,
)
from test_ros_node import (  # noqa: E402
    ROS_PYTHON,
    _free_port,
    _log_has,
    _missing_ros,
    _start,
    _stop,
    _wait_for,
)

from lanetorch.io.rosbag import ImageBagWriter  # noqa: E402

KITTI = REPO.parent / "shared" / "data" / "kitti_road" / "training" / "image_2"
NODE = {1: REPO / ".venv-ros" / "bin" / "lanetorch", 2: REPO / ".venv-ros2" / "bin" / "lanetorch"}
PYTHON = {1: ROS_PYTHON, 2: str(ROS2_PYTHON)}

# Both listeners write one JSON list of [stamp_ns, arrival wall-clock ns] per annotated
# frame (and the counts of the two other topics) when the stop file appears.
LISTENER_1 = textwrap.dedent('''
    import json, os, sys, time
    import rospy
    from sensor_msgs.msg import Image
    from std_msgs.msg import String
    out, stop = sys.argv[1], sys.argv[2]
    ann, other = [], {"birdseye": 0, "lanes": 0}
    def on_ann(m):
        ann.append([m.header.stamp.secs * 10**9 + m.header.stamp.nsecs, time.time_ns()])
    def count(key):
        return lambda m: other.__setitem__(key, other[key] + 1)
    rospy.init_node("bench_probe", anonymous=True)
    subs = [rospy.Subscriber("lane_detection/annotate", Image, on_ann, queue_size=1000,
                             buff_size=2**26),
            rospy.Subscriber("lane_detection/birdseye", Image, count("birdseye"),
                             queue_size=1000, buff_size=2**26),
            rospy.Subscriber("lane_detection/lanes", String, count("lanes"), queue_size=1000)]
    while not all(s.get_num_connections() for s in subs) and not os.path.exists(stop):
        time.sleep(0.05)
    print("connected", flush=True)
    while not os.path.exists(stop):
        time.sleep(0.05)
    json.dump({"annotate": ann, **other}, open(out + ".tmp", "w"))
    os.replace(out + ".tmp", out)
''')
LISTENER_2 = textwrap.dedent('''
    import json, os, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from std_msgs.msg import String
    out, stop = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("bench_probe")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    ann, other = [], {"birdseye": 0, "lanes": 0}
    def on_ann(m):
        ann.append([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.time_ns()])
    def count(key):
        return lambda m: other.__setitem__(key, other[key] + 1)
    subs = [node.create_subscription(Image, "lane_detection/annotate", on_ann, qos),
            node.create_subscription(Image, "lane_detection/birdseye", count("birdseye"), qos),
            node.create_subscription(String, "lane_detection/lanes", count("lanes"), qos)]
    while not all(s.get_publisher_count() for s in subs) and not os.path.exists(stop):
        rclpy.spin_once(node, timeout_sec=0.05)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("connected", flush=True)
    while not os.path.exists(stop):
        rclpy.spin_once(node, timeout_sec=0.05)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    json.dump({"annotate": ann, **other}, open(out + ".tmp", "w"))
    os.replace(out + ".tmp", out)
''')


def write_bag(path: Path, n_frames: int, rate_hz: float) -> None:
    frames = [cv2.imread(str(p)) for p in sorted(KITTI.glob("um_*.png"))]
    if not frames:
        sys.exit(f"no KITTI frames in {KITTI} (../shared/data beside the repository)")
    period = round(1e9 / rate_hz)
    with ImageBagWriter(path, "ros2") as bag:
        for i in range(n_frames):
            bag.write("camera/image_raw", frames[i % len(frames)],
                      1_700_000_000_000_000_000 + i * period, "camera")


def start_roscore(work: Path):
    port = _free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1",
               ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(work), ROS_LOG_DIR=str(work / "log"),
               PYTHONUNBUFFERED="1")
    env.pop("PYTHONPATH", None)
    log = work / "roscore.log"
    core = _start(["roscore", "-p", str(port)], env, log)
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])

    def online() -> bool:
        try:
            return master.getSystemState("/probe")[0] == 1
        except OSError:
            return False

    _wait_for(online, 60, "roscore", [log])
    return core, env


def run_case(version: int, env: dict, bag: Path, rate_hz: float, work: Path) -> dict:
    """One stream: node, listener, player; the measures of what the listener received."""
    work.mkdir(parents=True)
    node_log, listen_log, play_log = work / "node.log", work / "listener.log", work / "play.log"
    script, seen_path, stop_path = work / "listener.py", work / "seen.json", work / "stop"
    script.write_text(LISTENER_1 if version == 1 else LISTENER_2)
    logs = [node_log, listen_log, play_log]
    procs = []
    node_cmd = [str(NODE[version]), "ros", f"--ros{version}", "--preset", "highway",
                "--log-every-s", "1000"]
    try:
        procs.append(_start(node_cmd, env, node_log))
        _wait_for(lambda: _log_has(node_log, "ready, checkpoint"), 240, "the node", logs)
        procs.append(_start([PYTHON[version], str(script), str(seen_path), str(stop_path)], env,
                            listen_log))
        _wait_for(lambda: _log_has(listen_log, "connected"), 90, "the listener", logs)
        play = _start([str(NODE[version]), "play", f"--ros{version}", str(bag), "--restamp",
                       "--wait-for-subscribers", "90"], env, play_log)
        procs.append(play)
        play.wait(600)
        if play.returncode != 0:
            raise RuntimeError(f"lanetorch play failed:\n{play_log.read_text()}")
        time.sleep(2.0)
        stop_path.touch()
        _wait_for(seen_path.exists, 30, "the listener's results", logs)
    finally:
        stop_path.touch()
        for proc in reversed(procs):
            _stop(proc)
    seen = json.loads(seen_path.read_text())
    summary = parse_summary(node_log.read_text(errors="replace"))
    ann = seen["annotate"]
    lags_ms = sorted((wall - stamp) / 1e6 for stamp, wall in ann)
    arrivals = [wall for _, wall in ann]
    span_s = (arrivals[-1] - arrivals[0]) / 1e9 if len(ann) > 1 else 0.0
    ms_frame = float(summary["text"].split(" ms/frame")[0].rsplit(" ", 1)[1])
    return {"version": version, "rate_hz": rate_hz, "annotated": len(ann),
            "out_fps": (len(ann) - 1) / span_s if span_s > 0 else 0.0,
            "lag_median_ms": statistics.median(lags_ms) if lags_ms else float("nan"),
            "lag_p90_ms": lags_ms[int(0.9 * (len(lags_ms) - 1))] if lags_ms else float("nan"),
            "lag_max_ms": lags_ms[-1] if lags_ms else float("nan"),
            "ms_per_frame": ms_frame, "dropped": summary["dropped"],
            "lost": summary.get("lost", 0) if version == 2 else 0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150, help="frames per stream (default 150)")
    ap.add_argument("--rates", default="10,30", help="input rates in Hz (default 10,30)")
    ap.add_argument("--rounds", type=int, default=2,
                    help="alternating rounds; the median of each measure is printed")
    ap.add_argument("--json", default=None, help="also write every run's measures here")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    missing = {1: _missing_ros() or (None if NODE[1].exists() else "no .venv-ros"),
               2: missing_ros2()}
    versions = [v for v in (1, 2) if not missing[v]]
    for v in (1, 2):
        if missing[v]:
            print(f"ROS {v}: skipped ({missing[v]})")
    if not versions:
        return 1
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as tmp:
        work = Path(tmp)
        bags = {}
        for rate in rates:
            bags[rate] = work / f"kitti_{rate:g}hz"
            write_bag(bags[rate], args.frames, rate)
        core, env1 = start_roscore(work) if 1 in versions else (None, None)
        env2 = ros2_env(work) if 2 in versions else None
        try:
            for rnd in range(args.rounds):
                for rate in rates:
                    for v in (versions if rnd % 2 == 0 else versions[::-1]):
                        res = run_case(v, env1 if v == 1 else env2, bags[rate], rate,
                                       work / f"r{rnd}_{v}_{rate:g}")
                        runs.append(res)
                        print(f"  round {rnd + 1} ROS {v} {rate:g} Hz: {res['annotated']}/"
                              f"{args.frames} annotated, {res['out_fps']:.1f} frames/s, lag "
                              f"median {res['lag_median_ms']:.0f} ms, max "
                              f"{res['lag_max_ms']:.0f} ms", flush=True)
        finally:
            if core is not None:
                _stop(core)
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))

    def med(v, rate, key):
        vals = [r[key] for r in runs if r["version"] == v and r["rate_hz"] == rate]
        return statistics.median(vals) if vals else float("nan")

    print(f"\nlane_detection node, highway preset, 1242x375 KITTI frames, {args.frames} per "
          f"stream, lanetorch play --restamp as the camera; median of {args.rounds} rounds")
    head = "| input | measure | " + " | ".join(f"ROS {v}" for v in versions) + " |"
    print(head)
    print("|" + "---|" * (2 + len(versions)))
    rows = [("annotated frames", "annotated", "{:.0f}/" + str(args.frames)),
            ("output frames/s", "out_fps", "{:.1f}"),
            ("lag median (ms)", "lag_median_ms", "{:.0f}"),
            ("lag p90 (ms)", "lag_p90_ms", "{:.0f}"),
            ("lag max (ms)", "lag_max_ms", "{:.0f}"),
            ("detection ms/frame", "ms_per_frame", "{:.0f}"),
            ("dropped by the queue of one", "dropped", "{:.0f}"),
            ("lost in transport", "lost", "{:.0f}")]
    for rate in rates:
        for label, key, fmt in rows:
            print(f"| {rate:g} Hz | {label} | "
                  + " | ".join(fmt.format(med(v, rate, key)) for v in versions) + " |")
    if len(versions) == 2:
        for rate in rates:
            print(f"ratio ROS 2 / ROS 1 at {rate:g} Hz: output frames/s "
                  f"{med(2, rate, 'out_fps') / med(1, rate, 'out_fps'):.2f}, lag median "
                  f"{med(2, rate, 'lag_median_ms') / med(1, rate, 'lag_median_ms'):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
