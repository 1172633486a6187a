"""The shipped checkpoints (presets): where they live and what they are called.

Only the standard library is imported, so that ``lanetorch ... --help`` can list the
presets at once. A preset is a ``*.json`` file in one of :data:`PRESET_DIRS` that is a
checkpoint (``"format": "lanetorch-checkpoint/..."``); the fit reports beside them
(``*.report.json``) are not.

Example:
    >>> {"highway", "gem"} <= set(preset_names())
    True
    >>> "culane.report" in preset_names()
    False
"""

from __future__ import annotations

import re
from pathlib import Path

PRESET_DIRS = (
    Path(__file__).resolve().parent / "presets",
    Path(__file__).resolve().parent.parent / "checkpoints",
)

# the checkpoint format tag, which checkpoint.save writes as the first key
_FORMAT_TAG = re.compile(rb'"format"\s*:\s*"lanetorch-checkpoint/')


def is_checkpoint_file(path: Path) -> bool:
    """Whether ``path`` is a checkpoint JSON (judged by its format tag near the top)."""
    try:
        with open(path, "rb") as f:
            head = f.read(256)
    except OSError:
        return False
    return _FORMAT_TAG.search(head) is not None


def preset_path(name: str) -> Path | None:
    """The checkpoint file of preset ``name``, or None if there is none."""
    for d in PRESET_DIRS:
        p = d / f"{name}.json"
        if p.is_file() and is_checkpoint_file(p):
            return p
    return None


def preset_names() -> list[str]:
    """Names of the shipped checkpoints, sorted."""
    names = set()
    for d in PRESET_DIRS:
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.json") if is_checkpoint_file(p))
    return sorted(names)
