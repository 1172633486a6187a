"""The car's own bonnet (and other fixed overlays, such as a dash-cam's clock) at the
bottom of a camera's frames: the pixels that do not change while the car drives.

Seen over frames of a drive, the road moves under the camera and every road pixel
changes; the bonnet, its reflections' frame and burnt-in text stay where they are. Per
column, the bonnet is the run of rows from the bottom whose grey level varies less than
``max_std`` over the frames (a column's run is smoothed over its neighbours, so a
reflection that moves a little does not cut it short). The lane pipeline must not look
for paint there, and the bird's-eye view starts above it.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> frames = [rng.integers(0, 255, (40, 30, 3), dtype=np.uint8) for _ in range(8)]
    >>> for f in frames:
    ...     f[34:] = 20                                  # a bonnet 6 rows high
    >>> bonnet_top_rows(frames).tolist()[:3]
    [34, 34, 34]
"""

from __future__ import annotations

import cv2
import numpy as np

# a bonnet pixel's grey level varies less than this over the frames (0-255 levels)
MAX_STD = 6.0
# fewer than this share of the bottom row static: no bonnet in view
MIN_SHARE = 0.02


def bonnet_top_rows(frames_bgr, max_std: float = MAX_STD, smooth_px: int = 15,
                    min_frames: int = 5) -> np.ndarray:
    """(W,) int: for each column the first row of the bonnet (``H`` where there is none).

    ``frames_bgr``: BGR uint8 frames of one camera and size, from different moments of a
    drive (at least ``min_frames``; with fewer, or no static bottom, no bonnet)."""
    frames = list(frames_bgr)
    if not frames:
        raise ValueError("no frames to find a bonnet in")
    h, w = frames[0].shape[:2]
    none = np.full(w, h, np.int64)
    if len(frames) < min_frames:
        return none
    grey = np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]).astype(np.float32)
    static = (grey.std(axis=0) < max_std).astype(np.uint8)
    # a pixel counts as static where most of its neighbours along the row are
    k = max(1, smooth_px) | 1
    share = cv2.blur(static.astype(np.float32), (k, 1), borderType=cv2.BORDER_REPLICATE)
    static = share >= 0.5
    if static[-1].mean() < MIN_SHARE:
        return none
    # the run of static rows from the bottom of each column
    moving = ~static[::-1]                       # bottom row first
    first_moving = np.where(moving.any(axis=0), moving.argmax(axis=0), h)
    return (h - first_moving).astype(np.int64)


def region_above(top_rows: np.ndarray, image_size: tuple[int, int], top_row: float = 0.0,
                 step_px: int = 8) -> np.ndarray | None:
    """The region-of-interest polygon (N, 2) between image row ``top_row`` and the bonnet
    (``top_rows`` from :func:`bonnet_top_rows`); None when there is no bonnet."""
    w, h = image_size
    if np.all(top_rows >= h):
        return None
    xs = np.r_[np.arange(0, w, step_px), w - 1]
    ys = np.minimum(top_rows[xs], h) - 1.0
    bottom = np.c_[xs, ys]
    return np.vstack([bottom, [[w - 1, top_row], [0, top_row]]]).astype(np.float64)
