"""The classic lane head on a binary bird's-eye image: histogram of the bottom half for
the two lane bases, sliding windows, a 2nd-order fit ``x = a*y**2 + b*y + c`` per lane,
and a look-ahead search around a previous fit. Coordinates are bird's-eye pixels.

Example:
    >>> import numpy as np, cv2
    >>> from lanetorch.checkpoint import LineFitParams
    >>> bev = np.zeros((600, 400), np.uint8)
    >>> _ = cv2.line(bev, (100, 0), (100, 599), 1, 8); _ = cv2.line(bev, (300, 0), (300, 599), 1, 8)
    >>> fit = sliding_window_fit(bev, LineFitParams())
    >>> [round(float(np.polyval(l.coeffs, 300))) for l in (fit.left, fit.right)]
    [100, 300]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from lanetorch.checkpoint import LineFitParams


@dataclass
class LaneLine:
    """One fitted lane: ``coeffs`` ``[a, b, c]`` of x(y) and the pixels it was fitted to."""
    coeffs: np.ndarray
    xs: np.ndarray
    ys: np.ndarray

    @property
    def n_pixels(self) -> int:
        return len(self.xs)


@dataclass
class LineFit:
    left: LaneLine | None
    right: LaneLine | None
    windows: list[tuple[int, int, int, int]] = field(default_factory=list)  # x0, y0, x1, y1
    method: str = "windows"
    # the windows lie in the view sheared by x' = x - shear (y - shear_row_px) (a search
    # along the car's heading, lanetorch.lanes.heading); the lanes are in the view's pixels
    shear: float = 0.0
    shear_row_px: float = 0.0


def scaled_params(params: LineFitParams, bev_size: tuple[int, int]) -> tuple[float, int, float]:
    """(margin_px, minpix, lookahead_margin_px) scaled from the reference bird's-eye size:
    margins with the width, the pixel count with the window area."""
    w, h = bev_size
    rw, rh = params.reference_bev_size
    sx = w / rw
    minpix = max(1, int(round(params.minpix * sx * (h / rh))))
    return params.margin_px * sx, minpix, params.lookahead_margin_px * sx


def lane_pixels(binary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ys, xs) of the non-zero pixels of a (H, W) image, row by row (as ``nonzero()``)."""
    if binary.dtype != np.uint8 or not binary.flags.c_contiguous:
        binary = np.ascontiguousarray(binary != 0, dtype=np.uint8)
    # cv2.findNonZero is ~20x faster than ndarray.nonzero on a sparse uint8 image
    pts = cv2.findNonZero(binary)
    if pts is None:
        empty = np.empty(0, np.int32)
        return empty, empty
    pts = pts.reshape(-1, 2)
    return np.ascontiguousarray(pts[:, 1]), np.ascontiguousarray(pts[:, 0])


def row_weights(bev_height_px: int, metres_per_row: float, z_near_m: float,
                power: float) -> np.ndarray | None:
    """(Hb,) weight of each bird's-eye row in the lane fits, ``(z_near / Z) ** power`` at
    the row's distance ``Z`` (m; the bottom row is ``z_near``); None for ``power`` 0 or
    an unknown ``z_near`` (every pixel alike).

    Example:
        >>> w = row_weights(400, 0.05, 5.0, 2.0)
        >>> round(float(w[-1]), 3), round(float(w[0]), 3)   # at 5 m and at 25 m
        (0.99, 0.04)
    """
    if power <= 0 or not z_near_m or z_near_m <= 0:
        return None
    z = z_near_m + (bev_height_px - np.arange(bev_height_px) - 0.5) * metres_per_row
    return (z_near_m / z) ** power


