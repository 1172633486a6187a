"""Video out, written under a temporary name, read back, and renamed when complete."""

from __future__ import annotations

import contextlib
import errno
import sys
from pathlib import Path

import cv2
import numpy as np

from lanetorch.errors import OutputError
from lanetorch.io.atomic import AtomicGroup, atomic_path
from lanetorch.io.image_files import opencv_path


def check_video_file(path: str | Path, frames: int, target: str | Path | None = None) -> None:
    """Raise :class:`OutputError` unless the video at ``path`` opens, announces ``frames``
    frames and its last frame decodes. OpenCV's writer never reports a failed write (a
    full disk leaves a file without its index), so this is how a failure is noticed."""
    name = target or path
    cap = cv2.VideoCapture(opencv_path(path))
    try:
        if not cap.isOpened():
            raise OutputError(errno.EIO, f"the video written ({frames} frames) cannot be "
                              "read back: was the disk full?", str(name))
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if count != frames:
            raise OutputError(errno.EIO, f"the video written holds {count} of the {frames} "
                              "frames: was the disk full?", str(name))
        cap.set(cv2.CAP_PROP_POS_FRAMES, max(frames - 1, 0))
        if not cap.read()[0]:
            raise OutputError(errno.EIO, "the last frame of the video written does not "
                              "decode: was the disk full?", str(name))
    finally:
        cap.release()


class VideoWriter:
    """Atomic mp4 writer for BGR uint8 frames; the size is taken from the first frame.

    mp4v stores only even widths and heights, and OpenCV silently drops the last row or
    column of an odd-sized frame (a 1242x375 frame came out 1242x374). Odd sizes are
    therefore padded, never cropped: one black row at the bottom and/or one black column
    at the right, so every input row and column is in the video (``size`` is the stored
    size).

    On leaving the ``with`` block the file is read back (:func:`check_video_file`) before
    it is renamed into place; a video that does not read back is removed and raises
    :class:`~lanetorch.errors.OutputError`. With ``group`` the rename is the group's
    (:class:`~lanetorch.io.atomic.AtomicGroup`: all outputs of an input, or none).

    Example:
        >>> with VideoWriter("out/annotated.mp4", fps=10) as vw:  # doctest: +SKIP
        ...     vw.write(frame_bgr)
    """

    def __init__(self, path: str | Path, fps: float, fourcc: str = "mp4v",
                 group: AtomicGroup | None = None):
        self.path, self.fps, self.fourcc = Path(path), float(fps), fourcc
        self.group = group
        self._stack = contextlib.ExitStack()
        self._writer = None
        self._size = None      # the frames' (W, H)
        self.size = None       # the stored (W, H): even
        self._padded = None    # reused buffer of the stored size for odd-sized frames
        self.count = 0

    def __enter__(self) -> VideoWriter:
        if self.group is not None:
            self._tmp = self.group.path(self.path)
        else:
            self._tmp = self._stack.enter_context(atomic_path(self.path))
        return self

    def write(self, frame_bgr: np.ndarray) -> None:
        h, w = frame_bgr.shape[:2]
        if self._writer is None:
            self._size = (w, h)
            self.size = (w + w % 2, h + h % 2)
            self._writer = cv2.VideoWriter(opencv_path(self._tmp),
                                           cv2.VideoWriter_fourcc(*self.fourcc),
                                           self.fps, self.size)
            if not self._writer.isOpened():
                raise OutputError(errno.EIO, f"cannot open a video writer ({self.fourcc}, "
                                  f"{w}x{h}, {self.fps:g} frames/s)", str(self.path))
        elif (w, h) != self._size:
            frame_bgr = cv2.resize(frame_bgr, self._size, interpolation=cv2.INTER_AREA)
        if self.size != self._size:
            if self._padded is None:
                self._padded = np.zeros((self.size[1], self.size[0], 3), np.uint8)
            self._padded[:self._size[1], :self._size[0]] = frame_bgr
            frame_bgr = self._padded
        self._writer.write(np.ascontiguousarray(frame_bgr))
        self.count += 1

    def __exit__(self, exc_type, exc, tb):
        if self._writer is not None:
            self._writer.release()
        if exc_type is None and self.count == 0:
            # nothing was written: drop the temporary file instead of renaming it
            if self.group is not None:
                self.group.discard(self._tmp)
            self._stack.__exit__(OSError, OSError("no frames"), None)
            return False
        if exc_type is None:
            try:
                check_video_file(self._tmp, self.count, self.path)
            except BaseException:
                self._stack.__exit__(*sys.exc_info())
                raise
        return self._stack.__exit__(exc_type, exc, tb)
