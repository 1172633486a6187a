"""The bonnet at the bottom of the frames: the rows below which no lane line is ever seen.

Lane lines run down to the bottom of the frame unless something hides them; a bonnet (or
a dashboard mount) hides them at the same row in every frame. So the road ends where the
lowest ends of the lines that meet in the vanishing point end, in the frames where they
reach lowest (the 90th percentile over frames: a gap between dashes or a car ahead ends
a line early in some). Line ends within 3 % of the frame's sides do not count: a line
leaving the frame sideways ends there, not on the bonnet. Rows within
:data:`TOLERANCE_SHARE` of the bottom are the line detector's border, not a bonnet.
"""

from __future__ import annotations

import numpy as np

MAX_HOOD_SHARE = 0.35    # a bonnet covering more of the frame is not looked for
TOLERANCE_SHARE = 0.015
SIDE_SHARE = 0.03
MIN_FRAMES = 3


def hood_rows_px(evidence, image_size: tuple[int, int]) -> int:
    """Rows of bonnet at the bottom of frames of ``image_size`` (W, H), from the
    :class:`training.road_calibration.evidence.FrameEvidence` of the frames (with their
    segments kept); 0 when fewer than :data:`MIN_FRAMES` frames have lines.

    Example:
        >>> from types import SimpleNamespace as Ev
        >>> seg = np.array([[100.0, 250.0, 180.0, 150.0], [300.0, 250.0, 220.0, 150.0]])
        >>> ev = [Ev(segments=seg, inliers=np.array([True, True]))] * 4
        >>> hood_rows_px(ev, (400, 300))       # both lines end 49 rows above the bottom
        49
    """
    w, h = image_size
    lowest = []
    for e in evidence:
        if e.segments is None or e.inliers is None or not e.inliers.any():
            continue
        s = e.segments[e.inliers]
        ends = np.r_[s[:, :2], s[:, 2:]]
        inside = (ends[:, 0] > SIDE_SHARE * w) & (ends[:, 0] < (1 - SIDE_SHARE) * w)
        if inside.any():
            lowest.append(float(ends[inside, 1].max()))
    if len(lowest) < MIN_FRAMES:
        return 0
    rows = int(round(h - 1 - np.percentile(lowest, 90)))
    if rows <= TOLERANCE_SHARE * h or rows > MAX_HOOD_SHARE * h:
        return 0
    return rows
