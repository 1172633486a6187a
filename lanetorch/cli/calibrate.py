"""``lanetorch calibrate --images DIR --pattern 9x6 --out calib.json``: camera intrinsics
from chessboard photos."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from lanetorch.errors import InputError

HELP = ("calibrate a camera from chessboard photos (OpenCV); writes camera_matrix, "
        "dist_coeffs, image_size and the RMS reprojection error as JSON")


def _pattern(text: str) -> tuple[int, int]:
    import argparse

    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected COLSxROWS of inner corners, e.g. 9x6, got {text!r}") from exc
    if not (2 <= cols <= 100 and 2 <= rows <= 100):
        raise argparse.ArgumentTypeError(
            f"expected 2 to 100 inner corners per row and per column, got {text!r}")
    return cols, rows


def add_arguments(parser) -> None:
    parser.add_argument("--images", required=True, metavar="DIR",
                        help="folder of chessboard photos (or one image file)")
    parser.add_argument("--pattern", default="9x6", type=_pattern, metavar="COLSxROWS",
                        help="inner corners per row x per column (default 9x6)")
    parser.add_argument("--out", required=True, metavar="JSON", help="calibration file")


def run(args) -> int:
    # OpenCV is loaded here, not for --help
    from lanetorch.conditioning.calibration import SizeMismatchWarning, calibrate
    from lanetorch.io.atomic import check_output_file
    from lanetorch.io.frames import read_image
    from lanetorch.io.inputs import IMAGE_EXTENSIONS

    check_output_file(args.out)
    root = Path(args.images)
    if root.is_dir():
        try:
            paths = sorted(p for p in root.iterdir()
                           if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file())
        except OSError as exc:
            print(f"error: {root}: cannot list the folder: {exc.strerror}", file=sys.stderr)
            return 1
    elif root.is_file():
        paths = [root]
    else:
        print(f"error: {root}: no such folder or file", file=sys.stderr)
        return 1
    if not paths:
        print(f"error: {root}: no images ({', '.join(sorted(IMAGE_EXTENSIONS))})",
              file=sys.stderr)
        return 1
    unreadable = []
    for p in paths:  # each bad photo is left out, not the calibration
        try:
            read_image(p)
        except InputError as exc:
            unreadable.append(p)
            print(f"warning: {exc}; skipped", file=sys.stderr)
    paths = [p for p in paths if p not in unreadable]
    if not paths:
        print(f"error: {root}: none of the images is readable", file=sys.stderr)
        return 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SizeMismatchWarning)
        try:
            calib = calibrate(paths, args.pattern, progress=None)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    calib.save(args.out)
    w, h = calib.image_size
    print(f"calibrated {w}x{h} from {len(calib.images_used)} of {len(paths)} images, "
          f"pattern {args.pattern[0]}x{args.pattern[1]}")
    print(f"RMS reprojection error: {calib.rms_px:.3f} px")
    if calib.images_without_board:
        print(f"board not found in {len(calib.images_without_board)} image(s):")
        for p in calib.images_without_board:
            print(f"  {p}")
    if calib.images_skipped_size:
        print(f"skipped {len(calib.images_skipped_size)} image(s) of another size: "
              + ", ".join(calib.images_skipped_size))
    K = calib.camera_matrix
    print(f"fx={K[0, 0]:.1f} fy={K[1, 1]:.1f} cx={K[0, 2]:.1f} cy={K[1, 2]:.1f} px; "
          f"dist={[round(float(d), 4) for d in calib.dist_coeffs]}")
    print(f"wrote {args.out}")
    return 0
