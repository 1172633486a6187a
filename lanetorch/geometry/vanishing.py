"""Camera-free lane evidence of one frame: straight line segments, the vanishing point they
meet in, and the lateral positions of the lines through it.

On a flat, straight road the lane markings, kerbs and road edges are parallel, so their
images meet in one point, the vanishing point of the road's direction; its row is the
horizon. A line through the vanishing point ``(u0, v0)`` is ``u - u0 = k (v - v0)``, and
for a road line ``X`` metres to the right of the camera (pitch ``p``, yaw ``psi``)

    k = X cos(p) / (h cos(psi))

(``h`` the camera's height), whatever the focal length: the slopes ``k`` of the lines of
a frame are their lateral positions in units of the camera's height. The ego lane's
markings are the lines of slope nearest 0 on each side, and ``w cos(p) / (k_r - k_l)``
is the camera's height for a lane ``w`` metres wide. :mod:`training.road_calibration`
starts a camera from this.

Segments come from OpenCV's line segment detector (LSD, ``cv2.createLineSegmentDetector``)
on the grey image, scaled down to at most ``max_width_px`` columns (speed; the segments
are scaled back).

Example:
    >>> import numpy as np, cv2
    >>> img = np.full((300, 400, 3), 60, np.uint8)   # two painted lines meeting at (200, 100)
    >>> for x in (80, 320):
    ...     _ = cv2.fillPoly(img, [np.array([[x - 4, 299], [x + 4, 299], [200, 100]])],
    ...                      (230, 230, 230))
    >>> seg = line_segments(img)
    >>> vp = vanishing_point(seg, (400, 300), np.random.default_rng(0))
    >>> [round(float(c)) for c in (vp.u, vp.v)], vp.both_sides
    ([200, 101], True)
    >>> [round(k, 2) for k in ego_slopes(seg, vp)]   # the lines' centres: -120/199, +120/199
    [-0.59, 0.58]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# segments this close to horizontal (deg) are not road lines seen ahead (stop lines,
# car bumpers, shadows across the road), this close to vertical are posts and walls
MIN_ANGLE_DEG = 12.0
MAX_ANGLE_DEG = 86.0


def line_segments(bgr: np.ndarray, max_width_px: int = 1000,
                  min_length_frac: float = 0.02) -> np.ndarray:
    """Straight segments (N, 4) ``x0, y0, x1, y1`` (px of ``bgr``) of a BGR (H, W, 3) or
    grey (H, W) uint8 image, at least ``min_length_frac`` of the image diagonal long and
    neither near horizontal nor near vertical."""
    grey = bgr if bgr.ndim == 2 else cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    scale = min(1.0, max_width_px / w)
    if scale < 1.0:
        grey = cv2.resize(grey, (int(round(w * scale)), int(round(h * scale))),
                          interpolation=cv2.INTER_AREA)
    found = cv2.createLineSegmentDetector().detect(grey)[0]
    if found is None:
        return np.zeros((0, 4))
    seg = found.reshape(-1, 4).astype(np.float64) / scale
    d = seg[:, 2:] - seg[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    angle = np.degrees(np.arctan2(np.abs(d[:, 1]), np.abs(d[:, 0])))
    keep = (length >= min_length_frac * math.hypot(w, h)) & (angle > MIN_ANGLE_DEG) & \
        (angle < MAX_ANGLE_DEG)
    return seg[keep]


def _lines(seg: np.ndarray) -> np.ndarray:
    """Homogeneous lines (N, 3) through the segments, normalised so (a, b) is a unit
    normal: ``a u + b v + c`` is the signed distance (px) of a point from the line."""
    p = np.c_[seg[:, :2], np.ones(len(seg))]
    q = np.c_[seg[:, 2:], np.ones(len(seg))]
    lines = np.cross(p, q)
    return lines / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)[:, None]


@dataclass
class VanishingPoint:
    """The point ``(u, v)`` (px) the road's lines meet in, and the segments that agree.

    ``inliers``: (N,) bool over the segments given; ``support_px``: their total length;
    ``left_px`` / ``right_px``: the length of those left of it (slope ``k`` < 0) and right
    of it; ``spread_px``: the length-weighted RMS distance of the inlier lines from it."""
    u: float
    v: float
    inliers: np.ndarray
    support_px: float
    left_px: float
    right_px: float
    spread_px: float

    @property
    def both_sides(self) -> bool:
        """Lines on both sides, each at least a fifth of the other's length."""
        return min(self.left_px, self.right_px) >= 0.2 * max(self.left_px, self.right_px) > 0


# a segment's ends are found to about this many pixels: a short segment's direction is
# known less well than a long one's
END_PX = 1.5
MAX_TOL_DEG = 5.0


