"""Peak memory of streaming a long ROS bag: 5,000 frames of 1242x375 (about 7 GB raw bgr8).

Generates the bag into a temporary folder from a few real frames, then measures, each in a
fresh process, the peak resident memory of (1) writing it, (2) reading every frame through
``iter_bag_images`` and, with ``--detect``, (3) the whole ``lanetorch detect --preset highway``
run on it (all four outputs, about 15 GB of them), whose peak is the detecting process's plus
its writer process's.
Prints the peaks; exits non-zero when one is over the limit (default 1 GiB).

    .venv/bin/python benchmarks/bench_bag_memory.py                # write + read
    .venv/bin/python benchmarks/bench_bag_memory.py --detect       # + detect (slow on CPU)
    .venv/bin/python benchmarks/bench_bag_memory.py --frames 500 --fmt ros2
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "data"
SIZE = (1242, 375)


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux reports KiB


def source_frames():
    """A few real frames at 1242x375 (the snow frame is 1242x374), or a gradient if absent."""
    import cv2
    import numpy as np

    names = ["mp1/frames/test_snow.png", "mp1/frames/test.png", "mp1/frames/test_large.png"]
    frames = [cv2.imread(str(SHARED / n)) for n in names if (SHARED / n).exists()]
    frames = [cv2.resize(f, SIZE, interpolation=cv2.INTER_AREA) for f in frames if f is not None]
    if not frames:
        ramp = np.linspace(0, 255, SIZE[0], dtype=np.uint8)
        frames = [np.dstack([np.tile(ramp, (SIZE[1], 1))] * 3)]
    return frames


def phase_write(bag: Path, n: int, fmt: str) -> dict:
    from lanetorch.io.rosbag import write_image_bag

    frames = source_frames()
    start = time.perf_counter()
    write_image_bag(bag, (frames[i % len(frames)] for i in range(n)), fmt=fmt, rate_hz=30.0)
    return {"seconds": time.perf_counter() - start, "peak_rss_mib": peak_rss_mib()}


def phase_read(bag: Path) -> dict:
    from lanetorch.io.rosbag import iter_bag_images

    start, count, checksum = time.perf_counter(), 0, 0
    for frame in iter_bag_images(bag):
        count += 1
        checksum += int(frame.bgr[0, 0, 0])  # touch the pixels so decoding really happens
    return {"seconds": time.perf_counter() - start, "frames": count,
            "peak_rss_mib": peak_rss_mib()}


def phase_detect(bag: Path, out: Path, batch_size: str) -> dict:
    from lanetorch.cli import main

    start = time.perf_counter()
    rc = main(["detect", str(bag), "--preset", "highway", "--out", str(out),
               "--batch-size", batch_size])
    if rc != 0:
        raise SystemExit(f"detect failed with exit code {rc}")
    writer = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    # the outputs are written by a second process: its peak counts too
    return {"seconds": time.perf_counter() - start, "rc": rc, "peak_rss_mib": peak_rss_mib(),
            "writer_peak_rss_mib": writer}


def child(args: list[str]) -> dict:
    res = subprocess.run([sys.executable, __file__, "--phase", *args], capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise SystemExit(f"phase {args[0]} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=5000)
    p.add_argument("--fmt", choices=["ros1", "ros2"], default="ros1")
    p.add_argument("--detect", action="store_true", help="also measure a full detect run")
    p.add_argument("--batch-size", type=int, default=4, help="detect's --batch-size")
    p.add_argument("--limit-mib", type=float, default=1024.0)
    p.add_argument("--tmp", default=None, help="folder for the generated bag (default /tmp)")
    p.add_argument("--phase", nargs="+", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.phase:
        kind, *rest = a.phase
        if kind == "write":
            result = phase_write(Path(rest[0]), int(rest[1]), rest[2])
        elif kind == "read":
            result = phase_read(Path(rest[0]))
        else:
            result = phase_detect(Path(rest[0]), Path(rest[1]), rest[2])
        print(json.dumps(result))
        return 0

    work = Path(tempfile.mkdtemp(prefix="bench_bag_", dir=a.tmp))
    try:
        bag = work / ("long.bag" if a.fmt == "ros1" else "long")
        results = {"write": child(["write", str(bag), str(a.frames), a.fmt])}
        size_gb = sum(f.stat().st_size for f in ([bag] if bag.is_file() else bag.rglob("*"))
                      ) / 1e9
        results["read"] = child(["read", str(bag)])
        if results["read"]["frames"] != a.frames:
            raise SystemExit(f"read {results['read']['frames']} frames, wrote {a.frames}")
        if a.detect:
            results["detect"] = child(["detect", str(bag), str(work / "out"),
                                       str(a.batch_size)])
    finally:
        shutil.rmtree(work, ignore_errors=True)

    print(f"bag: {a.frames} frames {SIZE[0]}x{SIZE[1]} bgr8, {a.fmt}, {size_gb:.2f} GB")
    worst = 0.0
    for name, r in results.items():
        rate = f"{a.frames / r['seconds']:.0f} frames/s" if r["seconds"] else ""
        total = r["peak_rss_mib"] + r.get("writer_peak_rss_mib", 0.0)
        split = f" (+ writer process {r['writer_peak_rss_mib']:.0f} MiB = {total:.0f})" \
            if "writer_peak_rss_mib" in r else ""
        print(f"{name:7s} peak RSS {r['peak_rss_mib']:7.1f} MiB{split}  {r['seconds']:7.1f} s  "
              f"{rate}")
        worst = max(worst, total)
    ok = worst < a.limit_mib
    print(f"peak RSS {worst:.1f} MiB / limit {a.limit_mib:.0f} MiB: {'OK' if ok else 'OVER'}"
          f" (ratio {worst / a.limit_mib:.2f})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
