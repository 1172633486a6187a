"""The car's heading against the road, from the lane pixels of one bird's-eye frame, and
the shear that turns the road's lines upright (a lane change, a car parked at an angle).

The sliding windows start from a histogram of the columns and climb nearly straight up:
when the car points 20 degrees off the road, as in a lane change, the lines cross the
bird's-eye view diagonally, the histogram has no peaks and the windows lose the lines. A
road's lines are parallel, so one shear of the view ``x' = x - s (y - y_car)`` makes them
all upright at once; ``y_car`` is the car's row (below the view: the camera's distance to
the view's bottom row, in rows), so a line keeps its column at the car and the pair of
lanes nearest the centre column is the lane the car is on, not the one it points at.

The shear is the one whose column histogram is sharpest (sum of squared counts, the
projection-profile measure of document deskewing): upright lines pile their pixels into
few columns, slanted ones spread them.

Why hand-written: Kornia and OpenCV have no skew estimate (OpenCV's Hough transform finds
single lines, not the one direction that many short dashes, kerbs and rails share).

Example:
    >>> import numpy as np, cv2
    >>> bev = np.zeros((400, 300), np.uint8)
    >>> for x0 in (60, 180):   # two lines at 20 degrees, 1 px = 0.05 m both ways
    ...     _ = cv2.line(bev, (x0, 399), (x0 + int(399 * np.tan(0.35)), 0), 1, 3)
    >>> ys, xs = np.nonzero(bev)
    >>> s = heading_shear(ys, xs, (0.05, 0.05), car_row_px=400.0, max_heading_rad=0.6)
    >>> round(float(np.degrees(np.arctan(s))))   # dx/dy < 0: leaning right going up
    -20
"""

from __future__ import annotations

import cv2
import numpy as np

from lanetorch.lanes.line_fit import LaneLine, LineFit

# headings tried, in steps of this many radians (about 1 degree: a lane at 30 m moves by
# half a metre), first every COARSE_STEPS of them, then the steps around the best
HEADING_STEP_RAD = 0.0175
COARSE_STEPS = 3
# columns of the histogram the sharpness is measured on, in metres: a marking's width
BIN_M = 0.12
# a heading is taken only if it makes the histogram this much sharper than the unsheared
# view's: the lines lean, it is not the texture of the road
MIN_GAIN = 1.1


def _sharpness(x: np.ndarray, dy: np.ndarray, shear: float, bin_px: float) -> float:
    cols = np.floor((x - shear * dy) / bin_px)
    counts = np.bincount((cols - cols.min()).astype(np.int64)).astype(np.float64)
    return float(counts @ counts)


def heading_shear(ys: np.ndarray, xs: np.ndarray, metres_per_pixel: tuple[float, float],
                  car_row_px: float, max_heading_rad: float,
                  min_gain: float = MIN_GAIN) -> float:
    """The shear ``s`` (bird's-eye columns per row) that makes the lane pixels ``(ys, xs)``
    (bird's-eye pixels) most upright, for headings up to ``max_heading_rad`` either way
    (in steps of :data:`HEADING_STEP_RAD`); 0 if none makes the column histogram more
    than ``min_gain`` times as sharp as the unsheared one (or there are no pixels)."""
    if len(xs) == 0 or max_heading_rad <= 0:
        return 0.0
    mx, my = metres_per_pixel
    steps = int(max_heading_rad / HEADING_STEP_RAD)
    bin_px = max(1.0, BIN_M / mx)
    x = xs.astype(np.float64)
    dy = ys.astype(np.float64) - car_row_px
    shear = lambda k: float(np.tan(k * HEADING_STEP_RAD) * my / mx)  # noqa: E731
    sharp = {0: _sharpness(x, dy, 0.0, bin_px)}
    for k in range(-steps, steps + 1, COARSE_STEPS):
        sharp.setdefault(k, _sharpness(x, dy, shear(k), bin_px))
    coarse = max(sharp, key=sharp.get)
    for k in range(max(-steps, coarse - COARSE_STEPS + 1),
                   min(steps, coarse + COARSE_STEPS - 1) + 1):
        sharp.setdefault(k, _sharpness(x, dy, shear(k), bin_px))
    best = max(sharp, key=sharp.get)
    if best == 0 or sharp[best] <= min_gain * sharp[0]:
        return 0.0
    return shear(best)


def shear_view(binary: np.ndarray, shear: float, car_row_px: float) -> np.ndarray:
    """(Hb, Wb) uint8 ``binary`` sheared by ``x' = x - shear (y - car_row_px)`` (nearest
    pixel; what leaves the view is dropped)."""
    h, w = binary.shape
    m = np.array([[1.0, -shear, shear * car_row_px], [0.0, 1.0, 0.0]])
    return cv2.warpAffine(binary, m, (w, h), flags=cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def unshear_fit(fit: LineFit, shear: float, car_row_px: float, width_px: int) -> LineFit:
    """A :class:`LineFit` of the sheared view (:func:`shear_view`) in the unsheared view's
    pixels: ``x = x' + shear (y - car_row_px)``, still a parabola in ``y``; the lane pixels
    go back to their columns (within the view's ``width_px``), the windows stay in the
    sheared view (``LineFit.shear``)."""
    def back(line: LaneLine | None) -> LaneLine | None:
        if line is None:
            return None
        a, b, c = line.coeffs
        xs = np.round(line.xs + shear * (line.ys - car_row_px)).astype(line.xs.dtype)
        inside = (xs >= 0) & (xs < width_px)
        return LaneLine(np.array([a, b + shear, c - shear * car_row_px]), xs[inside],
                        line.ys[inside])

    return LineFit(back(fit.left), back(fit.right), fit.windows, f"heading-{fit.method}",
                   shear, car_row_px)
