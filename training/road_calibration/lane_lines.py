"""Per-frame evidence of the ego lane's two lines (from the head's confident detections or
from labels): their tangents in the image, where they meet and how far apart their
slopes are.

Each lane's points are fitted with a parabola ``u(v)`` over the rows of the bird's-eye
view (the near part, where lens distortion and the road's slope matter least), and its
tangent ``u = a v + b`` taken at the middle row both lanes cover; the two tangents meet
in the frame's vanishing point (on a bend, of the road's direction at that distance),
and ``a_right - a_left`` is the lane's width over the camera's height
(:mod:`lanetorch.geometry.vanishing`).
Each frame has its own width: a kerb or a painted edge line may bound the lane, and the
median over frames is what the lane width sets; the horizon, likewise, is each frame's
own and then the median (:func:`training.road_calibration.evidence.consensus`). So a
frame whose lane is 4.5 m wide does not tilt the camera, as one loss over all frames with
one width would (:func:`training.losses.geometry_loss` on the shared KITTI frames' head
detections: the horizon 4 px above what their lines meet in).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_POINTS = 4
# a pair of lines this near parallel in the image meets too far away to tell a horizon
MIN_SLOPE_DIFF = 0.05


@dataclass
class LinePair:
    """One frame's ego lines ``u = a v + b`` (left, right) and their crossing ``(u, v)``."""
    index: int
    left: tuple[float, float]
    right: tuple[float, float]
    u: float
    v: float

    @property
    def width_over_height(self) -> float:
        return self.right[0] - self.left[0]


def _points(pts: np.ndarray, rows: tuple[float, float] | None) -> np.ndarray | None:
    p = np.asarray(pts, float)
    if rows is not None:
        p = p[(p[:, 1] >= rows[0]) & (p[:, 1] <= rows[1])]
    if len(p) < MIN_POINTS or np.ptp(p[:, 1]) < 5:
        return None
    return p


def _tangent(p: np.ndarray, row: float) -> tuple[float, float]:
    """The tangent ``u = a v + b`` at ``row`` of the parabola ``u(v)`` through ``p``."""
    c2, c1, c0 = np.polyfit(p[:, 1], p[:, 0], 2) if len(p) >= 5 else \
        (0.0, *np.polyfit(p[:, 1], p[:, 0], 1))
    a = 2 * c2 * row + c1
    return float(a), float(c2 * row * row + c1 * row + c0 - a * row)


def line_pair(index: int, left: np.ndarray, right: np.ndarray,
              rows: tuple[float, float] | None = None) -> LinePair | None:
    """The :class:`LinePair` of two image polylines (N, 2) over the image rows ``rows``
    (all when None): their tangents at the middle row both cover (of a parabola through
    each; on a bend the tangents of the two lanes at one row still point at one point of
    the horizon, as chords of the bend do not). None when a lane has too few points or
    the tangents do not meet above the points."""
    pl, pr = _points(left, rows), _points(right, rows)
    if pl is None or pr is None:
        return None
    lo = max(pl[:, 1].min(), pr[:, 1].min())
    hi = min(pl[:, 1].max(), pr[:, 1].max())
    if hi - lo < 5:
        return None
    row = 0.5 * (lo + hi)
    a, b = _tangent(pl, row), _tangent(pr, row)
    if b[0] - a[0] < MIN_SLOPE_DIFF:
        return None
    v = (a[1] - b[1]) / (b[0] - a[0])
    if v >= min(pl[:, 1].min(), pr[:, 1].min()):
        return None
    return LinePair(index, a, b, a[0] * v + a[1], float(v))


def as_points(pairs: list[LinePair]) -> list[tuple[int, float, float, float]]:
    """The pairs as :func:`training.road_calibration.evidence.consensus` points."""
    return [(p.index, p.u, p.v, p.width_over_height) for p in pairs]
