"""Arguments shared by sub-commands: which checkpoint to use."""

from __future__ import annotations

import argparse

from lanetorch.presets import preset_names


def add_checkpoint_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    group = parser.add_mutually_exclusive_group(required=required)
    group.add_argument("--preset", metavar="NAME",
                       help=f"shipped checkpoint (checkpoints/): {', '.join(preset_names())}")
    group.add_argument("--checkpoint", metavar="FILE",
                       help="checkpoint JSON file, e.g. from `lanetorch fit`")


def checkpoint_from_args(args: argparse.Namespace):
    """The :class:`lanetorch.checkpoint.Checkpoint` that ``--preset`` / ``--checkpoint``
    name (imported here: the parser must not load numpy)."""
    from lanetorch.checkpoint import load, load_preset

    return load(args.checkpoint) if args.checkpoint else load_preset(args.preset)