def polyfit2(ys: np.ndarray, xs: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``np.polyfit(ys, xs, 2)`` (least squares ``x = a y^2 + b y + c``, each pixel's squared
    residual times ``weights`` when given) from the 3x3 normal equations in centred, scaled
    rows: the same fit, a fraction of the time (polyfit builds a Vandermonde matrix and an
    SVD for three unknowns)."""
    y = ys.astype(np.float64)
    x = xs.astype(np.float64)
    m = y.mean()
    s = y.std() or 1.0
    t = (y - m) / s
    t2 = t * t
    if weights is None:
        n = float(len(t))
        st, st2, st3, st4 = t.sum(), t2.sum(), (t2 * t).sum(), (t2 * t2).sum()
        rhs = np.array([(t2 * x).sum(), (t * x).sum(), x.sum()])
    else:
        wt = weights.astype(np.float64)
        n = float(wt.sum())
        st, st2, st3, st4 = (wt * t).sum(), (wt * t2).sum(), (wt * t2 * t).sum(), \
            (wt * t2 * t2).sum()
        rhs = np.array([(wt * t2 * x).sum(), (wt * t * x).sum(), (wt * x).sum()])
    A = np.array([[st4, st3, st2], [st3, st2, st], [st2, st, n]])
    p2, p1, p0 = np.linalg.solve(A, rhs)
    # back from t = (y - m) / s to y
    a = p2 / (s * s)
    b = p1 / s - 2.0 * p2 * m / (s * s)
    c = p2 * m * m / (s * s) - p1 * m / s + p0
    return np.array([a, b, c])


def _fit(xs: np.ndarray, ys: np.ndarray, min_pixels: int,
         outlier_px: float = 0.0, weights: np.ndarray | None = None) -> LaneLine | None:
    """Parabola x(y) through the pixels; with ``outlier_px`` > 0 it is fitted again
    without the pixels further than that from the first fit (a car's edge or a shadow
    inside a window would otherwise bend the curve). ``weights``: per bird's-eye row
    (:func:`row_weights`), or None."""
    # a parabola needs rows spread over the image, not just many pixels in one blob
    if len(xs) < min_pixels or np.ptp(ys) < 10:
        return None
    try:
        coeffs = polyfit2(ys, xs, None if weights is None else weights[ys])
        if outlier_px > 0:
            keep = np.abs(np.polyval(coeffs, ys) - xs) <= outlier_px
            if keep.sum() >= min_pixels and np.ptp(ys[keep]) >= 10 and not keep.all():
                xs, ys = xs[keep], ys[keep]
                coeffs = polyfit2(ys, xs, None if weights is None else weights[ys])
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(coeffs)):
        return None
    return LaneLine(coeffs, xs, ys)


def joint_fit(left: LaneLine, right: LaneLine, outlier_px: float = 0.0,
              slope_limit: float = 0.0, bin_px: float = 3.0,
              vote: bool = True,
              weights: np.ndarray | None = None,
              strong: int | None = None) -> tuple[LaneLine, LaneLine | None]:
    """Both lanes fitted at once as parallel curves: one shape ``a y**2 + b y``, an offset
    each and a width that may change linearly with ``y`` by up to ``slope_limit`` px per
    row (a pitch error makes it so): ``x_l = a y^2 + b y + c``, ``x_r = x_l + w0 + w1 y``.

    Robust to pixels of something else in the windows (a car beside a dashed line): the
    lane with more pixels is fitted alone first (twice, the second time without the
    pixels further than ``outlier_px``); its shape then votes for the other lane's offset
    and width slope, each of the weaker lane's pixels voting for the offset it implies on
    a grid of slopes (bins of ``bin_px``); the best-supported (slope, offset) keeps the
    pixels within ``outlier_px`` of it, and all kept pixels are fitted jointly. Returns
    the two lanes, left first; the weaker is None if fewer than 3 of its pixels agree.
    The lanes come in fitted (:func:`_fit`: their pixels are the first fit's inliers).
    ``vote=False`` (a look-ahead, whose pixels lie near the last fit already) takes the
    weaker lane's offset and slope from a least-squares line instead of the vote.
    ``weights`` (per bird's-eye row, :func:`row_weights`) weigh the joint least squares.
    ``strong``: which lane (0 left, 1 right) leads, when the caller knows (default: the
    one with more pixels)."""
    sides = [left, right]
    if strong is None:
        strong = 0 if len(left.xs) >= len(right.xs) else 1
    weak = 1 - strong
    s_line = sides[strong]
    a, b, _ = s_line.coeffs
    wx = sides[weak].xs.astype(np.float64)
    wy = sides[weak].ys.astype(np.float64)
    base = wx - (a * wy * wy + b * wy)
    tol = outlier_px if outlier_px > 0 else 2.0 * bin_px
    best = (-1, 0.0, 0.0)
    if vote:
        slopes = np.linspace(-slope_limit, slope_limit, 9) if slope_limit > 0 \
            else np.zeros(1)
    else:
        slopes = []
        w1 = float(np.clip(np.polyfit(wy, base, 1)[0], -slope_limit, slope_limit)) \
            if slope_limit > 0 and np.ptp(wy) > 0 else 0.0
        best = (0, float(np.median(base - w1 * wy)), w1)
    for w1 in slopes:
        r = base - w1 * wy
        lo = float(r.min())
        counts = np.bincount(((r - lo) / bin_px).astype(np.int64))
        # votes of a bin and its neighbours: an offset between two bins is not split
        smooth = np.convolve(counts, np.ones(3), mode="same")
        k = int(np.argmax(smooth))
        if smooth[k] > best[0]:
            near = np.abs(r - (lo + (k + 0.5) * bin_px)) <= tol
            best = (int(smooth[k]), float(np.median(r[near])) if near.any() else 0.0, w1)
    _, offset, w1 = best
    keep_w = np.abs(base - w1 * wy - offset) <= tol
    keep_s = np.abs(np.polyval(s_line.coeffs, sides[strong].ys) - sides[strong].xs) \
        <= (outlier_px if outlier_px > 0 else np.inf)
    if keep_w.sum() < 3 or np.ptp(wy[keep_w]) < 10:
        out = [None, None]
        out[strong] = s_line
        return out[0], out[1]
    keeps = [None, None]
    keeps[strong], keeps[weak] = keep_s, keep_w
    xs = np.concatenate([left.xs[keeps[0]], right.xs[keeps[1]]]).astype(np.float64)
    ys = np.concatenate([left.ys[keeps[0]], right.ys[keeps[1]]]).astype(np.float64)
    is_right = np.r_[np.zeros(int(keeps[0].sum())), np.ones(int(keeps[1].sum()))]
    cols = [ys * ys, ys, np.ones_like(ys), is_right]
    if slope_limit > 0:
        cols.append(is_right * ys)
    design = np.stack(cols, axis=1)
    if weights is not None:
        root = np.sqrt(weights[ys.astype(np.int64)])
        design, xs = design * root[:, None], xs * root
    theta, *_ = np.linalg.lstsq(design, xs, rcond=None)
    a, b, c, w0 = theta[:4]
    w1 = float(np.clip(theta[4], -slope_limit, slope_limit)) if slope_limit > 0 else 0.0
    return (LaneLine(np.array([a, b, c]), left.xs[keeps[0]], left.ys[keeps[0]]),
            LaneLine(np.array([a, b + w1, c + w0]), right.xs[keeps[1]], right.ys[keeps[1]]))


def _nearest_peaks(hist: np.ndarray, centre: int, side: int, min_share: float,
                   count: int = 1, min_gap: int = 1, clear: int = 0) -> list[int]:
    """Columns of up to ``count`` local maxima on one side of ``centre`` (-1 left, +1
    right) that reach ``min_share`` of that side's highest peak, nearest the centre first
    and at least ``min_gap`` columns apart (a plateau is one peak), not within ``clear``
    columns of the centre; [] if the side is empty."""
    part = hist[:centre][::-1] if side < 0 else hist[centre:]
    if len(part) <= clear or part[clear:].max() <= 0:
        return []
    # peaks are found on the whole side and those within ``clear`` dropped after: zeroing
    # the cleared columns first would leave the cut tail of a peak inside them as a peak
    floor = min_share * part[clear:].max()
    left = np.concatenate([[-1.0], part[:-1]])
    right = np.concatenate([part[1:], [-1.0]])
    peaks = np.flatnonzero((part >= floor) & (part >= left) & (part >= right))
    peaks = peaks[peaks >= clear]
    out: list[int] = []
    for i in peaks.tolist():
        if out and i - out[-1] < min_gap:
            continue
        out.append(i)
        if len(out) == count:
            break
    return [centre - 1 - i if side < 0 else centre + i for i in out]


def base_candidates(binary: np.ndarray, smooth_px: int = 9, min_share: float = 1.0,
                    count: int = 1, min_gap: int = 1,
                    clear: int = 0) -> tuple[list[int], list[int]]:
    """Candidate starting columns of the left and right ego lanes, nearest the centre
    first, from the column histogram of the bottom half (see :func:`lane_bases`); peaks
    within ``clear`` columns of the centre (the arrows painted in the middle of the lane
    the car drives on) are not lane lines."""
    h, w = binary.shape
    mid = w // 2
    kernel = np.ones(max(1, smooth_px)) / max(1, smooth_px)
    sides = []
    for side in (-1, 1):
        found: list[int] = []
        for rows in (binary[h // 2:], binary):
            hist = np.convolve(rows.sum(axis=0, dtype=np.float64), kernel, mode="same")
            found = _nearest_peaks(hist, mid, side, min_share, count, min_gap, clear)
            if found:
                break
        sides.append(found or [mid // 2 if side < 0 else mid + mid // 2])
    return sides[0], sides[1]


def lane_bases(binary: np.ndarray, smooth_px: int = 9,
               min_share: float = 1.0) -> tuple[int, int]:
    """Starting columns of the two ego lanes from the column histogram of the bottom half.

    The assignment takes the highest peak of each half; here each side takes the peak
    nearest the centre among those at least ``min_share`` of the side's highest, so a
    dashed ego lane is not passed over for a solid line one lane further out. A side with
    nothing in the bottom half uses the whole height (dashes may all lie further up).
    """
    left, right = base_candidates(binary, smooth_px, min_share)
    return left[0], right[0]


def sliding_window_fit(binary: np.ndarray, params: LineFitParams,
                       min_separation_px: float = 0.0,
                       bases: tuple[int, int] | None = None,
                       pixels: tuple[np.ndarray, np.ndarray] | None = None,
                       width_slope_px: float = 0.0,
                       weights: np.ndarray | None = None) -> LineFit:
    """Search a fresh pair of lanes in a (Hb, Wb) 0/1 image with sliding windows.

    ``min_separation_px``: a window whose pixels would bring its lane closer than this to
    the other lane is skipped (its pixels belong to the other lane), so on a curve or
    beside a dashed line the two searches cannot slide onto the same marking.
    ``bases``: the starting columns (default: :func:`lane_bases`); ``pixels``: the
    image's :func:`lane_pixels`, when the caller has them already; ``width_slope_px``:
    how fast (px per row) the width may change in a joint fit (:func:`joint_fit`);
    ``weights``: per bird's-eye row in the fits (:func:`row_weights`), or None.
    """
    h, w = binary.shape
    margin, minpix, _ = scaled_params(params, (w, h))
    outlier = params.outlier_px * w / params.reference_bev_size[0]
    ys, xs = pixels if pixels is not None else lane_pixels(binary)  # sorted by row
    if bases is None:
        bases = lane_bases(binary, min_share=params.base_peak_share)
    win_h = h / params.n_windows
    # how far the two windows of a row may move apart: the width change a pitch error
    # allows over a window's height, and a tenth of the margin for the pixels' scatter
    agree_px = width_slope_px * win_h + 0.1 * margin
    found: list[list[np.ndarray]] = [[], []]
    windows = []
    current = list(bases)
    for i in range(params.n_windows):
        y1 = int(round(h - i * win_h))
        y0 = int(round(h - (i + 1) * win_h))
        r0, r1 = np.searchsorted(ys, (y0, y1))  # the pixels of rows y0 .. y1 - 1
        row_xs = xs[r0:r1]
        moved: list[int | None] = [None, None]
        picked: list[np.ndarray | None] = [None, None]
        for side in (0, 1):
            x0, x1 = int(current[side] - margin), int(current[side] + margin)
            windows.append((x0, y0, x1, y1))
            idx = r0 + np.flatnonzero((row_xs >= x0) & (row_xs < x1))
            picked[side] = idx
            if len(idx) > minpix:
                centre = int(np.mean(xs[idx]))
                gap = current[1] - centre if side == 0 else centre - current[0]
                if gap < min_separation_px:
                    picked[side] = None
                    continue
                moved[side] = centre - current[side]
        if params.joint_fit and i > 0 and None not in moved and \
                abs(moved[0] - moved[1]) > agree_px:
            # lanes are parallel: when the two windows of a row move apart by more than a
            # pitch error explains, the one that moved more is on something else (a car
            # beside a dashed line): it follows the other and its pixels are not the lane's
            odd = 0 if abs(moved[0]) > abs(moved[1]) else 1
            moved[odd], picked[odd] = None, None
        for side in (0, 1):
            if moved[side] is not None:
                current[side] += moved[side]
            if picked[side] is not None:
                found[side].append(picked[side])
        if params.couple_windows:
            # lanes are parallel: a window with too few pixels (a gap between dashes)
            # follows the other lane's window up the curve instead of going straight on
            for side in (0, 1):
                if moved[side] is None and moved[1 - side] is not None:
                    current[side] += moved[1 - side]
    lines = []
    for side in (0, 1):
        idx = np.concatenate(found[side]) if found[side] else np.empty(0, int)
        lines.append(_fit(xs[idx], ys[idx], params.min_lane_pixels, outlier, weights))
    left, right = lines
    if left is not None and right is not None and bases[0] == bases[1]:
        right = None
    if params.joint_fit and left is not None and right is not None:
        left, right = joint_fit(left, right, outlier, width_slope_px, weights=weights)
    return LineFit(left, right, windows, "windows")


def lookahead_fit(binary: np.ndarray, previous: LineFit, params: LineFitParams,
                  width_slope_px: float = 0.0, weights: np.ndarray | None = None) -> LineFit:
    """Fit again using only pixels within the look-ahead margin of the previous fit
    (``width_slope_px``: see :func:`joint_fit`; ``weights``: :func:`row_weights`)."""
    h, w = binary.shape
    _, _, margin = scaled_params(params, (w, h))
    ys, xs = lane_pixels(binary)
    rows = np.arange(h, dtype=np.float64)
    lines = []
    for prev in (previous.left, previous.right):
        if prev is None:
            lines.append(None)
            continue
        centre = np.polyval(prev.coeffs, rows)[ys]  # the previous curve, once per row
        keep = np.abs(xs - centre) < margin
        lines.append(_fit(xs[keep], ys[keep], params.min_lane_pixels,
                          params.outlier_px * w / params.reference_bev_size[0], weights))
    if params.joint_fit and lines[0] is not None and lines[1] is not None:
        lines = list(joint_fit(lines[0], lines[1],
                               params.outlier_px * w / params.reference_bev_size[0],
                               width_slope_px, vote=False, weights=weights))
    return LineFit(lines[0], lines[1], [], "lookahead")
