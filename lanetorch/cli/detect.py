"""Detect lanes in images, folders of images, videos and ROS bags; write annotated pictures or
videos, bird's-eye views and ``lanes.jsonl`` (bags: also ``annotated.bag``; many bags run in
parallel processes or on Ray, see ``lanetorch.batch``).

Every input succeeds or fails alone (``lanetorch.frames_batch``, ``lanetorch.batch``): a
line names each one that fails and why, the others are processed, the run writes all it
did, prints a summary and exits with 1 when any input failed (2: bad arguments or
checkpoint, nothing done). Finished work is skipped when the same command runs again.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from lanetorch.cli import types
from lanetorch.cli.common import add_checkpoint_arguments, checkpoint_from_args

# OpenCV, torch and rosbags are imported where they are used: `lanetorch detect --help`
# must not load them

HELP = "detect lanes in images, image folders, videos and ROS bags"
DEFAULT_TOPIC = "camera/image_raw"  # lanetorch.io.rosbag.DEFAULT_TOPIC (tested equal)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+",
                   help="images, folders (their images, videos and bags), videos, ROS1 .bag "
                   "files, ROS2 bag folders")
    add_checkpoint_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: lanes.jsonl, annotated/ and birdseye/ pictures or "
                   "videos (several videos or bags: one folder each)")
    # Memory grows with the batch (about 55 MB per 1242x375 frame on CPU); 4 keeps a
    # detect run on such frames well under 1 GiB, and larger batches are not faster on CPU.
    p.add_argument("--batch-size", type=types.BATCH_SIZE, default=4, metavar="N",
                   help="frames per tensor batch, 1 to 256 (default 4; memory grows with it)")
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
    p.add_argument("--fps", type=types.FPS, default=None, metavar="HZ",
                   help="frame rate of output videos, 0.1 to 1000 (default: the video's, or "
                   "for a bag the rate of its header stamps; 10 for an image --sequence)")
    p.add_argument("--force", action="store_true",
                   help="redo inputs whose outputs are already finished (an unchanged "
                   "input is otherwise skipped)")
    bags = p.add_argument_group("ROS bags")
    bags.add_argument("--topic", default=DEFAULT_TOPIC, metavar="TOPIC",
                      help=f"image topic, leading slash optional (default {DEFAULT_TOPIC})")
    bags.add_argument("--workers", type=types.WORKERS, default=1, metavar="N",
                      help="bags processed in parallel processes (default 1)")
    bags.add_argument("--ray", metavar="auto|ADDRESS", default=None,
                      help="run one Ray task per bag: 'auto' joins the running cluster or "
                      "starts a local one; ADDRESS joins that cluster (needs lanetorch[ray])")
    bags.add_argument("--summary-json", default=None, metavar="FILE",
                      help="also write the per-input summary as JSON to this file")


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _report(r) -> None:
    if r.status in ("failed", "partial"):
        _say(f"[{r.status}] {r.error}")
    else:
        _say(f"[{r.status}] {r.bag}: {r.frames} frames, {r.fps:.1f} frames/s")


def detect(args: argparse.Namespace) -> int:
    from lanetorch.batch import (
        BagJob,
        BagOptions,
        BagResult,
        bag_output_names,
        check_summary_json,
        run_jobs,
        summary_table,
    )
    from lanetorch.io.atomic import prepare_output_folder
    from lanetorch.io.frames import opencv_path
    from lanetorch.io.inputs import collect_inputs
    from lanetorch.io.output_names import OutputNames, common_root, relative_stem

    # everything that would stop the whole run is checked before any work is done
    ckpt = checkpoint_from_args(args)
    opencv_path(args.out)  # the videos are written by OpenCV
    out = prepare_output_folder(args.out)
    check_summary_json(args.summary_json)
    if args.ray:
        from lanetorch.batch import check_ray_address
        check_ray_address(args.ray)
    if args.calibration:
        from lanetorch.conditioning.calibration import Undistorter
        Undistorter.from_file(args.calibration)

    inputs, problems = collect_inputs(args.inputs, out)
    for problem in problems:
        _say(f"[failed] {problem}")
    images = [i.path for i in inputs if i.kind == "image"]
    folders = [i for i in inputs if i.kind in ("bag", "video")]
    # one bag or video alone writes into --out itself; otherwise each gets its own folder,
    # named after its path relative to the inputs' common root
    alone = len(folders) == 1 and not images
    if alone:
        folder_names = [""]
    else:
        folder_names, notes = bag_output_names(
            [i.path for i in folders], reserved=("annotated", "birdseye"))
        for note in notes:
            _say(note)
    images_named: list[tuple[Path, str]] = []
    if images:
        root = common_root(images)
        names = OutputNames()
        images_named = [(p, names.claim(relative_stem(p, root), p)) for p in images]
        for note in names.notes:
            _say(note)
    # an output must never land on an input (--out inside the inputs' folders)
    planned = {}
    for i, name in zip(folders, folder_names, strict=True):
        d = out / name if name else out
        planned[i.path] = [d / f for f in ("annotated.mp4", "birdseye.mp4", "lanes.jsonl",
                                           "annotated.bag")]
    shared = [out / "lanes.jsonl"] + ([out / "annotated.mp4", out / "birdseye.mp4"]
                                      if args.sequence else [])
    for p, name in images_named:
        planned[p] = [out / "annotated" / f"{name}.png", out / "birdseye" / f"{name}.png",
                      *shared]
    clobbered = _overwrites_an_input(planned, [i.path for i in inputs])
    for path, target in clobbered.items():
        problems.append(f"{path}: its outputs would overwrite the input {target}; give "
                        "--out a folder outside the inputs")
        _say(f"[failed] {problems[-1]}")
    folder_names = [n for i, n in zip(folders, folder_names, strict=True)
                    if i.path not in clobbered]
    folders = [i for i in folders if i.path not in clobbered]
    images_named = [(p, n) for p, n in images_named if p not in clobbered]
    images = [p for p, _ in images_named]
    rows: list[tuple[str, BagResult]] = []
    failures = None  # frames without lanes (images and videos): lanetorch.output.failures

    bag_jobs = []
    bag_options = BagOptions(ckpt, topic=args.topic, batch_size=args.batch_size,
                             resize=args.resize, backend=args.backend, fps=args.fps,
                             calibration=args.calibration, force=args.force)
    for i, name in zip(folders, folder_names, strict=True):
        if i.kind == "bag":
            bag_jobs.append((BagJob(i.path, out / name if name else out, bag_options), name))
    if bag_jobs:
        results = run_jobs([j for j, _ in bag_jobs], args.workers, args.ray,
                           _report if len(bag_jobs) > 1 or images or len(folders) > 1
                           else None)
        rows += [(name or Path(j.bag).name, r) for (j, name), r in
                 zip(bag_jobs, results, strict=True)]

    if images or any(i.kind == "video" for i in folders):
        from lanetorch.frames_batch import (
            FrameOptions,
            process_images,
            process_sequence,
            process_video,
        )
        from lanetorch.pipeline import LaneDetector

        undistort = None
        if args.calibration:
            from lanetorch.conditioning.calibration import Undistorter
            undistort = Undistorter.from_file(args.calibration).apply
        from lanetorch.output.failures import FailureLog

        # quiet: the failure lines come from `failures`, one per stretch, with frame and
        # reason
        det = LaneDetector(ckpt, backend=args.backend, resize=args.resize,
                           undistort=undistort, quiet=True)
        failures = FailureLog()
        opts = FrameOptions(ckpt, backend=args.backend, resize=args.resize,
                            calibration=args.calibration, fps=args.fps,
                            batch_size=args.batch_size, force=args.force)
        if images:
            named = list(images_named)
            if args.sequence:
                named.sort(key=lambda item: item[1])  # one drive, in name order
                result, left_out = process_sequence(det, named, out, opts, failures=failures)
                _report(result)
                rows.append((f"{len(images)} images (sequence)", result))
                rows += [(Path(f.bag).name, f) for f in left_out]
            else:
                results = process_images(det, named, out, opts, failures=failures)
                done = [r for r in results if r.status != "failed"]
                if done:  # one row for the images done, one per image that failed
                    rows.append((f"{len(done)} images", _images_row(done, out)))
                rows += [(relative_stem(Path(r.bag), root, keep_suffix=True), r)
                         for r in results if r.status == "failed"]
        for i, name in zip(folders, folder_names, strict=True):
            if i.kind == "video":
                r = process_video(det, i.path, out / name if name else out, opts,
                                  failures=failures)
                if len(folders) > 1 or images or r.status != "ok":
                    _report(r)
                rows.append((name or i.path.name, r))

    for problem in problems:  # the arguments that named nothing usable
        given = problem.split(": ")[0]
        rows.append((given, BagResult(given, "-", "failed", error=problem)))
    results = [r for _, r in rows]
    if bag_jobs and len(rows) == len(bag_jobs):  # bags only: the bags' table, as always
        print(summary_table(results))
    else:
        if len(rows) > 1 or any(r.status in ("failed", "partial") for r in results):
            print(summary_table(results, "input", [n for n, _ in rows]))
        ok = [r for r in results if r.status != "failed"]
        frames, detected = sum(r.frames for r in ok), sum(r.detected for r in ok)
        print(f"{frames} frames, lanes detected in {detected} "
              f"({100.0 * detected / max(frames, 1):.1f} %); wrote {out}")
        if failures is not None and (summary := failures.summary(frames)):
            print(summary)
    if args.summary_json:
        from lanetorch.io.atomic import atomic_write_text
        atomic_write_text(args.summary_json, json.dumps([asdict(r) for r in results],
                                                        indent=1))
    return 1 if any(r.status in ("failed", "partial") for r in results) else 0


def _overwrites_an_input(planned: dict[Path, list[Path]], inputs: list[Path]
                         ) -> dict[Path, Path]:
    """The inputs whose planned outputs would land on an input file: {input: the file}."""
    import os

    real = {os.path.realpath(p): p for p in inputs}
    hit = {}
    for source, targets in planned.items():
        for target in targets:
            other = real.get(os.path.realpath(target))
            if other is not None:
                hit[source] = other
                break
    return hit


def _images_row(done, out: Path):
    """One summary row for the images done (each failed one has its own row)."""
    from lanetorch.batch import BagResult

    status = "skipped" if all(r.status == "skipped" for r in done) else "ok"
    return BagResult("images", str(out), status, sum(r.frames for r in done),
                     sum(r.detected for r in done), sum(r.seconds for r in done))


def run(args: argparse.Namespace) -> int:
    return detect(args)
