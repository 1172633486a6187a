"""``lanetorch calibrate-road VIDEO|BAG|FOLDER --out CKPT.json``: a checkpoint for a new camera
from its own unlabelled frames (pose, focal length, bird's-eye view, thresholds), with a
report and two pictures to check it by. See docs/calibrate-road.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lanetorch.errors import InputError

HELP = ("fit a new camera's pose, focal length and thresholds from its own unlabelled video, "
        "bag or frames (no labels, no hand-set points)")
LABEL_FORMATS = ("culane", "tusimple-masks", "kitti-road")
DEFAULT_TOPIC = "camera/image_raw"
DEFAULT_DASH_PERIOD_M = 12.19  # training.road_calibration.focal (tested equal)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="videos, ROS bags, image folders or images of one camera (with "
                        "--labels: optional, the labelled images are used)")
    p.add_argument("--out", required=True, metavar="JSON",
                   help="checkpoint to write; OUT.report.json, OUT.horizon.png and "
                        "OUT.birdseye.png go beside it")
    p.add_argument("--fx", type=float, default=None, metavar="PX",
                   help="focal length in pixels, if known (default: measured from the "
                        "period of broken lane lines, else 0.75 x the frame width)")
    p.add_argument("--calibration", default=None, metavar="JSON",
                   help="a `lanetorch calibrate` file: frames are undistorted and its "
                        "focal length and principal point are used (pass it to detect too)")
    p.add_argument("--lane-width-m", type=float, default=3.6, metavar="M",
                   help="the ego lane's width: it sets the camera's height (US interstate "
                        "3.66, German motorway 3.5-3.75, urban 3.0-3.5)")
    p.add_argument("--dash-period-m", type=float, default=DEFAULT_DASH_PERIOD_M, metavar="M",
                   help="length of one dash plus one gap of the broken lane lines: it sets "
                        "the focal length (US 12.19 = 10 ft + 30 ft; German motorway 18, "
                        "rural 12, urban 9; 0: do not measure)")
    p.add_argument("--frames", type=int, default=100, metavar="N",
                   help="frames used, spread evenly over the inputs")
    p.add_argument("--sequence", action="store_true",
                   help="the images are one drive, in name order (videos and bags are)")
    p.add_argument("--hood-rows", type=int, default=None, metavar="N",
                   help="rows of bonnet at the bottom of the frame (default: found from "
                        "where the lane lines end)")
    p.add_argument("--labels", default=None, metavar="DIR",
                   help="labelled frames of this camera: their ego lanes replace the head's "
                        "own (pose, thresholds); see --format and README 'your own camera'")
    p.add_argument("--format", choices=LABEL_FORMATS, default="culane",
                   help="format of --labels: CULane .lines.txt beside each image, TuSimple "
                        "masks (image/, gt_instance_image/) or KITTI road "
                        "(training/image_2, gt_image_2)")
    p.add_argument("--geometry-only", action="store_true",
                   help="keep the real-road start's thresholds (faster)")
    p.add_argument("--steps", type=int, default=100, metavar="N",
                   help="optimisation steps of the threshold fit")
    p.add_argument("--topic", default=DEFAULT_TOPIC, metavar="TOPIC",
                   help="image topic of bags")
    p.add_argument("--name", default=None, help="name of the checkpoint (default: from --out)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the line search")


def _label_frames(args, max_frames: int):
    """(frames, sources, label lanes) of the labelled images: the images themselves, and
    per frame index the labelled ego lanes' polylines."""
    import numpy as np

    from lanetorch.io.frames import read_image
    from lanetorch.io.labels import read_labels

    labelled = [f for f in read_labels(args.labels, args.format)
                if f.ego_left is not None and f.ego_right is not None]
    if not labelled:
        raise InputError(f"{args.labels}: no labelled frame has both ego lanes")
    pick = np.unique(np.linspace(0, len(labelled) - 1, min(max_frames, len(labelled)))
                     .round().astype(int))
    frames, sources, lanes = [], [], {}
    for k, i in enumerate(pick):
        f = labelled[int(i)]
        frames.append(read_image(f.image_path))
        sources.append(str(f.image_path))
        lanes[k] = (f.lanes[f.ego_left], f.lanes[f.ego_right])
    return frames, sources, lanes


