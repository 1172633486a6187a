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


def _fit(xs: np.ndarray, ys: np.ndarray, min_pixels: int) -> LaneLine | None:
    # a parabola needs rows spread over the image, not just many pixels in one blob
    if len(xs) < min_pixels or np.ptp(ys) < 10:
        return None
    try:
        coeffs = np.polyfit(ys.astype(np.float64), xs.astype(np.float64), 2)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(coeffs)):
        return None
    return LaneLine(coeffs, xs, ys)


def _nearest_peaks(hist: np.ndarray, centre: int, side: int, min_share: float,
                   count: int = 1, min_gap: int = 1) -> list[int]:
    """Columns of up to ``count`` local maxima on one side of ``centre`` (-1 left, +1
    right) that reach ``min_share`` of that side's highest peak, nearest the centre first
    and at least ``min_gap`` columns apart (a plateau is one peak); [] if the side is
    empty."""
    part = hist[:centre][::-1] if side < 0 else hist[centre:]
    if len(part) == 0 or part.max() <= 0:
        return []
    floor = min_share * part.max()
    left = np.concatenate([[-1.0], part[:-1]])
    right = np.concatenate([part[1:], [-1.0]])
    peaks = np.flatnonzero((part >= floor) & (part >= left) & (part >= right))
    out: list[int] = []
    for i in peaks.tolist():
        if out and i - out[-1] < min_gap:
            continue
        out.append(i)
        if len(out) == count:
            break
    return [centre - 1 - i if side < 0 else centre + i for i in out]


def base_candidates(binary: np.ndarray, smooth_px: int = 9, min_share: float = 1.0,
                    count: int = 1, min_gap: int = 1) -> tuple[list[int], list[int]]:
    """Candidate starting columns of the left and right ego lanes, nearest the centre
    first, from the column histogram of the bottom half (see :func:`lane_bases`)."""
    h, w = binary.shape
    mid = w // 2
    kernel = np.ones(max(1, smooth_px)) / max(1, smooth_px)
    sides = []
    for side in (-1, 1):
        found: list[int] = []
        for rows in (binary[h // 2:], binary):
            hist = np.convolve(rows.sum(axis=0, dtype=np.float64), kernel, mode="same")
            found = _nearest_peaks(hist, mid, side, min_share, count, min_gap)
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
                       pixels: tuple[np.ndarray, np.ndarray] | None = None) -> LineFit:
    """Search a fresh pair of lanes in a (Hb, Wb) 0/1 image with sliding windows.

    ``min_separation_px``: a window whose pixels would bring its lane closer than this to
    the other lane is skipped (its pixels belong to the other lane), so on a curve or
    beside a dashed line the two searches cannot slide onto the same marking.
    ``bases``: the starting columns (default: :func:`lane_bases`); ``pixels``: the
    image's :func:`lane_pixels`, when the caller has them already.
    """
    h, w = binary.shape
    margin, minpix, _ = scaled_params(params, (w, h))
    ys, xs = pixels if pixels is not None else lane_pixels(binary)  # sorted by row
    if bases is None:
        bases = lane_bases(binary, min_share=params.base_peak_share)
    win_h = h / params.n_windows
    found: list[list[np.ndarray]] = [[], []]
    windows = []
    current = list(bases)
    for i in range(params.n_windows):
        y1 = int(round(h - i * win_h))
        y0 = int(round(h - (i + 1) * win_h))
        r0, r1 = np.searchsorted(ys, (y0, y1))  # the pixels of rows y0 .. y1 - 1
        row_xs = xs[r0:r1]
        moved: list[int | None] = [None, None]
        for side in (0, 1):
            x0, x1 = int(current[side] - margin), int(current[side] + margin)
            windows.append((x0, y0, x1, y1))
            idx = r0 + np.flatnonzero((row_xs >= x0) & (row_xs < x1))
            if len(idx) > minpix:
                centre = int(np.mean(xs[idx]))
                gap = current[1] - centre if side == 0 else centre - current[0]
                if gap < min_separation_px:
                    continue
                moved[side] = centre - current[side]
                current[side] = centre
            found[side].append(idx)
        if params.couple_windows:
            # lanes are parallel: a window with too few pixels (a gap between dashes)
            # follows the other lane's window up the curve instead of going straight on
            for side in (0, 1):
                if moved[side] is None and moved[1 - side] is not None:
                    current[side] += moved[1 - side]
    lines = []
    for side in (0, 1):
        idx = np.concatenate(found[side]) if found[side] else np.empty(0, int)
        lines.append(_fit(xs[idx], ys[idx], params.min_lane_pixels))
    left, right = lines
    if left is not None and right is not None and bases[0] == bases[1]:
        right = None
    return LineFit(left, right, windows, "windows")


def lookahead_fit(binary: np.ndarray, previous: LineFit, params: LineFitParams) -> LineFit:
    """Fit again using only pixels within the look-ahead margin of the previous fit."""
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
        lines.append(_fit(xs[keep], ys[keep], params.min_lane_pixels))
    return LineFit(lines[0], lines[1], [], "lookahead")
