"""Inference throughput at 1242x375: lanetorch's pipeline (OpenCV backend and torch hard
mode) against a plain OpenCV + NumPy implementation of the assignment's algorithm
(``reference_opencv.py``), in the same process, alternating, several rounds.

    .venv/bin/python benchmarks/bench_inference.py [--rounds 5] [--frames 16] [--json OUT]

Both sides do the whole per-frame job: thresholds, bird's-eye warp, lane fit (the
reference: sliding windows + the N-frame average; lanetorch: the tracker with look-ahead
and sanity checks) and the annotated frame (lanetorch also draws the bird's-eye picture
and builds the lane record). Frames are synthetic highway frames (``synthetic_data``,
KITTI camera) plus the real snow frame when ``../shared/data`` is present.
Also timed: the image ops alone (binary bird's-eye view) of each. With road borders
(``thresholds.border``) the ops rows compute them for every frame; the detector only for
the frames whose paint leaves the head in doubt (it prints how many).

Peak memory: each contestant runs once more in its own subprocess; the figure is the
peak resident memory while it is built and runs over the frames, above the resident
memory of the process with its imports and frames loaded (the peak counter is reset with
``/proc/self/clear_refs`` on Linux).

The machine is shared; the ratio of the medians of alternating rounds is the figure
to compare, not a single frames/s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import reference_opencv  # noqa: E402

SNOW = HERE.parent.parent / "shared" / "data" / "mp1" / "frames" / "test_snow.png"
THREADS = 2
# the default inference path must stay this many times as fast as the plain OpenCV one
TARGET_RATIO = 1.5
CONTESTANTS = ("reference", "lanetorch_opencv", "lanetorch_torch")
OPS = ("reference_ops", "opencv_ops", "torch_ops")


def load_frames(n: int) -> list[np.ndarray]:
    """``n`` BGR 1242x375 frames: synthetic highway frames and the real snow frame."""
    from synthetic_data import render_sequence

    frames = [np.ascontiguousarray(f.rgb[..., ::-1])
              for f in render_sequence("highway", n_frames=n, seed=0)]
    if SNOW.is_file():
        snow = cv2.resize(cv2.imread(str(SNOW)), (1242, 375), interpolation=cv2.INTER_AREA)
        frames[-1] = snow
    return frames


def make_runner(name: str, ckpt, batch_size: int):
    """A callable processing all frames once (state reset first, as a new sequence)."""
    from lanetorch.pipeline import LaneDetector

    if name in ("reference", "reference_ops"):
        ref = reference_opencv.from_checkpoint(ckpt)

        def run_ref(frames):
            ref.history.clear()
            for f in frames:
                ref.process(f)

        def run_ref_ops(frames):
            for f in frames:
                b = reference_opencv.combined_binary(f, ref.grad_thresh, ref.color_thresh,
                                                     ref.roi_mask)
                reference_opencv.perspective_transform(b, ref.src, ref.dst, ref.bev_size)
        return run_ref if name == "reference" else run_ref_ops
    backend = "opencv" if "opencv" in name else "torch"
    det = LaneDetector(ckpt, backend=backend, quiet=True)
    if name.endswith("_ops"):
        def run_ops(frames):
            for i in range(0, len(frames), batch_size):
                det.backend.binary_bev(frames[i:i + batch_size])
        return run_ops

    # road borders (lanetorch.threshold.border) come on demand: count the frames that ask
    compute_border = det.backend.border_bev

    def counted_border(frame):
        run_det.border_frames += 1
        return compute_border(frame)

    det.backend.border_bev = counted_border

    def run_det(frames):
        det.reset()
        run_det.border_frames = 0
        for i in range(0, len(frames), batch_size):
            for r in det.process(frames[i:i + batch_size]):
                # built on first access: the whole per-frame job is timed
                r.record, r.annotated_bgr, r.birdseye_bgr  # noqa: B018

    run_det.border_frames = 0
    return run_det


def _rss_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def _checkpoint(spec: str):
    from lanetorch.checkpoint import load, load_preset

    return load(spec) if spec.endswith(".json") else load_preset(spec)


def peak_child(name: str, n_frames: int, batch_size: int, spec: str = "highway") -> dict:
    """(In a subprocess) the peak extra resident memory of one contestant's run."""
    frames = load_frames(n_frames)
    ckpt = _checkpoint(spec)
    before = _rss_kib("VmRSS")
    try:
        Path("/proc/self/clear_refs").write_text("5")  # reset the peak to the current RSS
        reset = True
    except OSError:
        reset = False
    # building the detector (maps, buffers) and its first frames count: they are what a
    # user's process holds
    run = make_runner(name, ckpt, batch_size)
    run(frames)
    peak = _rss_kib("VmHWM")
    return {"name": name, "peak_extra_mib": round((peak - before) / 1024, 1),
            "peak_rss_mib": round(peak / 1024, 1), "peak_reset": reset}


