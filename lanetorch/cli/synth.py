"""``lanetorch synth``: render a labelled synthetic drive (frames, masks, labels.jsonl).

Example::

    lanetorch synth --scenario gem --frames 90 --seed 3 --out synth_gem \\
        --conditions snow,shadow:0.7 --video --bag
"""

from __future__ import annotations

import argparse
import sys

from lanetorch.cli import types

HELP = "render labelled synthetic road frames (highway or gem) with conditions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", choices=("highway", "gem"), default="highway",
                   help="highway: a KITTI-style car camera, 1242x375; gem: the GEM Gazebo "
                   "simulator's camera, 640x480")
    p.add_argument("--frames", type=types.FRAMES, default=100, metavar="N",
                   help="number of frames")
    p.add_argument("--seed", type=types.SEED, default=0,
                   help="random seed: same seed, same bytes")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--conditions", default="", metavar="LIST",
                   help="comma list of name[:strength], e.g. snow,shadow:0.7; names: "
                        "shadow, bright, dim, worn, vehicles, snow, rain, gaussian_noise, "
                        "salt_pepper, motion_blur (default: none, a clear day)")
    p.add_argument("--world", choices=("varied", "plain"), default=None,
                   help="varied: real roads' variety (urban roads with kerbs, parked cars, "
                   "shadows, worn paint, exposure, compression; highway's default); plain: "
                   "the clean road with perfect paint (gem's only world)")
    p.add_argument("--video", action="store_true", help="also write video.mp4 (mp4v)")
    p.add_argument("--bag", action="store_true",
                   help="also write camera.bag (ROS1, sensor_msgs/Image bgr8 on "
                        "camera/image_raw)")
    p.add_argument("--workers", type=types.WORKERS, default=1, metavar="N",
                   help="processes rendering in parallel (same bytes; 2 on a 2-core machine)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from lanetorch.errors import InputError
    from synthetic_data import write_dataset
    from synthetic_data.conditions import parse_conditions

    if args.frames < 1:
        print(f"lanetorch synth: --frames must be at least 1, got {args.frames}",
              file=sys.stderr)
        return 2
    try:
        conditions = parse_conditions(args.conditions)
    except ValueError as exc:
        print(f"lanetorch synth: --conditions: {exc}", file=sys.stderr)
        return 2
    from lanetorch.io.atomic import prepare_output_folder

    if args.world == "varied" and args.scenario == "gem":
        print("lanetorch synth: --world varied: the gem scenario has only the plain world "
              "(the simulator's look)", file=sys.stderr)
        return 2
    prepare_output_folder(args.out)
    try:
        out = write_dataset(args.out, args.scenario, args.frames, args.seed,
                            conditions=conditions, video=args.video, bag=args.bag,
                            progress=not args.no_progress, workers=max(1, args.workers),
                            world=args.world)
    except (OSError, InputError) as exc:
        print(f"lanetorch synth: {args.out}: {exc}", file=sys.stderr)
        return 1
    extra = [name for name, on in (("video.mp4", args.video), ("camera.bag", args.bag)) if on]
    print(f"wrote {args.frames} {args.scenario} frames, masks and labels.jsonl"
          f"{' + ' + ', '.join(extra) if extra else ''} to {out}")
    return 0
