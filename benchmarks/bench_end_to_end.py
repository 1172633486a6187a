"""End to end: a ROS bag of 1242x375 frames in, the annotated bag, two videos and
``lanes.jsonl`` out (``lanetorch detect BAG``), frames/s, per backend, the CPU time of
the detecting process and of its writer process, and the peak resident memory of each run.

    .venv/bin/python benchmarks/bench_end_to_end.py [--frames 200] [--rounds 3]
        [--backends opencv torch] [--no-reference]

The input bag holds synthetic highway frames (``synthetic_data``, rendered once and
repeated), ``bgr8``, 10 Hz, ROS1. Each run is a fresh interpreter (as a user's
``lanetorch detect``), timed from the command's start to its end: reading, detection,
video encoding and bag writing included, interpreter start and the torch/OpenCV imports
excluded (the command's own imports included). Outputs go to a fresh folder each run.

``reference`` is the same job done the plain way, in one process, one frame after the
other: the assignment's OpenCV + NumPy pipeline (``reference_opencv.py``) on each frame,
then the two videos, the bag and the JSON line written, with the same I/O libraries.
The contestants alternate for ``--rounds`` rounds; the machine is shared and its speed
drifts by up to 1.5x within minutes, so the medians and the ratio measured side by side
are the figures to compare. The target of issue 7 is 100 frames/s (the median).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

THREADS = 2
TARGET_FPS = 100.0

_CHILD = r"""
import json, resource, sys, time
import cv2, torch
torch.set_num_threads({threads}); cv2.setNumThreads({threads})
from lanetorch.cli import main
argv = sys.argv[1:]
before = resource.getrusage(resource.RUSAGE_SELF)
t = time.perf_counter()
rc = main(argv)
seconds = time.perf_counter() - t
me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
cpu_s = me.ru_utime + me.ru_stime - before.ru_utime - before.ru_stime
print(json.dumps({{"rc": rc, "seconds": seconds, "cpu_s": cpu_s,
                  "writer_cpu_s": kids.ru_utime + kids.ru_stime,
                  "peak_rss_mib": me.ru_maxrss / 1024,
                  "writer_peak_rss_mib": kids.ru_maxrss / 1024}}))
"""

# the plain way: one process, each frame read, detected, drawn and written in turn
_REFERENCE = r"""
import json, resource, sys, time
import cv2, numpy as np
cv2.setNumThreads({threads})
sys.path.insert(0, {bench_dir!r})
import reference_opencv
from lanetorch.checkpoint import load_preset
from lanetorch.io.rosbag import BagImages, ImageBagWriter
bag, out = sys.argv[1], sys.argv[2]
before = resource.getrusage(resource.RUSAGE_SELF)
t = time.perf_counter()
import os
os.makedirs(out)
ref = reference_opencv.from_checkpoint(load_preset("highway"))
fourcc = cv2.VideoWriter_fourcc(*"mp4v")
annotated = birdseye = None
with ImageBagWriter(os.path.join(out, "annotated.bag")) as bag_out, \
        open(os.path.join(out, "lanes.jsonl"), "w") as lines:
    for f in BagImages(bag):
        left, right, ann, bev = ref.process(f.bgr)
        bev_bgr = cv2.cvtColor(bev * np.uint8(255), cv2.COLOR_GRAY2BGR)
        if annotated is None:
            annotated = cv2.VideoWriter(os.path.join(out, "annotated.mp4"), fourcc, 10.0,
                                        (ann.shape[1], ann.shape[0]))
            birdseye = cv2.VideoWriter(os.path.join(out, "birdseye.mp4"), fourcc, 10.0,
                                       (bev_bgr.shape[1], bev_bgr.shape[0]))
        annotated.write(ann)
        birdseye.write(bev_bgr)
        bag_out.write("lane_detection/annotate", ann, f.stamp_ns, f.frame_id)
        bag_out.write("lane_detection/birdseye", bev_bgr, f.stamp_ns, f.frame_id)
        lines.write(json.dumps({{"frame": f.index, "stamp_ns": f.stamp_ns,
                                "left": None if left is None else list(left),
                                "right": None if right is None else list(right)}}) + "\n")
