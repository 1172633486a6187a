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
    from pathlib import Path

    from lanetorch.checkpoint import CheckpointError, load, load_preset

    if not args.checkpoint:
        return load_preset(args.preset)
    try:
        return load(args.checkpoint)
    except CheckpointError as exc:
        # `--checkpoint highway`: the name of a shipped preset, not a file here
        if not Path(args.checkpoint).exists() and args.checkpoint in preset_names():
            raise CheckpointError(f"{exc}; the shipped preset is "
                                  f"`--preset {args.checkpoint}`") from exc
        raise
