"""Temporal lane tracking: look-ahead from the last fit, the average of the N most recent
good fits of the same lane, sanity checks, and holding the last good fit for a few frames.

Example:
    >>> import numpy as np, cv2
    >>> from lanetorch.checkpoint import LineFitParams
    >>> bev = np.zeros((600, 400), np.uint8)
    >>> _ = cv2.line(bev, (120, 0), (120, 599), 1, 8); _ = cv2.line(bev, (280, 0), (280, 599), 1, 8)
    >>> tracker = LaneTracker(LineFitParams(), (400, 600), (0.02, 0.05))
    >>> tracker.update(bev).status, tracker.update(np.zeros_like(bev)).status
    ('fitted', 'held')
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lanetorch.checkpoint import LineFitParams
from lanetorch.lanes import measure
from lanetorch.lanes.extrapolate import merge_rows, seen_rows, support_rows
from lanetorch.lanes.heading import heading_shear, shear_view, unshear_fit
from lanetorch.lanes.line_fit import (
    LaneLine,
    LineFit,
    base_candidates,
    joint_fit,
    lane_pixels,
    lookahead_fit,
    row_weights,
    scaled_params,
    sliding_window_fit,
)
from lanetorch.threshold.border import split as split_border

# a worn line taken for a lane (``LineFitParams.infer_snap_m``) must have this share of
# ``min_lane_pixels`` and span this share of the view's rows: scraps of paint along the
# road, not one blob (an arrow, a stone, the edge of a car)
SNAP_MIN_PIXELS_SHARE = 0.1
SNAP_MIN_ROWS_SHARE = 0.25


@dataclass
class TrackResult:
    """One frame's lanes. ``status``: ``fitted`` (passed the checks this frame), ``held``
    (the last good fit, kept for a few frames) or ``lost`` (nothing to report)."""
    status: str
    left: np.ndarray | None
    right: np.ndarray | None
    fit: LineFit
    reason: str = ""
    curvature_m: float | None = None
    offset_m: float | None = None
    inferred: str | None = None   # "left" / "right": that lane was put at the lane width
    # per lane the bird's-eye rows (first, last) the fits averaged into it saw it on
    # (lanetorch.lanes.extrapolate.support_rows); None: not tracked
    support_rows_px: tuple[tuple[float, float] | None, tuple[float, float] | None] | None = None

    @property
    def detected(self) -> bool:
        return self.status != "lost"


def sanity_check(fit: LineFit, params: LineFitParams, bev_size: tuple[int, int],
                 metres_per_pixel: tuple[float, float],
                 camera_height_m: float | None = None) -> str:
    """Empty string if the pair of fits is plausible, else the reason it is not.

    The vehicle (the view's middle column) must lie between the two lanes at the nearest
    row.

    With ``params.max_pitch_error_rad`` and the camera's height, the width may change
    linearly with distance as a pitch error of up to that much makes it (the width seen
    at distance ``Z`` is ``w / (1 - Z tan(e) / h)``): the width range is then checked on
    the nearest row, where pitch matters least, and the spread on what is left after the
    linear trend."""
    if fit.left is None or fit.right is None:
        return "missing lane"
    w, h = bev_size
    # the ego lanes are the lines either side of the vehicle (the camera's column, the
    # view's middle): a pair beside it is the next lane's, or a line and a car's edge
    x_left, x_right = np.polyval(fit.left.coeffs, h), np.polyval(fit.right.coeffs, h)
    if not x_left < w / 2.0 < x_right:
        side = "right" if x_left >= w / 2.0 else "left"
        return f"both lanes {side} of the vehicle"
    ys = np.linspace(0, h, 5)
    widths = measure.lane_width_m(fit.left.coeffs, fit.right.coeffs, ys, metres_per_pixel[0])
    lo, hi = params.lane_width_m
    spread = float(np.ptp(widths))
    if params.max_pitch_error_rad > 0 and camera_height_m:
        dist = (h - ys) * metres_per_pixel[1]          # metres beyond the nearest row
        slope, near = np.polyfit(dist, widths, 1)
        # a pitch error e makes the width grow by about w tan(e) / h per metre
        limit = abs(near) * np.tan(params.max_pitch_error_rad) / camera_height_m
        if abs(slope) > limit or near < lo or near > hi or widths.min() <= 0:
            return (f"lane width {widths.min():.2f}-{widths.max():.2f} m outside {lo}-{hi} m "
                    f"or changing by more than a {np.degrees(params.max_pitch_error_rad):.1f}"
                    " deg pitch error explains")
        spread = float(np.ptp(widths - slope * dist))
    elif widths.min() < lo or widths.max() > hi:
        return f"lane width {widths.min():.2f}-{widths.max():.2f} m outside {lo}-{hi} m"
    if spread > params.max_width_spread_m:
        return f"lanes not parallel (width varies by {spread:.2f} m)"
    # curvatures (1/R), not radii: two nearly straight fits may have very different radii
    curv = [1.0 / measure.curvature_radius_m(line.coeffs, h, metres_per_pixel)
            for line in (fit.left, fit.right)]
    if abs(curv[0] - curv[1]) > params.max_curvature_diff_per_m:
        return f"curvatures disagree (radius {1 / curv[0]:.0f} m vs {1 / curv[1]:.0f} m)"
    return ""


class LaneTracker:
    """Feed binary bird's-eye frames in order with :meth:`update`. ``camera_height_m`` and
    ``z_near_m`` (the distance of the view's bottom row) come from the checkpoint's camera;
    without them the checks and fits that need them (``max_pitch_error_rad``,
    ``near_weight_power``) are off."""

    def __init__(self, params: LineFitParams, bev_size: tuple[int, int],
                 metres_per_pixel: tuple[float, float], camera_height_m: float | None = None,
                 z_near_m: float | None = None):
        self.params, self.bev_size, self.mpp = params, tuple(bev_size), tuple(metres_per_pixel)
        self.camera_height_m = camera_height_m
        self.weights = row_weights(self.bev_size[1], self.mpp[1], z_near_m or 0.0,
                                   params.near_weight_power)
        # the car's row below the view, for the heading search (the view's bottom row
        # without a known z_near)
        self.car_row_px = self.bev_size[1] + (z_near_m or 0.0) / self.mpp[1]
        # the heading at which a line leaves a window's margin within one window's height:
        # beyond it the sliding windows cannot follow the lines (19 deg in the KITTI view)
        margin_px = scaled_params(params, self.bev_size)[0]
        self.min_heading_rad = float(np.arctan(margin_px * params.n_windows / self.bev_size[1]
                                               * self.mpp[0] / self.mpp[1]))
        self.reset()

    @property
    def width_slope_px(self) -> float:
        """The most the lane width may change per bird's-eye row, in bird's-eye columns,
        for a pitch error of ``max_pitch_error_rad`` and a lane of the widest plausible
        width (see :func:`sanity_check`)."""
        p = self.params
        if p.max_pitch_error_rad <= 0 or not self.camera_height_m:
            return 0.0
        per_metre = p.lane_width_m[1] * np.tan(p.max_pitch_error_rad) / self.camera_height_m
        return float(per_metre * self.mpp[1] / self.mpp[0])

    def _check(self, fit: LineFit) -> str:
        return sanity_check(fit, self.params, self.bev_size, self.mpp, self.camera_height_m)

    def _fresh_search(self, binary: np.ndarray,
                      borders: Callable[[], np.ndarray | None]) -> tuple[LineFit, str]:
        """:meth:`_search` on the lane binary; then, where that gives no lane or one off
        the expected width by more than ``border_width_gain_m``, on ``borders()`` (the
        lane binary and the road-border pixels, :mod:`lanetorch.threshold.border`; None
        when there are none), whose lanes are taken where they pass the checks and the
        paint's do not, or their width is nearer the expected lane width by the gain.
        First, where the car points across the road by more than the windows follow
        (``max_heading_rad``), the same in the view sheared upright for its heading
        (:meth:`_heading_search`), whose lanes are taken where they pass the checks."""
        if self.params.max_heading_rad > 0:
            ys, xs = lane_pixels(binary)
            shear = heading_shear(ys, xs, self.mpp, self.car_row_px,
                                  self.params.max_heading_rad)
            if abs(np.arctan(shear * self.mpp[0] / self.mpp[1])) >= self.min_heading_rad:
                fit = self._heading_search(binary, borders, shear)
                if fit is not None:
                    return fit, ""
        gain = self.params.border_width_gain_m
        fit, reason = self._search(binary)
        self.on_border = False
        miss = None if reason else self._width_miss_m(fit)
        if miss is not None and miss <= gain:
            return fit, reason      # (no width can be nearer by the gain)
        with_border = borders()
        if with_border is None:
            return fit, reason
        alt, alt_reason = self._search(with_border)
        if not alt_reason and (reason or self._width_miss_m(alt) + gain < miss):
            self.on_border = True
            return alt, ""
        return fit, reason

    def _heading_search(self, binary: np.ndarray, borders: Callable[[], np.ndarray | None],
                        shear: float) -> LineFit | None:
        """:meth:`_search` in the view sheared by ``shear`` (columns per row) about the
        car's row (:mod:`lanetorch.lanes.heading`), on the paint, then on ``borders()``:
        the first fit that passes the checks there, in the view's pixels, or None."""
        # a lane's width along the view's rows is its width across it over this
        across = float(np.cos(np.arctan(shear * self.mpp[0] / self.mpp[1])))
        for on_border in (False, True):
            source = borders() if on_border else binary
            if source is None:
                continue
            # the checks are made in the sheared view, where the lanes either side of the
            # car's centre column are those either side of the car (in the view they may
            # both lie to one side of it: the car points across the road)
            fit, reason = self._search(shear_view(source, shear, self.car_row_px), across)
            if not reason:
                self.on_border = on_border
                return unshear_fit(fit, shear, self.car_row_px, self.bev_size[0])
        return None

    def _width_miss_m(self, fit: LineFit) -> float:
        """How far a pair's width, a quarter of the view up from its bottom, is from the
        expected lane width (:meth:`_pair_cost` of the nearest pair)."""
        return self._pair_cost(fit, 0)

    def _search(self, binary: np.ndarray, across: float = 1.0) -> tuple[LineFit, str]:
        """Sliding windows from the histogram's candidate bases, nearest pairs first; the
        first pair that passes the checks (with ``pair_rank_cost_m``: the passing pair of
        the best :meth:`_pair_cost`), else the nearest pair's fit and reason. ``across``:
        a lane's width across it over its width along the rows (a sheared view)."""
        p = self.params
        # two lanes closer than 3/4 of the narrowest plausible lane are one marking
        min_sep = 0.75 * p.lane_width_m[0] / self.mpp[0]
        lefts, rights = base_candidates(binary, min_share=p.base_peak_share,
                                        count=max(1, p.base_candidates),
                                        min_gap=max(1, int(0.5 * min_sep)),
                                        clear=int(round(p.centre_clear_m / self.mpp[0])))
        pairs = sorted(((i, j) for i in range(len(lefts)) for j in range(len(rights))),
                       key=lambda ij: (ij[0] + ij[1], ij))
        pixels = lane_pixels(binary)
        first = None
        passing = []
        for i, j in pairs:
            fit = sliding_window_fit(binary, p, min_sep, (lefts[i], rights[j]), pixels,
                                     self.width_slope_px, self.weights)
            reason = self._check(fit)
            if not reason:
                if p.pair_rank_cost_m <= 0:
                    return fit, ""
                passing.append((self._pair_cost(fit, i + j, across), len(passing), fit))
            if first is None:
                first = (fit, reason)
        if passing:
            return min(passing)[2], ""
        if p.infer_width_m > 0:
            inferred = self._infer_other_side(first[0], pixels, across)
            if inferred is not None:
                return inferred, ""
        return first

    def _pair_cost(self, fit: LineFit, rank: int, across: float = 1.0) -> float:
        """Metres: how far the pair's width, a quarter of the view up from its bottom (near
        the car, where the pose errs least), is from the expected lane width, plus
        ``pair_rank_cost_m`` per step ``rank`` out from the nearest pair of bases.
        ``across``: the width along the view's rows times this is the lane's width."""
        p = self.params
        expected = p.infer_width_m if p.infer_width_m > 0 else 0.5 * sum(p.lane_width_m)
        y = np.array([0.75 * self.bev_size[1]])
        width = across * measure.lane_width_m(fit.left.coeffs, fit.right.coeffs, y,
                                              self.mpp[0])[0]
        return float(abs(width - expected) + p.pair_rank_cost_m * rank)

    def _seen_width_px(self) -> np.ndarray:
        """Bird's-eye columns, as polynomial coefficients in the row: how far the right lane
        lies from the left. The median of the last ``n_average`` fits of this sequence that
        saw both lanes (a road keeps its lane width, and the camera its pitch, for longer
        than a dashed line stays out of sight), else ``infer_width_m`` at every row."""
        if self.widths:
            return np.median(np.stack(self.widths), axis=0)
        return np.array([0.0, 0.0, self.params.infer_width_m / self.mpp[0]])

    def _infer_other_side(self, fit: LineFit,
                          pixels: tuple[np.ndarray, np.ndarray] | None = None,
                          across: float = 1.0) -> LineFit | None:
        """``fit`` with its missing or implausible lane replaced by one at the lane width
        (:meth:`_seen_width_px`) from the lane that was found strongly (at least twice
        ``min_lane_pixels``, over more than half the view's rows, on its own side of the
        camera); None if neither was. With ``infer_snap_m`` and the binary's ``pixels``
        (:func:`lane_pixels`) a worn line near that place is taken first
        (:meth:`_snap_to_paint`). ``across``: as in :meth:`_search`."""
        p = self.params
        w, h = self.bev_size
        best = None
        for side, line in (("left", fit.left), ("right", fit.right)):
            if line is None or line.n_pixels < 2 * p.min_lane_pixels or \
                    np.ptp(line.ys) < 0.5 * h:
                continue
            x_bottom = np.polyval(line.coeffs, h)
            if (side == "left") != (x_bottom < w / 2):
                continue
            if best is None or line.n_pixels > best[1].n_pixels:
                best = (side, line)
        if best is None:
            return None
        side, line = best
        shift = self._seen_width_px() / across * (1 if side == "left" else -1)
        other = LaneLine(line.coeffs + shift, line.xs[:0], line.ys[:0])
        if p.infer_snap_m > 0 and pixels is not None:
            snapped = self._snap_to_paint(line, other, side, pixels, fit.windows)
            if snapped is not None and not self._check(snapped):
                return snapped
        left, right = (line, other) if side == "left" else (other, line)
        out = LineFit(left, right, fit.windows, f"inferred-{'right' if side == 'left' else 'left'}")
        return out if not self._check(out) else None

    def _snap_to_paint(self, line: LaneLine, other: LaneLine, side: str,
                       pixels: tuple[np.ndarray, np.ndarray],
                       windows: list) -> LineFit | None:
        """The pair fitted jointly (:func:`~lanetorch.lanes.line_fit.joint_fit`, ``line``
        leading) to the binary's pixels within ``infer_snap_m`` of ``other``, the lane put
        at the width: a worn line's few pixels, which the sliding windows passed over or
        found too few of, vote for its offset and width slope. None unless the line they
        agree on has :data:`SNAP_MIN_PIXELS_SHARE` of ``min_lane_pixels`` over
        :data:`SNAP_MIN_ROWS_SHARE` of the view's rows."""
        p = self.params
        w, h = self.bev_size
        ys, xs = pixels
        near = np.abs(xs - np.polyval(other.coeffs, ys)) <= p.infer_snap_m / self.mpp[0]
        if near.sum() < 3:
            return None
        band = LaneLine(other.coeffs, xs[near], ys[near])
        strong = 0 if side == "left" else 1
        pair = (line, band) if strong == 0 else (band, line)
        outlier = p.outlier_px * w / p.reference_bev_size[0]
        fitted = joint_fit(*pair, outlier, self.width_slope_px, weights=self.weights,
                           strong=strong)
        weak = fitted[1 - strong]
        if weak is None or weak.n_pixels < SNAP_MIN_PIXELS_SHARE * p.min_lane_pixels or \
                np.ptp(weak.ys) < SNAP_MIN_ROWS_SHARE * h:
            return None
        return LineFit(fitted[0], fitted[1], windows,
                       f"snapped-{'right' if side == 'left' else 'left'}")

    def reset(self) -> None:
        # (left coeffs, right coeffs, rows each lane was seen on) of the recent good fits
        self.history: deque[tuple] = deque(maxlen=self.params.n_average)
        # right minus left coefficients of the recent fits that saw both lanes; kept when
        # the lanes are lost, forgotten only when a new sequence starts
        self.widths: deque[np.ndarray] = deque(maxlen=self.params.n_average)
        self.last_fit: LineFit | None = None
        self.frames_since_good = 0
        self.on_border = False     # the last fresh search took the lanes with the borders

    def _changed_lane(self, fit: LineFit) -> bool:
        """Whether ``fit``'s lane centre, at the view's bottom row, lies more than half
        its lane's width from that of the recent fits' average: a lane beside theirs."""
        if not self.history:
            return False
        h = self.bev_size[1]
        left = np.mean([e[0] for e in self.history], axis=0)
        right = np.mean([e[1] for e in self.history], axis=0)
        x_new = np.polyval(fit.left.coeffs, h), np.polyval(fit.right.coeffs, h)
        centre_old = 0.5 * (np.polyval(left, h) + np.polyval(right, h))
        return abs(0.5 * sum(x_new) - centre_old) > 0.5 * (x_new[1] - x_new[0])

    def _support(self) -> tuple:
        """Per lane the rows the averaged fits saw it on, together (an average of fits
        rests on all their pixels)."""
        return tuple(merge_rows(h[2][k] for h in self.history) for k in (0, 1))

    def _measure(self, result: TrackResult) -> TrackResult:
        w, h = self.bev_size
        radii = [measure.curvature_radius_m(c, h, self.mpp) for c in (result.left, result.right)]
        result.curvature_m = float(np.mean(radii))
        result.offset_m = measure.offset_m(result.left, result.right, self.bev_size, self.mpp[0],
                                           support_rows(result, h))
        return result

    def update(self, binary: np.ndarray,
               borders: Callable[[], np.ndarray | None] | None = None) -> TrackResult:
        """Track lanes in a (Hb, Wb) uint8 bird's-eye image: the lane binary 0/1, with the
        road-border pixels as bit 1 where there are any (:mod:`lanetorch.threshold.border`).
        Or the border pixels on demand: ``borders()`` gives the lane binary with them
        (None: there are none), called only if the head turns to them
        (:class:`lanetorch.threshold.border.LazyBorders`)."""
        binary, with_border = split_border(binary)
        if borders is None:
            borders = lambda: with_border  # noqa: E731
        fit, reason = None, ""
        if self.last_fit is not None and self.frames_since_good == 0:
            # the last lanes rested on a border: look for it again where it is
            source = (borders() if self.on_border else None)
            source = binary if source is None else source
            fit = lookahead_fit(source, self.last_fit, self.params, self.width_slope_px,
                                self.weights)
            reason = self._check(fit)
        if fit is None or reason:
            fit, reason = self._fresh_search(binary, borders)
        if not reason:
            if self._changed_lane(fit):
                # another lane than the one the recent fits saw (a lane change): their
                # average would lie between the two
                self.history.clear()
            self.history.append((fit.left.coeffs, fit.right.coeffs, seen_rows(fit)))
            self.last_fit = fit
            self.frames_since_good = 0
            left = np.mean([h[0] for h in self.history], axis=0)
            right = np.mean([h[1] for h in self.history], axis=0)
            inferred = fit.method.removeprefix("inferred-") \
                if fit.method.startswith("inferred-") else None
            if inferred is None:
                self.widths.append(fit.right.coeffs - fit.left.coeffs)
            return self._measure(TrackResult("fitted", left, right, fit, inferred=inferred,
                                             support_rows_px=self._support()))
        self.frames_since_good += 1
        if self.history and self.frames_since_good <= self.params.keep_last_frames:
            left = np.mean([h[0] for h in self.history], axis=0)
            right = np.mean([h[1] for h in self.history], axis=0)
            return self._measure(TrackResult("held", left, right, fit, reason,
                                             support_rows_px=self._support()))
        self.history.clear()
        self.last_fit = None
        return TrackResult("lost", None, None, fit, reason)