def run(args: argparse.Namespace) -> int:
    import torch

    from lanetorch.checkpoint import CheckpointError
    from training.road_calibration.calibrate import (
        RoadCalibrationConfig,
        RoadCalibrationError,
        calibrate_road,
    )
    from training.road_calibration.inputs import sample_frames
    from training.road_calibration.report import write_outputs

    torch.set_num_threads(1)   # small tensors: see training.fit.Fitter.run
    out = Path(args.out)
    if args.frames < 3:
        print("error: --frames must be at least 3", file=sys.stderr)
        return 2
    if not args.inputs and not args.labels:
        print("error: give the frames to calibrate on (INPUT...) or --labels DIR",
              file=sys.stderr)
        return 2
    intrinsics = {}
    label_lanes = None
    try:
        if args.labels and not args.inputs:
            frames, sources, label_lanes = _label_frames(args, args.frames)
            sequence = args.sequence
        else:
            if args.labels:
                print("note: --labels with INPUT: the labelled images are used for the "
                      "pose and thresholds, INPUT is not read", file=sys.stderr)
                frames, sources, label_lanes = _label_frames(args, args.frames)
                sequence = args.sequence
            else:
                sampled = sample_frames(args.inputs, args.frames, args.topic)
                for line in sampled.problems:
                    print(f"warning: {line} (left out)", file=sys.stderr)
                frames, sources = sampled.frames, sampled.sources
                sequence = sampled.sequence or args.sequence
        if args.calibration:
            from lanetorch.conditioning.calibration import Undistorter
            und = Undistorter.from_file(args.calibration)
            frames = [und.apply(f, s) for f, s in zip(frames, sources, strict=True)]
            K = und.calibration.camera_matrix
            intrinsics = dict(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]),
                              cy=float(K[1, 2]))
        if args.fx is not None:
            intrinsics.update(fx=args.fx, fy=args.fx)
        h, w = frames[0].shape[:2]
        print(f"calibrating on {len(frames)} frames of {w}x{h}"
              + (" (one drive)" if sequence else " (separate frames)")
              + (f", labels {args.labels}" if label_lanes is not None else ""))
        cfg = RoadCalibrationConfig(
            lane_width_m=args.lane_width_m, dash_period_m=args.dash_period_m or None,
            hood_rows_px=args.hood_rows, sequence=sequence,
            fit_thresholds=not args.geometry_only, steps=args.steps, seed=args.seed,
            name=args.name or out.stem, labels=args.labels, labels_format=args.format,
            **intrinsics)
        result = calibrate_road(frames, cfg, sources, label_lanes=label_lanes)
        if args.calibration:
            result.checkpoint.calibration = str(args.calibration)
        result.checkpoint.notes = (f"lanetorch calibrate-road on {len(frames)} frames of "
                                   + ", ".join(map(str, args.inputs or [args.labels])))
        paths = write_outputs(result, frames, out,
                              {"inputs": [str(i) for i in args.inputs],
                               "labels": args.labels})
    except (InputError, CheckpointError, RoadCalibrationError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rep = result.report
    cam, spread = rep["camera"], rep["uncertainty"]

    def pm(key, fmt):
        return f"{cam[key]:{fmt}}" + (f" +- {spread[key]:{fmt}}" if key in spread else "")

    fr = rep["frames"]
    print(f"{fr['carried_the_pose']} of {fr['read']} frames carried the pose "
          f"({fr['confident_detections']} with confident lanes, "
          f"{fr['gentle_confident']} of them without a sharp bend)")
    print(f"  horizon row {pm('horizon_row_px', '.1f')} px, pitch {pm('pitch_deg', '.2f')} "
          f"deg, yaw {pm('yaw_deg', '.2f')} deg, roll {cam['roll_deg']:.2f} deg")
    print(f"  height {pm('height_m', '.3f')} m for a {args.lane_width_m:g} m lane")
    print(f"  focal length {pm('fx_px', '.0f')} px, from the "
          + rep["focal_length"]["source"].replace(" (", ": ").removesuffix(")"))
    print(f"  thresholds: {rep['thresholds']['kept']}")
    for line in result.warnings:
        print(f"warning: {line}")
    print("wrote " + ", ".join(map(str, paths)) + f" ({rep['seconds']:.0f} s)")
    print(f"next: lanetorch detect {' '.join(map(str, args.inputs)) or 'FRAMES'} "
          f"--checkpoint {out}" + (f" --calibration {args.calibration}"
                                   if args.calibration else "") + " --out OUT_DIR")
    return 0
