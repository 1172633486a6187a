"""A lane beyond the rows it was seen on: its tangent, not its parabola's bend."""

from __future__ import annotations

import numpy as np
import pytest

from lanetorch.checkpoint import load_preset
from lanetorch.lanes.extrapolate import lane_x_px, support_rows
from lanetorch.lanes.line_fit import LaneLine, LineFit
from lanetorch.lanes.tracker import TrackResult
from lanetorch.output.records import frame_record


def test_lane_x_is_the_curve_on_its_support_and_its_tangent_beyond():
    coeffs = np.array([4e-4, -0.15, 300.0])
    first, last = 100.0, 250.0
    ys = np.linspace(-200.0, 900.0, 1101)
    x = lane_x_px(coeffs, ys, (first, last))
    inside = (ys >= first) & (ys <= last)
    np.testing.assert_allclose(x[inside], np.polyval(coeffs, ys[inside]))
    # beyond each end: a straight line with the curve's value and slope at that end
    for end, beyond in ((first, ys < first), (last, ys > last)):
        slope = np.polyval(np.polyder(coeffs), end)
        np.testing.assert_allclose(x[beyond], np.polyval(coeffs, end)
                                   + slope * (ys[beyond] - end))
    assert np.abs(np.diff(x, 2)[ys[1:-1] > last + 1]).max() < 1e-9
    # the parabola would have bent far off where the tangent goes on
    assert abs(np.polyval(coeffs, 900.0) - x[-1]) > 100


def _line(coeffs, rows) -> LaneLine:
    ys = np.arange(*rows, dtype=np.float64)
    return LaneLine(np.asarray(coeffs, np.float64),
                    np.round(np.polyval(coeffs, ys)).astype(np.intp), ys)


def test_support_is_each_lanes_own_rows_or_the_other_lanes():
    left, right = [1e-4, 0.0, 100.0], [1e-4, 0.0, 220.0]
    fit = LineFit(_line(left, (0, 400)), _line(right, (200, 300)))
    result = TrackResult("fitted", np.array(left), np.array(right), fit)
    assert support_rows(result, 400) == ((0.0, 399.0), (200.0, 299.0))
    # a lane put at the lane width from the other rests on the other's rows
    empty = LaneLine(np.array(right), np.empty(0, np.intp), np.empty(0))
    inferred = TrackResult("fitted", np.array(left), np.array(right),
                           LineFit(_line(left, (50, 150)), empty), inferred="right")
    assert support_rows(inferred, 400) == ((50.0, 149.0), (50.0, 149.0))
    # held from earlier frames: the whole view
    held = TrackResult("held", np.array(left), np.array(right), fit)
    assert support_rows(held, 400) == ((0.0, 399.0), (0.0, 399.0))


