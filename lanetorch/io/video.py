"""Video out, written under a temporary name and renamed when complete."""

from __future__ import annotations

import contextlib
from pathlib import Path

import cv2
import numpy as np

from lanetorch.io.atomic import atomic_path


class VideoWriter:
    """Atomic mp4 writer for BGR uint8 frames; the size is taken from the first frame.

    mp4v stores only even widths and heights, and OpenCV silently drops the last row or
    column of an odd-sized frame (a 1242x375 frame came out 1242x374). Odd sizes are
    therefore padded, never cropped: one black row at the bottom and/or one black column
    at the right, so every input row and column is in the video (``size`` is the stored
    size).

    Example:
        >>> with VideoWriter("out/annotated.mp4", fps=10) as vw:  # doctest: +SKIP
        ...     vw.write(frame_bgr)
    """

    def __init__(self, path: str | Path, fps: float, fourcc: str = "mp4v"):
        self.path, self.fps, self.fourcc = Path(path), float(fps), fourcc
        self._stack = contextlib.ExitStack()
        self._writer = None
        self._size = None      # the frames' (W, H)
        self.size = None       # the stored (W, H): even
        self._padded = None    # reused buffer of the stored size for odd-sized frames
        self.count = 0

    def __enter__(self) -> VideoWriter:
        self._tmp = self._stack.enter_context(atomic_path(self.path))
        return self

    def write(self, frame_bgr: np.ndarray) -> None:
        h, w = frame_bgr.shape[:2]
        if self._writer is None:
            self._size = (w, h)
            self.size = (w + w % 2, h + h % 2)
            self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*self.fourcc),
                                           self.fps, self.size)
            if not self._writer.isOpened():
                raise OSError(f"{self.path}: cannot open a video writer")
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
            self._stack.__exit__(OSError, OSError("no frames"), None)
            return False
        return self._stack.__exit__(exc_type, exc, tb)
