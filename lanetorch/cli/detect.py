"""Detect lanes in images, folders of images, videos and ROS bags; write annotated pictures or
videos, bird's-eye views and ``lanes.jsonl`` (bags: also ``annotated.bag``; many bags run in
parallel processes or on Ray, see ``lanetorch.batch``)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from lanetorch.cli.common import add_checkpoint_arguments, checkpoint_from_args
from lanetorch.errors import InputError
from lanetorch.io.atomic import atomic_path
from lanetorch.io.progress import Progress

# OpenCV, torch and rosbags are imported where they are used: `lanetorch detect --help`
# must not load them

HELP = "detect lanes in images, image folders, videos and ROS bags"
DEFAULT_TOPIC = "camera/image_raw"  # lanetorch.io.rosbag.DEFAULT_TOPIC (tested equal)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+",
                   help="images, folders of images, videos, ROS1 .bag files, ROS2 bag folders")
    add_checkpoint_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: lanes.jsonl, annotated/ and birdseye/ pictures or "
                   "videos (bags: one folder each)")
    # Memory grows with the batch (about 55 MB per 1242x375 frame on CPU); 4 keeps a
    # detect run on such frames well under 1 GiB, and larger batches are not faster on CPU.
    p.add_argument("--batch-size", type=int, default=4, metavar="N",
                   help="frames per tensor batch (default 4; memory grows with it)")
    p.add_argument("--backend", choices=["torch", "opencv"], default="opencv",
                   help="opencv (the default, fastest) or torch (the tensor ops in hard "
                   "mode); both give the same masks")
    p.add_argument("--resize", action="store_true",
                   help="resize frames of another size to the checkpoint's image_size "
                   "(lanes.jsonl points stay in the input's pixels). It does not make a preset "
                   "fit another camera: the bird's-eye geometry is the preset's camera's")
    p.add_argument("--sequence", action="store_true",
                   help="treat the images as one sequence, in name order: temporal tracking "
                   "across them, and annotated.mp4 / birdseye.mp4 as for a video")
    p.add_argument("--calibration", metavar="JSON",
                   help="calibration JSON from `lanetorch calibrate`: undistort frames first")
    p.add_argument("--fps", type=float, default=None, metavar="HZ",
                   help="frame rate of output videos (default: the video's, or for a bag the "
                   "rate of its header stamps; 10 for an image --sequence)")
    bags = p.add_argument_group("ROS bags")
    bags.add_argument("--topic", default=DEFAULT_TOPIC, metavar="TOPIC",
                      help=f"image topic, leading slash optional (default {DEFAULT_TOPIC})")
    bags.add_argument("--workers", type=int, default=1, metavar="N",
                      help="bags processed in parallel processes (default 1)")
    bags.add_argument("--ray", metavar="auto|ADDRESS", default=None,
                      help="run one Ray task per bag: 'auto' joins the running cluster or "
                      "starts a local one; ADDRESS joins that cluster (needs lanetorch[ray])")
    bags.add_argument("--force", action="store_true",
                      help="redo bags whose output folder is already finished")
    bags.add_argument("--summary-json", default=None, metavar="FILE",
                      help="also write the per-bag summary as JSON to this file")


def _batches(frames, size):
    batch = []
    for f in frames:
        batch.append(f)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def run_frames(det, frames, n_frames, lanes_file, desc, start_index=0,
               on_result=None, batch_size=8, failures=None) -> tuple[int, int]:
    """Run ``det`` over ``frames`` (iterable of :class:`Frame`), writing one JSON line per
    frame to ``lanes_file`` and calling ``on_result(frame, result)``; returns
    (frames, detected). With ``failures`` (a :class:`lanetorch.output.failures.FailureLog`)
    each stretch of frames without lanes gets one line, above the progress bar."""
    from lanetorch.output.records import full_record

    n = detected = 0
    with Progress(n_frames, desc) as bar:
        for batch in _batches(frames, batch_size):
            results = det.process([f.bgr for f in batch], [f.source for f in batch])
            for f, r in zip(batch, results, strict=True):
                rec = full_record(start_index + n, f.source, f.stamp_ns, r.record)
                lanes_file.write(json.dumps(rec) + "\n")
                detected += int(r.record["detected"])
                if failures is not None:
                    line = failures.add(start_index + n, _frame_label(f), r.record["detected"],
                                        r.record["reason"])
                    if line:
                        bar.write(line)
                n += 1
                if on_result is not None:
                    on_result(f, r)
            bar.update(len(batch))
        if failures is not None:
            line = failures.close()  # a stretch does not run on into the next input
            if line:
                bar.write(line)
    return n, detected


def _frame_label(f) -> str:
    """How a failure line names a frame: the image file, or the video and frame number."""
    source = Path(f.source)
    if source.stem == f.name:
        return source.name                              # an image: 00030.jpg
    if f.name.isdigit():
        return f"{source.name} frame {int(f.name)}"     # a video: drive.mp4 frame 37
    return f"{source.name} {f.name}"


def _write_png(path: Path, bgr) -> None:
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), bgr):
            raise OSError(f"{path}: cannot write image")


def detect_bags(args: argparse.Namespace, ckpt, bags: list[Path],
                subfolders: bool | None) -> int:
    """Bags: one output folder each (``--out`` itself for a single bag unless
    ``subfolders``); 1 if any bag failed."""
    from lanetorch.batch import BagOptions, run_bags

    options = BagOptions(ckpt, topic=args.topic, batch_size=args.batch_size,
                         resize=args.resize, backend=args.backend, fps=args.fps,
                         calibration=args.calibration, force=args.force)
    return run_bags(bags, args.out, options, workers=args.workers, ray_address=args.ray,
                    summary_json=args.summary_json, subfolders=subfolders)


def detect(args: argparse.Namespace) -> int:
    from lanetorch.batch import expand_bag_folders
    from lanetorch.io.frames import list_inputs

    ckpt = checkpoint_from_args(args)
    args.inputs = expand_bag_folders(args.inputs)
    inputs = list_inputs(args.inputs)
    bags = [p for kind, p in inputs if kind == "bag"]
    if bags and len(bags) == len(inputs):
        return detect_bags(args, ckpt, bags, subfolders=None)
    if bags:
        # bags beside images/videos: each bag gets its own folder so nothing collides
        rc_bags = detect_bags(args, ckpt, bags, subfolders=True)
        args.inputs = [str(p) for kind, p in inputs if kind != "bag"]
        rc = detect_frames(args, ckpt)
        return rc or rc_bags
    return detect_frames(args, ckpt)


def detect_frames(args: argparse.Namespace, ckpt) -> int:
    from lanetorch.io.frames import Frame, iter_video, list_inputs, read_image, video_info
    from lanetorch.io.video import VideoWriter
    from lanetorch.pipeline import LaneDetector

    undistort = None
    if args.calibration:
        from lanetorch.conditioning.calibration import Undistorter
        undistort = Undistorter.from_file(args.calibration).apply
    from lanetorch.output.failures import FailureLog

    # quiet: the failure lines come from `failures`, one per stretch, with frame and reason
    det = LaneDetector(ckpt, backend=args.backend, resize=args.resize, undistort=undistort,
                       quiet=True)
    failures = FailureLog()
    inputs = list_inputs(args.inputs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    images = [p for kind, p in inputs if kind == "image"]
    videos = [p for kind, p in inputs if kind == "video"]
    total = detected = 0
    with atomic_path(out / "lanes.jsonl") as tmp_lanes, open(tmp_lanes, "w") as lanes:
        if images:
            with contextlib.ExitStack() as stack:
                videos_out = [stack.enter_context(VideoWriter(out / name, args.fps or 10.0))
                              for name in ("annotated.mp4", "birdseye.mp4")] \
                    if args.sequence else []

                def save(f: Frame, r):
                    _write_png(out / "annotated" / f"{f.name}.png", r.annotated_bgr)
                    _write_png(out / "birdseye" / f"{f.name}.png", r.birdseye_bgr)
                    for writer, picture in zip(videos_out, (r.annotated_bgr, r.birdseye_bgr),
                                               strict=False):
                        writer.write(picture)
                    if not args.sequence:
                        det.reset()

                def frames():
                    for p in images:
                        yield Frame(read_image(p), str(p), p.stem)

                n, d = run_frames(det, frames(), len(images), lanes, "detect images",
                                  on_result=save,
                                  batch_size=args.batch_size if args.sequence else 1,
                                  failures=failures)
            total, detected = total + n, detected + d
        for video in videos:
            det.reset()
            n_frames, fps = video_info(video)
            sub = out if len(videos) == 1 else out / video.stem
            with VideoWriter(sub / "annotated.mp4", args.fps or fps) as ann, \
                    VideoWriter(sub / "birdseye.mp4", args.fps or fps) as bev:
                def write(f: Frame, r, ann=ann, bev=bev):
                    ann.write(r.annotated_bgr)
                    bev.write(r.birdseye_bgr)
                n, d = run_frames(det, iter_video(video), n_frames, lanes, f"detect {video.name}",
                                  start_index=total, on_result=write,
                                  batch_size=args.batch_size, failures=failures)
            total, detected = total + n, detected + d
    print(f"{total} frames, lanes detected in {detected} ({100.0 * detected / max(total, 1):.1f} %)"
          f"; wrote {out}")
    summary = failures.summary(total)
    if summary:
        print(summary)
    return 0


def run(args: argparse.Namespace) -> int:
    from lanetorch.checkpoint import CheckpointError

    try:
        return detect(args)
    except (InputError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