def measure_peaks(names, n_frames: int, batch_size: int,
                  spec: str = "highway") -> dict[str, dict]:
    out = {}
    for name in names:
        res = subprocess.run([sys.executable, __file__, "--peak-child", name, "--frames",
                              str(n_frames), "--batch-size", str(batch_size),
                              "--checkpoint", spec],
                             capture_output=True, text=True, check=False)
        if res.returncode != 0:
            out[name] = {"error": res.stderr.strip().splitlines()[-1:]}
            continue
        out[name] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--frames", type=int, default=16)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--no-torch", action="store_true", help="skip the (slow) torch backend")
    p.add_argument("--no-memory", action="store_true")
    p.add_argument("--json", help="also write the figures here")
    p.add_argument("--checkpoint", default="highway",
                   help="lanetorch's checkpoint: a preset name or a JSON file (highway)")
    p.add_argument("--peak-child", help=argparse.SUPPRESS)
    a = p.parse_args(argv)

    import torch

    torch.set_num_threads(THREADS)
    cv2.setNumThreads(THREADS)
    if a.peak_child:
        print(json.dumps(peak_child(a.peak_child, a.frames, a.batch_size, a.checkpoint)))
        return 0

    ckpt = _checkpoint(a.checkpoint)
    frames = load_frames(a.frames)
    torch_runs = {"lanetorch_torch", "torch_ops"}
    names = [n for n in CONTESTANTS + OPS if not (a.no_torch and n in torch_runs)]
    runners = {n: make_runner(n, ckpt, a.batch_size) for n in names}
    for run in runners.values():  # warm-up
        run(frames[:2])
    times: dict[str, list[float]] = {n: [] for n in names}
    for r in range(a.rounds):
        order = names if r % 2 == 0 else names[::-1]  # alternate who goes first
        for n in order:
            t = time.perf_counter()
            runners[n](frames)
            times[n].append((time.perf_counter() - t) / len(frames))
    fps = {n: 1.0 / statistics.median(ts) for n, ts in times.items()}

    print(f"inference at 1242x375, {len(frames)} frames x {a.rounds} alternating rounds, "
          f"{THREADS} threads (torch, OpenCV), batch {a.batch_size}, cpu count "
          f"{os.cpu_count()}")
    print(f"{'':24s}{'frames/s':>10s}{'ms/frame':>10s}{'min-max ms':>16s}")
    for n in names:
        ts = [1000 * t for t in times[n]]
        print(f"{n:24s}{fps[n]:10.1f}{statistics.median(ts):10.2f}"
              f"{min(ts):8.2f}-{max(ts):.2f}")
    ratios = {"lanetorch_opencv / reference": fps["lanetorch_opencv"] / fps["reference"],
              "opencv_ops / reference_ops": fps["opencv_ops"] / fps["reference_ops"]}
    if not a.no_torch:
        ratios["lanetorch_torch / reference"] = fps["lanetorch_torch"] / fps["reference"]
        ratios["torch_ops / reference_ops"] = fps["torch_ops"] / fps["reference_ops"]
    for k, v in ratios.items():
        print(f"ratio {k:32s} {v:6.2f}")
    if ckpt.thresholds.border.enabled:
        n_border = runners["lanetorch_opencv"].border_frames
        print(f"road borders: the detector computed them for {n_border} of {len(frames)} "
              "frames (where the paint left the head in doubt); the _ops rows compute "
              "them for every frame")
    result = {"frames": len(frames), "rounds": a.rounds, "threads": THREADS,
              "fps": {k: round(v, 2) for k, v in fps.items()},
              "ratios": {k: round(v, 3) for k, v in ratios.items()}}
    if not a.no_memory:
        peaks = measure_peaks([n for n in CONTESTANTS if n in names], a.frames, a.batch_size,
                              a.checkpoint)
        for n, pk in peaks.items():
            if "error" in pk:
                print(f"peak memory {n:20s} failed: {pk['error']}")
            else:
                print(f"peak memory {n:20s} +{pk['peak_extra_mib']:.1f} MiB building and running "
                      f"(process peak {pk['peak_rss_mib']:.0f} MiB incl. torch import)")
        result["peak_memory"] = peaks
    ok = ratios["lanetorch_opencv / reference"] >= TARGET_RATIO
    print(f"target lanetorch (opencv backend) >= {TARGET_RATIO}x the reference: "
          f"{'MET' if ok else 'NOT MET'} ({ratios['lanetorch_opencv / reference']:.2f})")
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
