"""``lanetorch filters --image FILE... --out DIR``: the noise study (Gaussian vs median)."""

from __future__ import annotations

import sys

from lanetorch.cli import types
from lanetorch.errors import InputError

# the keys of lanetorch.conditioning.noise_study.DEFAULT_LEVELS (tested equal); the study
# loads torch, so it is imported in run(): `lanetorch filters --help` must not load it
NOISE_KINDS = ("salt_and_pepper", "gaussian", "poisson", "speckle")

HELP = ("noise study: add salt-and-pepper, Gaussian, Poisson and speckle noise, compare "
        "Gaussian and median filters by PSNR/SSIM, write tables and a figure")


def add_arguments(parser) -> None:
    parser.add_argument("--image", nargs="+", required=True, metavar="FILE",
                        help="clean image(s) to add noise to")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder for results.csv, summary.csv, summary.md, figure.png")
    parser.add_argument("--noise", nargs="+", choices=sorted(NOISE_KINDS), metavar="KIND",
                        default=list(NOISE_KINDS),
                        help=f"noise kinds: {', '.join(NOISE_KINDS)} (default: all)")
    parser.add_argument("--max-width", type=types.MAX_WIDTH_PX, default=1280, metavar="PX",
                        help="downscale wider images to this width first (default 1280)")
    parser.add_argument("--seed", type=types.SEED, default=0, help="noise seed (default 0)")


def run(args) -> int:
    import cv2

    from lanetorch.conditioning.noise_study import (
        DEFAULT_LEVELS,
        Sweep,
        best_settings,
        make_figure,
        run_study,
        write_outputs,
    )
    from lanetorch.io.atomic import prepare_output_folder
    from lanetorch.io.frames import bgr_to_tensor, read_image

    prepare_output_folder(args.out)
    images = []
    failed = 0
    for path in args.image:
        try:
            bgr = read_image(path)
        except InputError as exc:  # this image alone is left out
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        if bgr.shape[1] > args.max_width:
            scale = args.max_width / bgr.shape[1]
            bgr = cv2.resize(bgr, (args.max_width, round(bgr.shape[0] * scale)),
                             interpolation=cv2.INTER_AREA)
        images.append((str(path), bgr_to_tensor(bgr)))
    if not images:
        print("error: no image could be read", file=sys.stderr)
        return 1
    sweep = Sweep(levels={k: DEFAULT_LEVELS[k] for k in args.noise})
    rows = run_study(images, sweep.levels, sweep.filters(), seed=args.seed, progress=None)
    summary = best_settings(rows)
    figure = make_figure(images[0][1], summary, args.seed)
    paths = write_outputs(args.out, rows, summary, figure, [n for n, _ in images])
    print(paths["summary_md"].read_text())
    for s in summary:
        if s["noise"] in ("salt_and_pepper", "gaussian"):
            print(f"{s['noise']} {s['level']:g}: best is {s['winner']} "
                  f"(Gaussian {s['gaussian_psnr_db']:.2f} dB, median {s['median_psnr_db']:.2f} dB)")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    if failed:
        print(f"{failed} of {len(args.image)} images could not be read (named above)",
              file=sys.stderr)
    return 1 if failed else 0
