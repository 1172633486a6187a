"""``lanetorch`` command line: one module per sub-command under ``lanetorch.cli``.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lanetorch.cli import errors

COMMANDS = ["detect", "demo", "synth", "fit", "eval", "info", "ros", "filters", "calibrate"]


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of all sub-commands, or of ``only`` that one (its module alone is
    imported: ``lanetorch detect`` need not load the fitting or ROS code)."""
    parser = argparse.ArgumentParser(prog="lanetorch", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in [only] if only else COMMANDS:
        try:
            module = importlib.import_module(f"lanetorch.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"lanetorch.cli.{name}":
                continue  # sub-command not part of this build
            raise
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        errors.add_debug_argument(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the sub-command is the first argument (the top level has no options but --help)
    args = build_parser(argv[0] if argv and argv[0] in COMMANDS else None).parse_args(argv)
    # every error becomes one line (a traceback only with --debug): lanetorch/cli/errors.py
    return errors.run_command(args)
