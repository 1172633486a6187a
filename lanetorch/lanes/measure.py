"""Curvature radius and lateral offset in metres from bird's-eye fits."""

from __future__ import annotations

import numpy as np

from lanetorch.lanes.extrapolate import lane_x_px


def coeffs_in_metres(coeffs: np.ndarray, metres_per_pixel: tuple[float, float]) -> np.ndarray:
    """``x = a y^2 + b y + c`` in pixels -> the same curve with x and y in metres."""
    mx, my = metres_per_pixel
    a, b, c = coeffs
    return np.array([a * mx / my**2, b * mx / my, c * mx])


def curvature_radius_m(coeffs: np.ndarray, y_px: float,
                       metres_per_pixel: tuple[float, float]) -> float:
    """Radius of curvature (m) of a pixel fit at bird's-eye row ``y_px``; inf if straight."""
    a, b, _ = coeffs_in_metres(coeffs, metres_per_pixel)
    y_m = y_px * metres_per_pixel[1]
    if abs(a) < 1e-12:
        return float("inf")
    return float((1 + (2 * a * y_m + b) ** 2) ** 1.5 / abs(2 * a))


def lane_width_m(left: np.ndarray, right: np.ndarray, ys_px: np.ndarray,
                 mx: float) -> np.ndarray:
    """Lateral distance (m) between two pixel fits at the given rows."""
    return (np.polyval(right, ys_px) - np.polyval(left, ys_px)) * mx


def offset_m(left: np.ndarray, right: np.ndarray, bev_size: tuple[int, int], mx: float,
             support_rows_px: tuple[tuple[float, float], ...] | None = None) -> float:
    """Vehicle offset from the lane centre at the bottom row; positive: right of centre.

    The camera is at the middle column of the bird's-eye view. With ``support_rows_px``
    (per lane, :func:`lanetorch.lanes.extrapolate.support_rows`) a lane not seen down to
    the bottom row is taken there along its tangent, as ``lanes.jsonl`` reports it.
    """
    w, h = bev_size
    if support_rows_px is None:
        centre = 0.5 * (np.polyval(left, h) + np.polyval(right, h))
    else:
        centre = 0.5 * sum(float(lane_x_px(c, np.array([float(h)]), r)[0])
                           for c, r in zip((left, right), support_rows_px, strict=True))
    return float((w / 2.0 - centre) * mx)


def seen_range_m(ys_px: np.ndarray, bev_height_px: int, metres_per_row: float,
                 z_near_m: float = 0.0) -> tuple[float, float] | None:
    """(nearest, farthest) distance ahead (m) of the bird's-eye rows ``ys_px`` a lane's
    pixels lie on: where it was seen, beyond which its curve is extrapolated. Distances
    are from the camera when ``z_near_m`` (the view's bottom row's distance) is known,
    else from the view's bottom edge; None without pixels.

    Example:
        >>> seen_range_m(np.array([100, 250, 399]), 400, 0.1, z_near_m=6.0)
        (6.05, 35.95)
    """
    if len(ys_px) == 0:
        return None
    ys = np.asarray(ys_px, dtype=np.float64)
    # a pixel row's centre: the bottom row (h - 1) lies half a row beyond the near edge
    near = z_near_m + (bev_height_px - ys.max() - 0.5) * metres_per_row
    far = z_near_m + (bev_height_px - ys.min() - 0.5) * metres_per_row
    return round(float(near), 2), round(float(far), 2)
