"""What the user named on the command line, sorted into images, videos and bags.

A folder stands for all the images, videos and bags directly in it (``*.bag`` files and
ROS2 bag folders, which have a ``metadata.yaml``); a ROS2 bag folder itself is one bag.
Suffixes count in any case (``DRIVE.BAG``, ``IMG.JPG``). An argument that cannot be used
(missing, unreadable folder, unknown type, nothing usable in a folder) does not stop the
others: it comes back as one line naming it and the reason.

Example:
    >>> inputs, problems = collect_inputs(["frames/", "drive.bag"])  # doctest: +SKIP
    >>> [(i.kind, i.path.name) for i in inputs]                    # doctest: +SKIP
    [('image', '0001.png'), ('image', '0002.png'), ('bag', 'drive.bag')]
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm"}
VIDEO_EXTENSIONS = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm"}
BAG_EXTENSIONS = {".bag"}
ROS2_STORAGE_EXTENSIONS = {".db3", ".mcap"}
# files our own runs write; a folder that is also the output folder does not feed them
# back in as inputs
OUTPUT_FILE_NAMES = {"annotated.mp4", "birdseye.mp4", "annotated.bag"}


@dataclass
class Input:
    """One input: ``kind`` is ``"image"``, ``"video"`` or ``"bag"``; ``given`` the
    argument it came from (a file, or the folder that held it)."""
    kind: str
    path: Path
    given: str


def is_ros2_folder(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def kind_of_file(path: Path) -> str | None:
    """``image`` / ``video`` / ``bag`` by suffix (any case), ``None`` for anything else."""
    suffix = path.suffix.lower()
    if suffix in IMAGE_EXTENSIONS:
        return "image"
    if suffix in VIDEO_EXTENSIONS:
        return "video"
    if suffix in BAG_EXTENSIONS:
        return "bag"
    return None


def _file_input(p: Path, given: str) -> tuple[Input | None, str | None]:
    suffix = p.suffix.lower()
    if suffix in ROS2_STORAGE_EXTENSIONS:
        if (p.parent / "metadata.yaml").is_file():
            return Input("bag", p.parent, given), None
        return None, (f"{p}: a ROS2 bag file without the metadata.yaml beside it (pass the "
                      "bag folder that `ros2 bag record` wrote)")
    kind = kind_of_file(p)
    if kind is None:
        return None, (f"{p}: unknown input type (expected an image "
                      f"({', '.join(sorted(IMAGE_EXTENSIONS))}), a video "
                      f"({', '.join(sorted(VIDEO_EXTENSIONS))}), a ROS1 .bag, a ROS2 bag "
                      "folder, or a folder of these)")
    if not p.is_file():
        return None, f"{p}: not a regular file"
    return Input(kind, p, given), None


def _folder_inputs(p: Path, given: str, out: Path | None) -> tuple[list[Input], str | None]:
    try:
        entries = sorted(p.iterdir())
    except OSError as exc:
        return [], f"{p}: cannot list the folder: {exc.strerror or exc}"
    is_out = out is not None and _same(p, out)
    found: list[Input] = []
    storage = []
    for q in entries:
        if q.name.startswith("."):
            continue  # hidden files, and the temporaries of runs writing here
        if is_out and q.name in OUTPUT_FILE_NAMES:
            continue
        try:
            if q.is_dir():
                if is_ros2_folder(q):
                    found.append(Input("bag", q, given))
                continue
            if q.suffix.lower() in ROS2_STORAGE_EXTENSIONS:
                storage.append(q)
                continue
            kind = kind_of_file(q)
            if kind is not None and q.is_file():
                found.append(Input(kind, q, given))
        except OSError:
            continue  # a broken entry is not an input
    if found:
        return found, None
    if storage:
        return [], (f"{p}: looks like a ROS2 bag folder ({storage[0].name}) but has no "
                    "metadata.yaml")
    return [], (f"{p}: folder has no images ({', '.join(sorted(IMAGE_EXTENSIONS))}), videos "
                f"({', '.join(sorted(VIDEO_EXTENSIONS))}) or bags")


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def collect_inputs(raw: list[str | Path], out: str | Path | None = None
                   ) -> tuple[list[Input], list[str]]:
    """The inputs the arguments ``raw`` name, in order, each once, and one problem line
    per argument that cannot be used. ``out``: the output folder (its own output files
    are not taken as inputs)."""
    inputs: list[Input] = []
    problems: list[str] = []
    seen: set[str] = set()
    out_path = Path(out) if out is not None else None

    def add(found: Input) -> None:
        key = os.path.realpath(found.path)
        if key not in seen:
            seen.add(key)
            inputs.append(found)

    for arg in raw:
        given = str(arg)
        p = Path(arg)
        try:
            exists = p.exists()
        except (OSError, ValueError) as exc:
            problems.append(f"{given}: cannot use this path ({exc})")
            continue
        if not exists:
            problems.append(f"{given}: no such file or folder")
            continue
        if is_ros2_folder(p):
            add(Input("bag", p, given))
        elif p.is_dir():
            found, problem = _folder_inputs(p, given, out_path)
            for f in found:
                add(f)
            if problem:
                problems.append(problem)
        else:
            one, problem = _file_input(p, given)
            if one is not None:
                add(one)
            if problem:
                problems.append(problem)
    return inputs, problems