def _agreeing(seg: np.ndarray, point: np.ndarray, tol_deg: float) -> np.ndarray:
    """Segments that point at ``point`` within ``tol_deg`` (more for short segments, whose
    ends are known to :data:`END_PX`) and lie below it (the road)."""
    mid = 0.5 * (seg[:, :2] + seg[:, 2:])
    d = seg[:, 2:] - seg[:, :2]
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    d /= length[:, None]
    to = point[None] - mid
    to /= np.maximum(np.hypot(to[:, 0], to[:, 1]), 1e-12)[:, None]
    tol = np.clip(np.degrees(np.arctan(2 * END_PX / length)), tol_deg, MAX_TOL_DEG)
    aligned = np.abs((d * to).sum(1)) > np.cos(np.radians(tol))
    below = np.minimum(seg[:, 1], seg[:, 3]) > point[1]
    return aligned & below


def vanishing_point(seg: np.ndarray, image_size: tuple[int, int],
                    rng: np.random.Generator, iterations: int = 300,
                    tol_deg: float = 1.5) -> VanishingPoint | None:
    """RANSAC vanishing point of segments (N, 4): pairs drawn with probability by length,
    their intersection scored by the length of the segments that point at it from below;
    the best is refined by weighted least squares over its inliers. None with fewer than
    4 segments or no intersection within an image size of the frame."""
    w, h = image_size
    if len(seg) < 4:
        return None
    lines = _lines(seg)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    prob = length / length.sum()
    best: tuple[float, np.ndarray] | None = None
    pairs = rng.choice(len(seg), size=(iterations, 2), p=prob)
    for i, j in pairs:
        if i == j:
            continue
        x = np.cross(lines[i], lines[j])
        if abs(x[2]) < 1e-9:
            continue
        point = x[:2] / x[2]
        if not (-w < point[0] < 2 * w and -h < point[1] < h):
            continue
        score = float(length[_agreeing(seg, point, tol_deg)].sum())
        if best is None or score > best[0]:
            best = (score, point)
    if best is None:
        return None
    point = best[1]
    for _ in range(2):
        inl = _agreeing(seg, point, tol_deg)
        if inl.sum() < 2:
            return None
        wt = length[inl]
        A = lines[inl, :2] * wt[:, None]
        point = np.linalg.lstsq(A, -lines[inl, 2] * wt, rcond=None)[0]
    inl = _agreeing(seg, point, tol_deg)
    if inl.sum() < 2:
        return None
    k = slopes(seg, point)
    resid = lines[inl] @ np.r_[point, 1.0]
    wt = length[inl]
    return VanishingPoint(float(point[0]), float(point[1]), inl, float(wt.sum()),
                          float(length[inl & (k < 0)].sum()), float(length[inl & (k > 0)].sum()),
                          float(np.sqrt(np.average(resid ** 2, weights=wt))))


def slopes(seg: np.ndarray, point) -> np.ndarray:
    """Slopes ``k = (u - u0) / (v - v0)`` (N,) of the lines from ``point`` (u0, v0)
    through the segments' midpoints: lateral positions over the camera's height (see the
    module docstring); negative left of the camera."""
    mid = 0.5 * (seg[:, :2] + seg[:, 2:])
    dv = mid[:, 1] - point[1]
    return (mid[:, 0] - point[0]) / np.where(np.abs(dv) < 1e-9, 1e-9, dv)


def ego_slopes(seg: np.ndarray, vp: VanishingPoint, bin_k: float = 0.05,
               min_share: float = 0.15, max_k: float = 4.0) -> tuple[float | None, float | None]:
    """Slopes ``(k_left, k_right)`` of the ego lane's two lines: of the peaks of the
    inlier segments' slope histogram (each segment weighted by the rows it spans, so near
    and far paint count alike) that reach ``min_share`` of the highest, the one nearest 0
    on each side; refined to the weighted mean slope within three bins. The two edges of a
    painted line (0.15 m wide: about 0.1 apart in ``k``) fall in one peak, whose mean is
    the line's centre. None for a side without."""
    s = seg[vp.inliers]
    if len(s) == 0:
        return None, None
    k = slopes(s, (vp.u, vp.v))
    rows = np.abs(s[:, 3] - s[:, 1])
    edges = np.arange(-max_k, max_k + bin_k / 2, bin_k)
    hist, _ = np.histogram(k, edges, weights=rows)
    # smoothed over 0.1 either way, so both edges of a painted line are one peak
    hist = np.convolve(hist, np.array([1.0, 2.0, 3.0, 2.0, 1.0]) / 9.0, mode="same")
    centres = 0.5 * (edges[:-1] + edges[1:])
    out: list[float | None] = []
    for side in (-1.0, 1.0):
        part = np.where(centres * side > 0, hist, 0.0)
        if part.max() <= 0:
            out.append(None)
            continue
        left = np.r_[-1.0, part[:-1]]
        right = np.r_[part[1:], -1.0]
        peaks = np.flatnonzero((part >= min_share * part.max()) & (part >= left) &
                               (part >= right) & (part > 0))
        i = int(peaks[np.argmin(np.abs(centres[peaks]))])
        near = np.abs(k - centres[i]) <= 3 * bin_k
        out.append(float(np.average(k[near], weights=rows[near])) if rows[near].sum() > 0
                   else float(centres[i]))
    return out[0], out[1]
