"""The lane head's real-road switches (``training.handset.real_road_head``) on drawn
bird's-eye binaries of the KITTI presets' geometry: 400x482 px at 3 cm x 5 cm, the
camera's centre line at column 200. Each test draws what a real road has and a
synthetic one lacks (a tram rail or kerb beside the paint, a lane bounded by a kerb
without paint, an arrow in the lane) and checks the lane the head reports."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from lanetorch.checkpoint import LineFitParams
from lanetorch.lanes.tracker import LaneTracker
from training.handset import real_road_head

BEV = (400, 482)
MPP = (0.03, 0.05)
HEIGHT_M = 1.65


def _binary(*lines_m: float, dashed: tuple[float, ...] = ()) -> np.ndarray:
    """Solid 12 cm stripes along the road at these lateral positions (m, + right);
    ``dashed``: 3 m dashes with 6 m gaps."""
    img = np.zeros(BEV[::-1], np.uint8)
    for x_m in lines_m:
        x = int(round(BEV[0] / 2 + x_m / MPP[0]))
        cv2.line(img, (x, 0), (x, BEV[1] - 1), 1, 4)
    for x_m in dashed:
        x = int(round(BEV[0] / 2 + x_m / MPP[0]))
        for y in range(BEV[1] - 1, 0, -180):
            cv2.line(img, (x, y), (x, max(0, y - 60)), 1, 4)
    return img


def _track(binary: np.ndarray, **changes):
    tracker = LaneTracker(real_road_head(**changes), BEV, MPP, HEIGHT_M)
    return tracker.update(binary)


def _x_bottom_m(coeffs: np.ndarray) -> float:
    return (np.polyval(coeffs, BEV[1]) - BEV[0] / 2) * MPP[0]


def test_a_rail_inside_the_lane_loses_to_the_line_of_the_expected_width():
    # a tram rail 0.45 m right of the camera and the lane line at 1.65 m: the nearest pair
    # (2.3 m) passes the checks, but a lane of about 3.3 m is what the road has
    road = _binary(-1.85, 0.45, 1.65)
    nearest = _track(road, pair_rank_cost_m=0.0)
    assert nearest.status == "fitted"
    assert abs(_x_bottom_m(nearest.right) - 0.45) < 0.1
    expected = _track(road, pair_rank_cost_m=0.25)
    assert expected.status == "fitted"
    assert abs(_x_bottom_m(expected.left) + 1.85) < 0.1
    assert abs(_x_bottom_m(expected.right) - 1.65) < 0.1


def test_the_nearest_pair_wins_when_its_width_is_as_plausible():
    # a second line one lane further out: the ego lane (3.3 m) is kept, not the 6.9 m pair
    result = _track(_binary(-1.65, 1.65, 5.25), pair_rank_cost_m=0.25)
    assert abs(_x_bottom_m(result.right) - 1.65) < 0.1


def test_a_lane_bounded_by_an_unpainted_kerb_is_put_at_the_lane_width_and_said_so():
    road = _binary(-1.65)                  # paint on the left only
    assert _track(road, infer_width_m=0.0).status == "lost"
    result = _track(road, infer_width_m=3.3)
    assert result.status == "fitted" and result.inferred == "right"
    assert abs(_x_bottom_m(result.right) - 1.65) < 0.1


def test_in_a_sequence_the_lane_is_put_at_the_width_the_road_was_seen_with():
    # a 4.2 m lane seen whole, then its left line worn away: in a sequence the left lane is
    # put where the road's lanes were seen (4.2 m), not at the 3.3 m prior
    tracker = LaneTracker(real_road_head(infer_width_m=3.3), BEV, MPP, HEIGHT_M)
    assert tracker.update(_binary(-2.1, 2.1)).inferred is None
    tracker.frames_since_good = 1          # no look-ahead: a fresh search, as after a gap
    worn = tracker.update(_binary(2.1))
    assert worn.status == "fitted" and worn.inferred == "left"
    assert abs(_x_bottom_m(worn.fit.left.coeffs) + 2.1) < 0.1
    tracker.reset()                        # a new sequence: back to the prior
    assert abs(_x_bottom_m(tracker.update(_binary(2.1)).fit.left.coeffs) + 1.2) < 0.1


def _worn(x_m: float, rows: tuple[int, ...]) -> np.ndarray:
    """A worn line at ``x_m``: 20-row scraps of paint left at these rows, too few pixels
    for a lane of their own."""
    img = np.zeros(BEV[::-1], np.uint8)
    x = int(round(BEV[0] / 2 + x_m / MPP[0]))
    for y in rows:
        cv2.line(img, (x, y), (x, y + 20), 1, 1)
    return img


def test_a_worn_line_near_the_inferred_place_is_where_the_lane_is_put():
    # a 3.9 m lane, its left line worn to two scraps: put at the 3.3 m prior the left
    # lane lies 0.6 m off; snapped, it lies on the scraps, and the record does not call it
    # inferred (it was seen)
    road = _binary(1.95) | _worn(-1.95, (60, 300))
    assert _track(road, infer_width_m=0.0).status == "lost"
    prior = _track(road, infer_snap_m=0.0)
    assert prior.inferred == "left" and abs(_x_bottom_m(prior.left) + 1.35) < 0.1
    snapped = _track(road, infer_snap_m=0.75)
    assert snapped.status == "fitted" and snapped.inferred is None
    assert abs(_x_bottom_m(snapped.left) + 1.95) < 0.1
    assert abs(_x_bottom_m(snapped.right) - 1.95) < 0.1


def test_a_snapped_pair_is_no_evidence_for_road_calibration():
    # calibrate-road takes its pose from pairs the windows found: not from a lane put at the
    # width, nor from one fitted to a worn line's scraps
    from training.road_calibration.detections import _confident
    assert _confident(_track(_binary(-1.95, 1.95)), BEV)
    snapped = _track(_binary(1.95) | _worn(-1.95, (60, 300)), infer_snap_m=0.75)
    assert snapped.fit.method == "snapped-left" and not _confident(snapped, BEV)


def test_a_stray_blob_is_not_a_worn_line():
    # one scrap (an arrow, a stone) is not a line: the lane is put at the prior
    blob = _track(_binary(1.95) | _worn(-1.95, (200,)), infer_snap_m=0.75)
    assert blob.inferred == "left" and abs(_x_bottom_m(blob.left) + 1.35) < 0.1


def test_infer_snap_is_a_checkpoint_field_off_by_default():
    assert LineFitParams().infer_snap_m == 0.0
    assert real_road_head().infer_snap_m == 0.75


def test_an_arrow_on_the_centre_line_is_not_a_lane_base():
    # an arrow painted 0.2 m right of the camera's centre line, one candidate per side
    road = _binary(-1.65, 0.2, 1.65)
    head = dict(base_candidates=1, infer_width_m=0.0)
    assert _track(road, centre_clear_m=0.0, **head).status == "lost"
    result = _track(road, centre_clear_m=0.4, **head)
    assert result.status == "fitted"
    assert abs(_x_bottom_m(result.right) - 1.65) < 0.1


def test_a_kerb_beside_the_paint_is_the_second_candidate_not_the_only_one():
    # a kerb 0.5 m left of the camera makes a 2.15 m lane with the right line, too narrow;
    # the next left candidate, the paint at 1.65 m, makes the lane
    road = _binary(-0.5, -1.65, 1.65)
    head = dict(infer_width_m=0.0, pair_rank_cost_m=0.0)
    one = _track(road, base_candidates=1, **head)
    assert one.status == "lost" and "lane width" in one.reason
    three = _track(road, base_candidates=3, **head)
    assert three.status == "fitted"
    assert abs(_x_bottom_m(three.left) + 1.65) < 0.1


def test_pair_rank_cost_is_a_checkpoint_field_off_by_default():
    from lanetorch.checkpoint import LineFitParams
    assert LineFitParams().pair_rank_cost_m == 0.0
    assert "pair_rank_cost_m" in {f.name for f in dataclasses.fields(LineFitParams)}


def _far_bent_road(bend_m: float) -> np.ndarray:
    """Straight lane lines at +-1.75 m over the near 60 % of the view, bending outwards by
    up to ``bend_m`` at its far end (far rows: a few image rows each, where a car's edge or
    the road's slope moves the line)."""
    img = np.zeros(BEV[::-1], np.uint8)
    for x_m in (-1.75, 1.75):
        for y in range(BEV[1]):
            far = max(0.0, (0.4 * BEV[1] - y) / (0.4 * BEV[1]))
            x = int(round(BEV[0] / 2 + (x_m + np.sign(x_m) * bend_m * far) / MPP[0]))
            img[y, x - 2:x + 2] = 1
    return img


def test_near_weighting_keeps_the_near_end_on_the_line_when_the_far_end_bends():
    road = _far_bent_road(0.3)
    errors = {}
    for power in (0.0, 2.0):
        tracker = LaneTracker(real_road_head(near_weight_power=power), BEV, MPP, HEIGHT_M,
                              z_near_m=5.9)
        result = tracker.update(road)
        assert result.status == "fitted"
        errors[power] = abs(_x_bottom_m(result.left) + 1.75) + \
            abs(_x_bottom_m(result.right) - 1.75)
    # every pixel alike: the far bend drags the near end 0.17 m in all
    assert errors[0.0] > 0.12
    assert errors[2.0] < 0.5 * errors[0.0]


def test_near_weighting_needs_the_view_distance_and_is_off_by_default():
    from lanetorch.lanes.line_fit import polyfit2, row_weights

    assert LineFitParams().near_weight_power == 0.0
    assert row_weights(482, 0.05, 0.0, 2.0) is None        # no camera: every pixel alike
    assert row_weights(482, 0.05, 5.9, 0.0) is None
    road = _far_bent_road(0.3)
    plain = LaneTracker(real_road_head(near_weight_power=2.0), BEV, MPP, HEIGHT_M).update(road)
    off = LaneTracker(real_road_head(near_weight_power=0.0), BEV, MPP, HEIGHT_M,
                      z_near_m=5.9).update(road)
    np.testing.assert_allclose(plain.left, off.left)
    # the weighted normal equations are np.polyfit's weighted least squares
    rng = np.random.default_rng(0)
    ys = rng.integers(0, 482, 300)
    xs = 0.001 * ys ** 2 - 0.3 * ys + 150 + rng.normal(0, 2, 300)
    w = row_weights(482, 0.05, 5.9, 2.0)[ys]
    np.testing.assert_allclose(polyfit2(ys, xs, w), np.polyfit(ys, xs, 2, w=np.sqrt(w)),
                               rtol=1e-6, atol=1e-9)


def test_every_base_share_the_fit_may_choose_keeps_a_dashed_ego_line():
    # a dashed ego line (3 m dashes, 9 m gaps: a quarter of the road it runs along) 1.65 m
    # left, a solid line one lane beyond it and a solid ego line right: each base peak
    # share the detection search may take starts the left lane on the dashes, not on the
    # solid line (0.5, an option before, took the 6.6 m pair)
    from training.detection import HEAD_OPTIONS

    img = _binary(-4.95, 1.65)
    x = int(round(BEV[0] / 2 - 1.65 / MPP[0]))
    for y in range(BEV[1] - 1, 0, -240):          # 12 m period at 5 cm rows
        cv2.line(img, (x, y), (x, max(0, y - 60)), 1, 4)
    for share in HEAD_OPTIONS["base_peak_share"]:
        result = _track(img, base_peak_share=share)
        assert result.status == "fitted", (share, result.reason)
        assert abs(_x_bottom_m(result.left) + 1.65) < 0.1, share
    wide = _track(img, base_peak_share=0.5)
    assert wide.status != "fitted" or abs(_x_bottom_m(wide.left) + 1.65) > 1.0


def test_through_a_lane_change_the_lane_reported_is_the_one_the_car_is_on():
    # the car drifts right across a dashed line at 0.3 m per frame: the recent fits are
    # averaged while they see one lane, and forgotten when the car is on the next one (an
    # average of both would lie on the line between them)
    tracker = LaneTracker(real_road_head(), BEV, MPP, HEIGHT_M)
    errors = []
    for k in range(18):
        shift = -0.3 * k
        lines = [x + shift for x in (-1.65, 1.65, 4.95)]
        result = tracker.update(_binary(lines[0], lines[2], dashed=(lines[1],)))
        if result.status != "fitted":
            continue
        left = max(x for x in lines if x < 0)
        right = min(x for x in lines if x > 0)
        centre = 0.5 * (_x_bottom_m(result.left) + _x_bottom_m(result.right))
        errors.append(abs(centre - 0.5 * (left + right)))
    assert len(errors) >= 12
    assert max(errors) < 1.0, errors