annotated.release()
birdseye.release()
seconds = time.perf_counter() - t
me = resource.getrusage(resource.RUSAGE_SELF)
cpu_s = me.ru_utime + me.ru_stime - before.ru_utime - before.ru_stime
print(json.dumps({{"rc": 0, "seconds": seconds, "cpu_s": cpu_s,
                  "writer_cpu_s": 0.0, "peak_rss_mib": me.ru_maxrss / 1024,
                  "writer_peak_rss_mib": 0.0}}))
"""


def write_input_bag(path: Path, n_frames: int, distinct: int = 16) -> Path:
    from lanetorch.io.rosbag import write_image_bag
    from synthetic_data import render_sequence

    frames = [np.ascontiguousarray(f.rgb[..., ::-1])
              for f in render_sequence("highway", n_frames=distinct, seed=1)]
    return write_image_bag(path, (frames[i % distinct] for i in range(n_frames)),
                           rate_hz=10.0, fmt="ros1")


def run_backend(bag: Path, out: Path, backend: str, batch_size: int) -> dict:
    if backend == "reference":
        cmd = [sys.executable, "-c", _REFERENCE.format(threads=THREADS, bench_dir=str(HERE)),
               str(bag), str(out)]
    else:
        cmd = [sys.executable, "-c", _CHILD.format(threads=THREADS), "detect", "--preset",
               "highway", "--backend", backend, "--batch-size", str(batch_size), "--out",
               str(out), str(bag)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0 or not res.stdout.strip():
        raise SystemExit(f"{backend}: detect failed:\n{res.stderr[-2000:]}")
    info = json.loads(res.stdout.strip().splitlines()[-1])
    if info["rc"] != 0:
        raise SystemExit(f"{backend}: detect returned {info['rc']}:\n{res.stderr[-2000:]}")
    outputs = sorted(p.name for p in out.iterdir())
    info["outputs"] = outputs
    return info


STAGES = {  # (file suffix, function) -> stage name, for --profile
    ("lanetorch/io/rosbag.py", "__iter__"): "read bag frames",
    ("lanetorch/pipeline.py", "binary_bev"): "image ops (torch)",
    ("lanetorch/backends/opencv.py", "binary_bev"): "image ops (opencv)",
    ("lanetorch/lanes/tracker.py", "update"): "lane tracking / fit",
    ("lanetorch/output/annotate.py", "annotate_frame"): "annotated frame",
    ("lanetorch/output/annotate.py", "birdseye_picture"): "bird's-eye picture",
    ("lanetorch/output/records.py", "frame_record"): "lane record",
    ("lanetorch/io/bag_outputs.py", "write"): "hand-over to the writer",
}


def profile_stages(bag: Path, out: Path, backend: str, batch_size: int, n: int) -> None:
    """Per-stage milliseconds per frame of the detecting process in one in-process run
    (cProfile: adds overhead). Video encoding and bag writing run in the writer process
    and are not in these figures."""
    import cProfile
    import pstats

    import cv2
    import torch

    from lanetorch.cli import main as cli

    torch.set_num_threads(THREADS)
    cv2.setNumThreads(THREADS)
    prof = cProfile.Profile()
    prof.enable()
    cli(["detect", "--preset", "highway", "--backend", backend, "--batch-size",
         str(batch_size), "--out", str(out), str(bag)])
    prof.disable()
    stats = pstats.Stats(prof).stats
    total = 0.0
    print(f"stages of the detecting process, {backend} backend, ms per frame (cumulative, "
          "under cProfile; encoding and bag writing run in the writer process):")
    for (path, _line, func), (_cc, _nc, _tt, ct, _callers) in sorted(
            stats.items(), key=lambda kv: -kv[1][3]):
        for (suffix, name), stage in STAGES.items():
            if func == name and path.replace("\\", "/").endswith(suffix):
                print(f"  {stage:28s} {1000 * ct / n:7.2f}")
                total += 1000 * ct / n
    print(f"  {'sum of the stages':28s} {total:7.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--rounds", type=int, default=3,
                   help="alternating rounds (the torch backend runs in the first only)")
    p.add_argument("--backends", nargs="+", default=["opencv", "torch"])
    p.add_argument("--no-reference", action="store_true",
                   help="skip the plain one-process implementation")
    p.add_argument("--torch-frames", type=int, default=40,
                   help="frames for the torch backend (it is slow; its rate is per frame)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--json", help="also write the figures here")
    p.add_argument("--profile", action="store_true",
                   help="also print milliseconds per frame of each stage (opencv backend)")
    a = p.parse_args(argv)
    contestants = list(a.backends) + ([] if a.no_reference else ["reference"])
    runs: dict[str, list[dict]] = {c: [] for c in contestants}
    with tempfile.TemporaryDirectory(prefix="bench_e2e_") as tmp:
        tmp = Path(tmp)
        bags = {}
        for k in range(max(1, a.rounds)):
            for name in contestants:
                if name == "torch" and k > 0:
                    continue
                n = a.torch_frames if name == "torch" else a.frames
                if n not in bags:
                    bags[n] = write_input_bag(tmp / f"in_{n}.bag", n)
                out = tmp / f"out_{name}_{k}"  # a fresh folder: nothing to replace
                info = run_backend(bags[n], out, name, a.batch_size)
                shutil.rmtree(out)
                info["frames"] = n
                info["fps"] = n / info["seconds"]
                runs[name].append(info)
        if a.profile:
            if a.frames not in bags:
                bags[a.frames] = write_input_bag(tmp / f"in_{a.frames}.bag", a.frames)
            profile_stages(bags[a.frames], tmp / "out_profile", "opencv", a.batch_size,
                           a.frames)
    print(f"end to end (bag in -> annotated bag + annotated.mp4 + birdseye.mp4 + lanes.jsonl), "
          f"1242x375 bgr8, {THREADS} threads, {a.rounds} alternating rounds")
    print(f"{'contestant':10s} {'frames':>6s} {'frames/s (median)':>18s} "
          f"{'CPU ms/frame (detect + writer)':>31s} {'peak RSS MiB':>13s}  rounds, frames/s")
    # CPU: from the command's start (the writer: its whole life); peak RSS: of the process
    summary = {}
    for name, rs in runs.items():
        fps = [r["fps"] for r in rs]
        med = statistics.median(fps)
        cpu = statistics.median(1000 * r["cpu_s"] / r["frames"] for r in rs)
        wcpu = statistics.median(1000 * r["writer_cpu_s"] / r["frames"] for r in rs)
        rss = max(r["peak_rss_mib"] for r in rs)
        wrss = max(r["writer_peak_rss_mib"] for r in rs)
        summary[name] = {"frames": rs[0]["frames"], "fps_median": med, "fps_rounds": fps,
                         "cpu_ms_per_frame": cpu, "writer_cpu_ms_per_frame": wcpu,
                         "peak_rss_mib": rss, "writer_peak_rss_mib": wrss,
                         "outputs": rs[0]["outputs"]}
        print(f"{name:10s} {rs[0]['frames']:6d} {med:18.1f} {f'{cpu:.1f} + {wcpu:.1f}':>31s} "
              f"{f'{rss:.0f} + {wrss:.0f}':>13s}  {' '.join(f'{x:.1f}' for x in fps)}")
    print(f"outputs: {', '.join(runs[contestants[0]][0]['outputs'])}")
    if "opencv" in summary and "reference" in summary:
        ratio = summary["opencv"]["fps_median"] / summary["reference"]["fps_median"]
        summary["ratio_opencv_vs_reference"] = ratio
        print(f"lanetorch (opencv backend) vs the plain one-process implementation: "
              f"{ratio:.2f}x")
    if "opencv" in summary:
        med = summary["opencv"]["fps_median"]
        print(f"target {TARGET_FPS:.0f} frames/s end to end (opencv backend, median): "
              f"{'MET' if med >= TARGET_FPS else 'NOT MET'} ({med:.1f})")
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
