"""The frames a calibration reads: up to N, spread evenly over videos, bags, image folders
and images (one camera), decoded as BGR uint8."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lanetorch.errors import InputError
from lanetorch.io.frames import check_frame, read_image, video_info
from lanetorch.io.image_files import opencv_path
from lanetorch.io.inputs import collect_inputs

# videos with more than this many frames per frame kept are read by seeking
SEEK_STRIDE = 30


@dataclass
class Sampled:
    """Frames in input order, where each came from, whether they are one drive (frames of
    videos or bags, in order) or separate photos (images), and one line per input that
    could not be used (the others are)."""
    frames: list[np.ndarray]
    sources: list[str]
    sequence: bool
    problems: list[str]


def _pick(count: int, share: int) -> np.ndarray:
    """``share`` indices spread evenly over ``range(count)``."""
    if share >= count:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, share).round().astype(int))


def _video_frames(path: Path, share: int) -> tuple[list[np.ndarray], list[str]]:
    count, _ = video_info(opencv_path(path))
    cap = cv2.VideoCapture(opencv_path(path))
    if not cap.isOpened():
        raise InputError(f"{path}: cannot open video (corrupt or unsupported codec)")
    frames, sources = [], []
    try:
        if count is None:           # no frame count in the container: read them all
            every = []
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                every.append(bgr)
            keep = set(_pick(len(every), share).tolist())
            frames = [check_frame(f, f"{path} frame {i}") for i, f in enumerate(every)
                      if i in keep]
            sources = [f"{path} frame {i}" for i in sorted(keep)]
        elif count > SEEK_STRIDE * share:
            # a long video: seek to each frame rather than decode every one on the way
            for i in _pick(count, share).tolist():
                cap.set(cv2.CAP_PROP_POS_FRAMES, i)
                ok, bgr = cap.read()
                if ok:
                    frames.append(check_frame(bgr, f"{path} frame {i}"))
                    sources.append(f"{path} frame {i}")
        else:
            keep = set(_pick(count, share).tolist())
            for i in range(count):
                if not cap.grab():
                    break
                if i in keep:
                    ok, bgr = cap.retrieve()
                    if ok:
                        frames.append(check_frame(bgr, f"{path} frame {i}"))
                        sources.append(f"{path} frame {i}")
    finally:
        cap.release()
    if not frames:
        raise InputError(f"{path}: video has no readable frames")
    return frames, sources


def _bag_frames(path: Path, share: int, topic: str) -> tuple[list[np.ndarray], list[str]]:
    from lanetorch.io.rosbag import BagImages

    bag = BagImages(path, topic)
    keep = set(_pick(len(bag), share).tolist())
    frames, sources = [], []
    for f in bag:
        if f.index in keep:
            frames.append(np.ascontiguousarray(f.bgr))
            sources.append(f"{path} message {f.index}")
    if not frames:
        raise InputError(f"{path}: no images on topic {topic!r}")
    return frames, sources


def sample_frames(inputs: list[str | Path], max_frames: int,
                  topic: str = "camera/image_raw") -> Sampled:
    """Up to ``max_frames`` frames of ``inputs``, shared out by the inputs' frame counts.
    An input that cannot be read is left out with a line in ``problems``;
    :class:`InputError` when none can."""
    items, problems = collect_inputs(inputs)
    counts, usable = [], []
    for item in items:
        try:
            if item.kind == "video":
                n, _ = video_info(opencv_path(item.path))
                counts.append(n or max_frames)
            elif item.kind == "bag":
                from lanetorch.io.rosbag import BagImages
                counts.append(len(BagImages(item.path, topic)))
            else:
                counts.append(1)
            usable.append(item)
        except InputError as exc:
            problems.append(str(exc))
    total = sum(counts)
    images = [i for i, item in enumerate(usable) if item.kind == "image"]
    keep_images = set(np.asarray(images)[_pick(len(images), max_frames * len(images) // total
                                                or 1)].tolist()) if images else set()
    frames, sources = [], []
    for i, (item, n) in enumerate(zip(usable, counts, strict=True)):
        try:
            if item.kind == "image":
                if i in keep_images:
                    frames.append(read_image(item.path))
                    sources.append(str(item.path))
                continue
            share = max(1, int(round(max_frames * n / total)))
            got = _video_frames(item.path, share) if item.kind == "video" else \
                _bag_frames(item.path, share, topic)
        except InputError as exc:
            problems.append(str(exc))
            continue
        frames += got[0]
        sources += got[1]
    if not frames:
        raise InputError(problems[0] if len(problems) == 1 else
                         "no input could be read: " + "; ".join(problems) if problems else
                         "no inputs given")
    sequence = all(item.kind != "image" for item in usable)
    return Sampled(frames, sources, sequence, problems)
