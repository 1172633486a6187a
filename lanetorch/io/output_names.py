"""Output names that never collide.

Each input's outputs are named after its path relative to the inputs' common root, without
the suffix: ``front/0001.png`` and ``rear/0001.png`` give ``annotated/front/0001.png`` and
``annotated/rear/0001.png``; ``a/drive.mp4`` and ``b/drive.mp4`` the folders ``a/drive/``
and ``b/drive/``. Two inputs that still want the same name (``frame.png`` and
``frame.jpg``; ``drive.bag`` and ``drive.mp4``) are told apart by the suffix
(``frame_jpg``, ``drive_mp4``), then by ``_2``, ``_3``; each such rename is reported.
Names are compared without case (so they stay apart on macOS and Windows disks), and a
folder is never put inside another input's folder.

Example:
    >>> names = OutputNames()
    >>> names.claim("frame", Path("a/frame.png")), names.claim("frame", Path("a/frame.jpg"))
    ('frame', 'frame_jpg')
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

# names at the top of an output folder that belong to the images' and a single input's
# outputs; a bag's or video's folder never takes one of them
RESERVED = ("annotated", "birdseye", "lanes.jsonl", "annotated.mp4", "birdseye.mp4",
            "annotated.bag", ".done")


def common_root(paths: list[Path]) -> Path:
    """The deepest folder that holds every path (their parents' common path)."""
    parents = [os.path.dirname(os.path.abspath(p)) for p in paths]
    if not parents:
        return Path(".")
    try:
        return Path(os.path.commonpath(parents))
    except ValueError:  # different drives (Windows)
        return Path(Path(parents[0]).anchor)


def relative_stem(path: Path, root: Path, keep_suffix: bool = False) -> str:
    """``path`` relative to ``root``, as a POSIX path without its suffix (folders keep
    theirs: a ROS2 bag folder ``run.2024`` stays ``run.2024``)."""
    rel = Path(os.path.relpath(os.path.abspath(path), root))
    parts = list(rel.parts)
    if parts and parts[0] == "..":  # not under root (cannot happen for common_root)
        parts = [Path(path).name]
    if not keep_suffix and parts:
        parts[-1] = Path(parts[-1]).stem or parts[-1]
    name = str(PurePosixPath(*parts)) if parts else Path(path).stem
    # a file name that is not valid UTF-8 gets one that is (U+FFFD for the bad bytes)
    name = os.fsencode(name).decode("utf-8", "replace")
    return name if name not in ("", ".") else "input"


class OutputNames:
    """Hands out unique names; ``folders=True`` also keeps one name from being a folder
    inside another (``a`` and ``a/b``). ``notes`` lists every rename, for the user."""

    def __init__(self, reserved: tuple[str, ...] = (), folders: bool = False):
        self.folders = folders
        self._used: dict[str, Path | None] = {r.lower(): None for r in reserved}
        self.notes: list[str] = []

    def _clash(self, name: str) -> Path | None | bool:
        key = name.lower()
        if key in self._used:
            return self._used[key] or True
        if self.folders:
            for used, source in self._used.items():
                if used.startswith(key + "/") or key.startswith(used + "/"):
                    return source or True
        return False

    def claim(self, wanted: str, source: Path) -> str:
        """A name for ``source``: ``wanted`` if free, else a reported variant."""
        clash = self._clash(wanted)
        if clash is False:
            self._used[wanted.lower()] = source
            return wanted
        flat = wanted.replace("/", "_") if self.folders else wanted
        candidates = []
        suffix = Path(source).suffix.lower().lstrip(".")
        if suffix:
            candidates.append(f"{flat}_{suffix}")
        candidates += [f"{flat}_{k}" for k in range(2, 10_000)]
        for name in candidates:
            if self._clash(name) is False:
                self._used[name.lower()] = source
                other = f" (like {clash})" if isinstance(clash, Path) else " (a reserved name)"
                self.notes.append(f"note: {source} would write as '{wanted}'{other}; its "
                                  f"outputs are named '{name}'")
                return name
        raise RuntimeError(f"no free output name for {source}")  # pragma: no cover
