"""``lanetorch`` command line: one module per sub-command under ``lanetorch.cli``.

Each module defines ``HELP`` (one line, the same as its entry in :data:`COMMANDS`),
``add_arguments(parser)`` and ``run(args) -> int``. Only the sub-command that runs is
imported, and building its parser imports nothing heavy (torch, numpy, OpenCV, Kornia,
rosbags are imported inside ``run``), so ``lanetorch --help`` and ``lanetorch CMD --help``
answer at once.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lanetorch import __version__
from lanetorch.cli import errors

DESCRIPTION = (
    "Camera lane detection for ROS cameras: gradient and colour thresholds, a bird's-eye "
    "warp and sliding-window lane fits, whose thresholds and camera geometry are fitted to "
    "labelled frames (checkpoints) instead of tuned by hand.")

# name: one-line summary (the module's HELP), listed by `lanetorch --help` without
# importing the modules
COMMANDS = {
    "detect": "detect lanes in images, image folders, videos and ROS bags",
    "demo": "render a synthetic highway drive and detect lanes in it",
    "synth": "render labelled synthetic road frames (highway or gem) with conditions",
    "fit": "fit thresholds and bird's-eye geometry to labelled frames",
    "eval": ("score lane predictions (lanes.jsonl) against CULane / TuSimple / KITTI road / "
             "synthetic labels"),
    "info": "show the topics, message types, counts, duration and image sizes of ROS bags",
    "ros": ("run the ROS node lane_detection (ROS 1, or ROS 2 with --ros2): camera/image_raw "
            "in; lane_detection/annotate, /birdseye and /lanes out"),
    "play": ("publish the images of ROS bags (ROS 1 .bag or ROS 2 folder) at their recorded "
             "rate, to ROS 1 or ROS 2 (--ros2): a bag player for pip-only installs"),
    "filters": "noise study: add salt-and-pepper, Gaussian, Poisson and speckle noise, compare "
               "Gaussian and median filters by PSNR/SSIM, write tables and a figure",
    "calibrate": "calibrate a camera from chessboard photos (OpenCV); writes camera_matrix, "
                 "dist_coeffs, image_size and the RMS reprojection error as JSON",
    "calibrate-road": ("fit a new camera's pose, focal length and thresholds from its own "
                       "unlabelled video, bag or frames (no labels, no hand-set points)"),
}

# where each sub-command is explained (paths in the repository)
DOCS = {
    "detect": "README.md, docs/rosbags.md",
    "demo": "README.md",
    "synth": "docs/synthetic.md",
    "fit": "docs/fitting.md",
    "eval": "docs/evaluation.md",
    "info": "docs/rosbags.md",
    "ros": "docs/ros.md",
    "play": "docs/ros.md",
    "filters": "docs/conditioning.md",
    "calibrate": "docs/conditioning.md",
    "calibrate-road": "docs/calibrate-road.md",
}


def command_module(name: str) -> str:
    """The module of sub-command ``name``: ``calibrate-road`` is in
    ``lanetorch.cli.calibrate_road``."""
    return f"lanetorch.cli.{name.replace('-', '_')}"


EPILOG = ("Run 'lanetorch COMMAND --help' for the options of a command. Start with README.md; "
          "each command's page is named at the end of its --help.")


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help when it has a default worth showing
    (not None, False or empty, and not already written in the help)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (text and "%(default)" not in text and "default" not in text.lower()
                and default is not None and default is not False and default != ""
                and default is not argparse.SUPPRESS
                and action.option_strings and action.nargs != 0):
            shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) \
                else default
            text += f" (default: {shown})"
        return text


def _top_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    parser = argparse.ArgumentParser(prog="lanetorch", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"lanetorch {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    return parser, sub


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser. With ``only`` (a name in :data:`COMMANDS`) that sub-command's
    parser is complete (its module alone is imported); the others, and all of them without
    ``only``, are listed but carry no options: enough for ``--help`` and for naming a
    command that does not exist."""
    parser, sub = _top_parser()
    for name, summary in COMMANDS.items():
        if name != only:
            sub.add_parser(name, help=summary)
            continue
        module = importlib.import_module(command_module(name))
        p = sub.add_parser(name, help=summary, description=module.HELP[0].upper() +
                           module.HELP[1:] + ".", epilog=f"More: {DOCS[name]}.",
                           formatter_class=HelpFormatter)
        module.add_arguments(p)
        errors.add_debug_argument(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the sub-command is the first argument (the top level has no options but --help and
    # --version)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    if not argv:
        parser.print_help(sys.stderr)
        return 2
    args = parser.parse_args(argv)
    # every error becomes one line (a traceback only with --debug): lanetorch/cli/errors.py
    return errors.run_command(args)