def test_the_record_follows_the_tangent_below_the_rows_a_lane_was_seen_on():
    """The right lane's paint lies only in the far half of the view and its fit bends: in
    ``lanes.jsonl`` it goes on straight towards the car from its nearest pixel."""
    ckpt = load_preset("highway")
    wb, hb = ckpt.bev_size
    left = np.array([0.0, 0.0, wb / 2 - 1.8 / ckpt.metres_per_pixel[0]])
    right = np.array([1.0 / hb, -0.8, wb / 2 + 100.0])   # bends, inside the view
    fit = LineFit(_line(left, (0, hb)), _line(right, (0, hb // 2)))
    record = frame_record(TrackResult("fitted", left, right, fit), ckpt)
    image_to_bev = np.linalg.inv(np.asarray(ckpt.bev_to_image, np.float64))
    pts = np.asarray(record["right"]["points"], np.float64)
    p = image_to_bev @ np.c_[pts, np.ones(len(pts))].T
    u, v = p[0] / p[2], p[1] / p[2]
    end = hb // 2 - 1.0
    slope = np.polyval(np.polyder(right), end)
    near = v > end + 1
    assert near.sum() >= 5
    np.testing.assert_allclose(u[near], np.polyval(right, end) + slope * (v[near] - end),
                               atol=0.05)
    np.testing.assert_allclose(u[~near & (v < end - 1)],
                               np.polyval(right, v[~near & (v < end - 1)]), atol=0.05)
    # the bottom point of the image is far from where the parabola would have put it
    assert abs(u[np.argmax(v)] - np.polyval(right, v.max())) > 20
    assert record["right"]["seen_m"][0] > record["left"]["seen_m"][0] + 5


@pytest.mark.parametrize("status", ["fitted", "held"])
def test_the_picture_draws_the_lane_the_record_reports(status):
    """The filled lane area's edges lie on the record's points (the picture and
    ``lanes.jsonl`` tell the same story, also beyond the seen rows)."""
    from lanetorch.output.annotate import LANE_FILL_BGR, annotate_frame

    ckpt = load_preset("highway")
    wb, hb = ckpt.bev_size
    left = np.array([0.0, 0.0, wb / 2 - 1.8 / ckpt.metres_per_pixel[0]])
    right = np.array([1.0 / hb, -0.8, wb / 2 + 100.0])   # bends, inside the view
    fit = LineFit(_line(left, (0, hb)), _line(right, (0, hb // 2)))
    result = TrackResult(status, left, right, fit)
    record = frame_record(result, ckpt)
    w, h = ckpt.image_size
    picture = annotate_frame(np.zeros((h, w, 3), np.uint8), result, ckpt, alpha=1.0)
    fill = np.all(picture == LANE_FILL_BGR, axis=2)
    bev_bottom = ckpt.bev_to_image @ np.array([wb / 2, hb - 1.0, 1.0])
    checked = 0
    for x, y in record["right"]["points"]:
        row = int(y)
        if row > bev_bottom[1] / bev_bottom[2] - 1 or not 0 < x < w - 1 \
                or not fill[row].any():
            continue     # the picture fills the bird's-eye view's rows inside the frame
        # the fill ends just inside the right line's band, drawn over it
        edge = np.nonzero(fill[row])[0].max()
        assert abs(edge - x) < max(3.0, 0.02 * w), (row, edge, x)
        checked += 1
    assert checked >= 5


def test_the_offset_is_measured_on_the_lane_as_reported():
    """A lane seen only far away: the vehicle's offset from the lane centre is taken where
    its tangent, the reported lane, reaches the bottom row, not its parabola."""
    from lanetorch.lanes.measure import offset_m

    bev, mx = (400, 480), 0.03
    left = np.array([0.0, 0.0, 140.0])
    right = np.array([1.0 / 480, -0.8, 300.0])
    support = ((0.0, 479.0), (0.0, 239.0))
    x_right = lane_x_px(right, np.array([480.0]), support[1])[0]
    assert offset_m(left, right, bev, mx, support) == pytest.approx(
        (200.0 - 0.5 * (140.0 + x_right)) * mx)
    assert abs(offset_m(left, right, bev, mx, support) - offset_m(left, right, bev, mx)) > 1.0


def test_in_a_sequence_the_averaged_lane_rests_on_the_rows_all_its_fits_saw():
    """The reported curve of a sequence is the average of the last fits: a frame that sees
    the right lane only far away does not make the average go straight near the car
    where the frame before saw it (CULane 30-59 as a sequence: F1 0.483 with this frame's
    rows, 0.500 with all the averaged fits')."""
    import cv2

    from lanetorch.lanes.tracker import LaneTracker

    ckpt = load_preset("highway")
    wb, hb = ckpt.bev_size
    mx = ckpt.metres_per_pixel[0]
    tracker = LaneTracker(ckpt.line_fit, ckpt.bev_size, ckpt.metres_per_pixel,
                          ckpt.camera["height_m"])
    supports = []
    for near_right in (True, False):
        binary = np.zeros((hb, wb), np.uint8)
        for x_m in (-1.65, 1.65):
            x = int(round(wb / 2 + x_m / mx))
            cv2.line(binary, (x, 0), (x, hb - 1 if x_m < 0 or near_right else hb // 2), 1, 4)
        result = tracker.update(binary)
        assert result.status == "fitted"
        supports.append(support_rows(result, hb))
    assert supports[0][1][1] > hb - 5                     # seen down to the bottom
    assert supports[1][1] == supports[0][1]               # and so the average rests on it
    tracker.reset()
    alone = tracker.update(binary)                        # the far-only frame by itself
    assert support_rows(alone, hb)[1][1] == pytest.approx(hb // 2, abs=5)
