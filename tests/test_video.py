"""Output videos keep every row and column of the input: odd sizes are padded to even
(mp4v stores even sizes only; OpenCV alone drops the last row of a 1242x375 frame)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetorch.io.video import VideoWriter


def _read(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


@pytest.mark.parametrize("size", [(1242, 375), (641, 480), (640, 480)])
def test_odd_sizes_are_padded_not_cropped(tmp_path, size):
    w, h = size
    frame = np.full((h, w, 3), 90, np.uint8)
    frame[-4:] = 250          # a bright band in the last rows ...
    frame[:, -4:] = 250       # ... and columns: they must survive
    path = tmp_path / "v.mp4"
    with VideoWriter(path, fps=10) as vw:
        for _ in range(3):
            vw.write(frame)
    assert vw.size == (w + w % 2, h + h % 2)
    frames = _read(path)
    assert len(frames) == 3
    got = frames[1]
    assert got.shape[:2] == (h + h % 2, w + w % 2)
    # the input's last row and column are there (mp4v is lossy: compare levels roughly)
    assert got[h - 1, : w // 2].mean() > 200 and got[: h // 2, w - 1].mean() > 200
    assert abs(float(got[h // 2, w // 2].mean()) - 90) < 8
    if h % 2:
        assert got[h].mean() < got[h - 1].mean() - 60   # the padding row is black-ish
