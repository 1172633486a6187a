"""Image files in and out through Python's own file I/O.

OpenCV's ``imread`` / ``imwrite`` / ``VideoCapture`` open files themselves: they crash
(a segmentation fault) on file names that are not valid UTF-8, say nothing about why a
write failed, and decode any size of image. Here the bytes are read and written by Python
(any name; a full disk is an OSError with its reason) and decoded / encoded by OpenCV in
memory; an image bigger than a camera's is not decoded. No torch here: the bag writer
process imports this.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

# OpenCV's decoders' own limit, read when cv2 is imported (the CLI sets it before that)
MAX_DECODE_PIXELS = 2**27  # 134 Mpx
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_DECODE_PIXELS))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from lanetorch.errors import InputError  # noqa: E402


@contextlib.contextmanager
def native_messages() -> Iterator[dict]:
    """Catch what C libraries (libjpeg, libpng) print on file descriptor 2 while the block
    runs; ``["text"]`` holds it afterwards. Where stderr has no descriptor (a test's
    capture, a GUI), nothing is caught."""
    caught = {"text": ""}
    try:
        fd = sys.stderr.fileno()
        sys.stderr.flush()
        saved = os.dup(fd)
    except (AttributeError, ValueError, OSError):
        yield caught
        return
    try:
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), fd)
            try:
                yield caught
            finally:
                os.dup2(saved, fd)
                tmp.seek(0)
                caught["text"] = " ".join(tmp.read(2000).decode("utf-8", "replace").split())
    finally:
        os.close(saved)


def header_size(data: bytes) -> tuple[int, int] | None:
    """(W, H) from a PNG or JPEG header without decoding (None for other formats or a
    header that cannot be parsed)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR":
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data) and data[i] == 0xFF:
            marker = data[i + 1]
            if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB,
                          0xCD, 0xCE, 0xCF):
                h = int.from_bytes(data[i + 5:i + 7], "big")
                w = int.from_bytes(data[i + 7:i + 9], "big")
                return w, h
            if marker == 0xD8 or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def opencv_path(path: str | Path) -> str:
    """``path`` as a string OpenCV can take. OpenCV crashes (segmentation fault) on file
    names that are not valid UTF-8, so those are refused here, by name."""
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(f"{text.encode('utf-8', 'backslashreplace').decode()}: the file "
                         "name is not valid UTF-8, which OpenCV cannot open; rename it") from None
    return text


def imread(path: str | Path, flags: int = cv2.IMREAD_COLOR) -> np.ndarray | None:
    """``cv2.imread`` that reads the file in Python: any file name works (OpenCV's own
    reader crashes on names that are not valid UTF-8), an image bigger than a camera's is
    not decoded, and an unreadable file gives None, as cv2.imread does."""
    try:
        data = Path(path).read_bytes() if Path(path).is_file() else b""
    except OSError:
        return None
    size = header_size(data) if data else None
    if not data or (size is not None and size[0] * size[1] > MAX_DECODE_PIXELS):
        return None
    with native_messages():
        try:
            return cv2.imdecode(np.frombuffer(data, np.uint8), flags)
        except cv2.error:
            return None


def imwrite(path: str | Path, img: np.ndarray, ext: str | None = None) -> bool:
    """``cv2.imwrite`` that writes the file in Python (any file name; a write error is an
    OSError with its reason). ``ext`` picks the format (default: the path's suffix)."""
    ok, buf = cv2.imencode(ext or Path(path).suffix or ".png", img)
    if not ok:
        return False
    Path(path).write_bytes(buf.tobytes())
    return True
