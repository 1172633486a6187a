"""The car's own bonnet at the bottom of a camera's frames, two ways.

* :func:`bonnet_top_rows`, from frames of a drive far apart in time (labelled frames):
  the road moves under the camera and its pixels change, the bonnet (and a dash-cam's
  burnt-in clock) stays. Per column, the bonnet is the run of rows from the bottom whose
  grey level varies less than ``max_std`` over the frames. Smooth asphalt in frames a
  second apart can look as still, so a run counts only where it is plausible for a
  bonnet: at most :data:`MAX_SHARE` of the frame high, in one span of columns that holds
  the centre column.
* :func:`rows_from_line_ends`, from the lane lines' segments of each frame
  (``lanetorch calibrate-road``, whose frames may be consecutive video frames): the rows
  below which no lane line is ever seen.

The lane pipeline must not look for paint on the bonnet, and the bird's-eye view starts
above it.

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
# a bonnet covering more of the frame's height than this is not looked for
MAX_SHARE = 0.2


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
    run = np.where(moving.any(axis=0), moving.argmax(axis=0), h)
    run[run > MAX_SHARE * h] = 0
    # one span of columns, through the centre: the bonnet's own outline
    centre = w // 2
    if run[centre] == 0:
        return none
    zero = np.flatnonzero(run == 0)
    left = zero[zero < centre].max() + 1 if (zero < centre).any() else 0
    right = zero[zero > centre].min() if (zero > centre).any() else w
    out = none.copy()
    out[left:right] = h - run[left:right]
    return out


# line ends within this share of the frame's sides leave the frame, not end on a bonnet
SIDE_SHARE = 0.03
# ends within this share of the bottom row are the line detector's border, not a bonnet
TOLERANCE_SHARE = 0.015
MAX_LINE_END_SHARE = 0.35
MIN_FRAMES = 3


def rows_from_line_ends(segments_per_frame, image_size: tuple[int, int]) -> int:
    """Rows of bonnet at the bottom of frames of ``image_size`` (W, H): lane lines run
    down to the bottom of the frame unless something hides them, and a bonnet hides them
    at the same row in every frame. ``segments_per_frame``: per frame, the (N, 4) segments
    ``x0, y0, x1, y1`` of its lane lines (or None). The road ends where the lines end
    lowest, in the frames where they reach lowest (the 90th percentile over frames: a gap
    between dashes or a car ahead ends a line early in some); 0 with fewer than
    :data:`MIN_FRAMES` frames with lines.

    Example:
        >>> seg = np.array([[100.0, 250.0, 180.0, 150.0], [300.0, 250.0, 220.0, 150.0]])
        >>> rows_from_line_ends([seg] * 4, (400, 300))   # both end 49 rows above the bottom
        49
    """
    w, h = image_size
    lowest = []
    for s in segments_per_frame:
        if s is None or len(s) == 0:
            continue
        ends = np.r_[s[:, :2], s[:, 2:]]
        inside = (ends[:, 0] > SIDE_SHARE * w) & (ends[:, 0] < (1 - SIDE_SHARE) * w)
        if inside.any():
            lowest.append(float(ends[inside, 1].max()))
    if len(lowest) < MIN_FRAMES:
        return 0
    rows = int(round(h - 1 - np.percentile(lowest, 90)))
    if rows <= TOLERANCE_SHARE * h or rows > MAX_LINE_END_SHARE * h:
        return 0
    return rows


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
