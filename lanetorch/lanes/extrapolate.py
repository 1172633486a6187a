"""How a lane continues beyond the rows its pixels were seen on.

A lane's fit ``x = a y^2 + b y + c`` is a parabola through the bird's-eye rows its pixels
cover. Outside them, the parabola's bend is extrapolated: small errors in ``a`` grow with
the square of the distance, and below the bird's-eye view's bottom row (where the image
rows nearest the car lie; no pixel is ever seen there) a parabola fitted to the far road
bends the near lane off sideways. A road is smooth: over the few metres beyond what was
seen it goes on in the direction it had there. So the lane is reported as its curve over
its support rows, and as the curve's tangent at the end of that support beyond it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:   # the tracker measures its lanes with this module
    from lanetorch.lanes.line_fit import LineFit
    from lanetorch.lanes.tracker import TrackResult


def lane_x_px(coeffs: np.ndarray, ys_px: np.ndarray,
              support_rows_px: tuple[float, float]) -> np.ndarray:
    """Bird's-eye x (px) of a lane at rows ``ys_px`` (any shape, may lie outside the
    view): the fitted curve on the rows ``support_rows_px = (first, last)`` (its support,
    :func:`support_rows`), its tangent at ``first`` above them and at ``last`` below.

    Example:
        >>> lane_x_px(np.array([0.01, 0.0, 50.0]), np.array([0.0, 10.0, 20.0, 30.0]),
        ...           (10.0, 20.0))
        array([49., 51., 54., 58.])

    (the parabola itself: 50 and 59 at rows 0 and 30)
    """
    ys = np.asarray(ys_px, dtype=np.float64)
    coeffs = np.asarray(coeffs, dtype=np.float64)
    slope = np.polyder(coeffs)
    first, last = support_rows_px
    x = np.polyval(coeffs, ys)
    for end, beyond in ((first, ys < first), (last, ys > last)):
        if np.any(beyond):
            x[beyond] = np.polyval(coeffs, end) + np.polyval(slope, end) * (ys[beyond] - end)
    return x


def seen_rows(fit: LineFit | None) -> tuple[tuple[float, float] | None, ...]:
    """Per lane (left, right) of one frame's fit the bird's-eye rows ``(first, last)`` its
    curve rests on: the rows its own pixels cover, also when the two lanes are fitted
    together (``line_fit.joint_fit``: their width may change along the road, so a lane's
    end is not pinned by the other's pixels); a lane put at the lane width from the other
    (no pixels) rests on the other's; None where neither has pixels."""
    if fit is None:
        return None, None
    own = [None if line is None or line.n_pixels == 0 else
           (float(line.ys.min()), float(line.ys.max())) for line in (fit.left, fit.right)]
    seen = [r for r in own if r is not None]
    return tuple(r if r is not None else (seen[0] if seen else None) for r in own)


def merge_rows(rows) -> tuple[float, float] | None:
    """The span of several ``(first, last)`` row ranges (None ones left out); None if
    none is given."""
    rows = [r for r in rows if r is not None]
    if not rows:
        return None
    return min(r[0] for r in rows), max(r[1] for r in rows)


def support_rows(result: TrackResult, bev_height_px: int
                 ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Per lane (left, right) the bird's-eye rows ``(first, last)`` its reported curve
    rests on: those the tracker kept for it (``result.support_rows_px``: in a sequence the
    curve is the average of the last fits, and rests on the rows all of them saw), else,
    for this frame's own fit (``fitted``), :func:`seen_rows`; the whole view,
    ``(0, H - 1)``, where nothing says."""
    view = (0.0, bev_height_px - 1.0)
    if result.support_rows_px is not None:
        rows = result.support_rows_px
    elif result.status == "fitted":
        rows = seen_rows(result.fit)
    else:
        rows = (None, None)
    return tuple(r if r is not None else view for r in rows)
