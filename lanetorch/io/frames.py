"""Frames in: images, folders of images and videos, as BGR uint8 (the OpenCV edge), and
the conversions to and from the library's (B, 3, H, W) float RGB tensors."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from lanetorch.errors import InputError
from lanetorch.io.image_files import (  # noqa: F401 - imread, imwrite: part of this API
    MAX_DECODE_PIXELS,
    header_size,
    imread,
    imwrite,
    native_messages,
    opencv_path,
)
from lanetorch.io.inputs import IMAGE_EXTENSIONS, VIDEO_EXTENSIONS  # noqa: F401

# a video whose container announces more frames than it yields by more than this share
# (and one frame) is reported as cut short
VIDEO_SHORTFALL = 0.01
MIN_FPS, MAX_FPS, FALLBACK_FPS = 0.1, 1000.0, 10.0


class InputWarning(UserWarning):
    """A usable input with a flaw the user should hear of (corrupt JPEG data, a video
    shorter than its container says); the message names the file."""


@dataclass
class Frame:
    """One input frame: ``bgr`` (H, W, 3) uint8, where it came from and its stamp (ns)."""
    bgr: np.ndarray
    source: str
    name: str
    stamp_ns: int | None = None


def bgr_to_tensor(frames_bgr: list[np.ndarray] | np.ndarray) -> torch.Tensor:
    """BGR uint8 (H, W, 3) frames -> (B, 3, H, W) float RGB in [0, 1]."""
    arr = np.stack(frames_bgr) if isinstance(frames_bgr, list) else frames_bgr
    if arr.ndim == 3:
        arr = arr[None]
    t = torch.from_numpy(np.ascontiguousarray(arr[..., ::-1]))
    return t.permute(0, 3, 1, 2).float().div_(255.0)


def tensor_to_bgr(batch: torch.Tensor) -> list[np.ndarray]:
    """(B, 3, H, W) float RGB in [0, 1] -> list of BGR uint8 (H, W, 3)."""
    arr = (batch.detach().clamp(0, 1) * 255.0).round().to(torch.uint8)
    arr = arr.permute(0, 2, 3, 1).numpy()[..., ::-1]
    return [np.ascontiguousarray(a) for a in arr]


def check_frame(bgr: np.ndarray | None, source: str) -> np.ndarray:
    """Validate a decoded frame: non-empty (H, W, 3) uint8."""
    if bgr is None or bgr.size == 0:
        raise InputError(f"{source}: empty frame")
    if bgr.ndim == 2:
        bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
    if bgr.ndim != 3 or bgr.shape[2] not in (3, 4):
        raise InputError(f"{source}: expected a colour image, got shape {bgr.shape}")
    if bgr.shape[2] == 4:
        bgr = cv2.cvtColor(bgr, cv2.COLOR_BGRA2BGR)
    if bgr.dtype != np.uint8:
        raise InputError(f"{source}: expected 8-bit pixels, got {bgr.dtype}")
    return bgr


def _jpeg_problem(data: bytes) -> str | None:
    """Why JPEG bytes cannot be a whole picture (None if they can)."""
    if data[:2] != b"\xff\xd8":
        return None
    if not data.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
        return "truncated JPEG (the file ends before its end-of-image marker)"
    return None


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as BGR uint8; :class:`InputError` if unreadable, truncated or
    empty. Decoder complaints about a picture that still decodes (corrupt JPEG data) come
    as an :class:`InputWarning` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    if not data:
        raise InputError(f"{path}: empty file")
    problem = _jpeg_problem(data)
    if problem:
        raise InputError(f"{path}: {problem}")
    size = header_size(data)
    if size is not None and size[0] * size[1] > MAX_DECODE_PIXELS:
        raise InputError(f"{path}: {size[0]}x{size[1]} pixels is more than a camera's "
                         f"(at most {MAX_DECODE_PIXELS:,}); not decoded")
    with native_messages() as caught:
        try:
            bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:  # e.g. more pixels than OPENCV_IO_MAX_IMAGE_PIXELS
            bgr = None
            caught["error"] = " ".join(str(exc).split())[-200:]
    detail = caught.get("error") or caught["text"]
    if bgr is None:
        raise InputError(f"{path}: not a readable image (corrupt or unknown format"
                         + (f"; the decoder says: {detail}" if detail else "") + ")")
    if caught["text"]:
        warnings.warn(f"{path}: the decoder reports damaged data ({caught['text']}); using "
                      "what it decoded", InputWarning, stacklevel=2)
    if bgr.dtype == np.uint16:
        bgr = (bgr >> 8).astype(np.uint8)
    return check_frame(bgr, str(path))


def clamp_fps(fps: float, fallback: float = FALLBACK_FPS) -> float:
    """A container's frame rate, or ``fallback`` where it is missing or absurd (0, 90000)."""
    return float(fps) if MIN_FPS <= fps <= MAX_FPS else fallback


def video_info(path: str | Path) -> tuple[int | None, float]:
    """(frame count or None, frames per second) of a video file."""
    cap = cv2.VideoCapture(str(path))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    finally:
        cap.release()
    return (n if n > 0 else None), clamp_fps(fps)


class VideoFrames:
    """The frames of a video file as :class:`Frame`, stamps from the container's position.

    :class:`InputError` if the file does not open or yields no frame. After iterating,
    ``frames_read`` and ``frames_announced`` (the container's count, None if unknown) tell
    whether the video was cut short (:meth:`shortfall`).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file")
        opencv_path(self.path)
        self.frames_announced, self.fps = video_info(self.path)
        self.frames_read = 0

    def __len__(self) -> int:
        return self.frames_announced or 0

    def __iter__(self) -> Iterator[Frame]:
        path = self.path
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            cap.release()
            raise InputError(f"{path}: cannot open video (corrupt, truncated or an "
                             "unsupported codec)")
        try:
            i = 0
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                stamp = cap.get(cv2.CAP_PROP_POS_MSEC)
                yield Frame(check_frame(bgr, f"{path} frame {i}"), str(path), f"{i:06d}",
                            int(stamp * 1e6) if stamp >= 0 else None)
                i += 1
                self.frames_read = i
            if i == 0:
                raise InputError(f"{path}: video has no readable frames")
        finally:
            cap.release()

    def shortfall(self) -> str | None:
        """Why the video looks cut short, or None."""
        n = self.frames_announced
        if n and self.frames_read < n - max(1, VIDEO_SHORTFALL * n):
            return (f"{self.path}: the video ends after {self.frames_read} of the {n} frames "
                    "its container announces (truncated or corrupt); the frames read were "
                    "processed")
        return None


def iter_video(path: str | Path) -> Iterator[Frame]:
    """Frames of a video file; stamps from the container's position in ms."""
    return iter(VideoFrames(path))
