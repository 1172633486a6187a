"""The classic head recovers drawn polynomials, fails cleanly on empty input, and tracks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetorch.checkpoint import LineFitParams, load_preset
from lanetorch.lanes import measure
from lanetorch.lanes.line_fit import sliding_window_fit
from lanetorch.lanes.tracker import LaneTracker
from lanetorch.output.records import frame_record
from lanetorch.pipeline import UNABLE, LaneDetector

BEV = (400, 600)
MPP = (0.02, 0.05)


def draw(coeffs_list, size=BEV, thickness=6, dashed=False):
    w, h = size
    img = np.zeros((h, w), np.uint8)
    ys = np.arange(h)
    for coeffs in coeffs_list:
        xs = np.polyval(coeffs, ys)
        pts = np.c_[xs, ys].round().astype(np.int32)
        if dashed:
            for start in range(0, h, 120):
                cv2.polylines(img, [pts[start:start + 50]], False, 1, thickness)
        else:
            cv2.polylines(img, [pts], False, 1, thickness)
    return img


@pytest.mark.parametrize("left,right", [
    ([0.0, 0.0, 110.0], [0.0, 0.0, 290.0]),
    ([2e-4, -0.1, 130.0], [2e-4, -0.1, 300.0]),
    ([-3e-4, 0.25, 60.0], [-3e-4, 0.25, 235.0]),
])
def test_recovers_known_polynomials_within_1px(left, right):
    fit = sliding_window_fit(draw([left, right]), LineFitParams())
    ys = np.arange(BEV[1])
    for truth, line in ((left, fit.left), (right, fit.right)):
        assert line is not None
        assert np.abs(np.polyval(line.coeffs, ys) - np.polyval(truth, ys)).max() < 1.0


def test_dashed_lane_is_recovered():
    left, right = [1e-4, -0.05, 120.0], [1e-4, -0.05, 290.0]
    img = np.maximum(draw([left]), draw([right], dashed=True))
    fit = sliding_window_fit(img, LineFitParams())
    ys = np.arange(BEV[1])
    assert np.abs(np.polyval(fit.right.coeffs, ys) - np.polyval(right, ys)).max() < 1.5


def test_empty_mask_reports_failure_not_exception():
    tracker = LaneTracker(LineFitParams(), BEV, MPP)
    result = tracker.update(np.zeros(BEV[::-1], np.uint8))
    assert result.status == "lost" and not result.detected
    record = frame_record(result, load_preset("gem"))
    assert record["detected"] is False and record["left"] is None and record["right"] is None


def test_tracker_holds_then_loses_then_searches_afresh():
    params = LineFitParams(keep_last_frames=2)
    tracker = LaneTracker(params, BEV, MPP)
    good = draw([[0, 0, 120.0], [0, 0, 290.0]])
    empty = np.zeros_like(good)
    statuses = [tracker.update(f).status for f in (good, good, empty, empty, empty, good)]
    assert statuses == ["fitted", "fitted", "held", "held", "lost", "fitted"]


def test_average_of_recent_fits_smooths_jitter():
    params = LineFitParams(n_average=5)
    tracker = LaneTracker(params, BEV, MPP)
    rng = np.random.default_rng(0)
    bases = []
    for _ in range(10):
        shift = rng.uniform(-6, 6)
        bases.append(shift)
        result = tracker.update(draw([[0, 0, 120.0 + shift], [0, 0, 290.0 + shift]]))
    expected = 120.0 + np.mean(bases[-5:])
    assert abs(np.polyval(result.left, 300) - expected) < 1.0


def test_sanity_check_rejects_implausible_width():
    tracker = LaneTracker(LineFitParams(), BEV, MPP)
    # 50 px apart at 0.02 m/px = 1 m: not a lane
    result = tracker.update(draw([[0, 0, 180.0], [0, 0, 230.0]]))
    # the windows refuse to put two lanes on one marking, or the width check rejects them
    assert not result.detected and ("width" in result.reason or "missing" in result.reason)


def test_curvature_and_offset_in_metres():
    # a circle of radius 50 m seen in metres: x = y^2 / (2R) near the vertex
    mx, my = MPP
    a_m = 1.0 / (2 * 50.0)
    coeffs_px = np.array([a_m * my**2 / mx, 0.0, 200.0])
    assert measure.curvature_radius_m(coeffs_px, 0.0, MPP) == pytest.approx(50.0, rel=1e-6)
    left, right = np.array([0, 0, 110.0]), np.array([0, 0, 280.0])
    # lane centre at column 195, camera at 200: the vehicle is 5 px = 0.1 m right of centre
    assert measure.offset_m(left, right, BEV, mx) == pytest.approx(0.1)


def test_unable_message_printed_once_per_run_of_failures(capsys):
    det = LaneDetector(load_preset("gem"))
    blank = np.zeros((480, 640, 3), np.uint8)
    det.process([blank, blank, blank])
    assert capsys.readouterr().err.count(UNABLE) == 1


def test_coupled_windows_follow_a_dashed_lane_round_a_bend():
    # a bend to the right, 200 px over the bird's-eye height: a solid right line and a
    # dashed left line 160 px inside it, 40 px dashes every 200 px (most windows of the
    # left search hold no paint), as on the generator's highway drives that failed
    k = 200 / 599**2  # x = base + k (599 - y)^2
    right = [k, -2 * 599 * k, 280 + 599**2 * k]
    left = [k, -2 * 599 * k, 120 + 599**2 * k]
    img = draw([right]) | draw_dashes(left, every_px=200, length_px=40)
    ys = np.arange(0, BEV[1], 50)

    def left_error(couple: bool) -> float:
        fit = sliding_window_fit(img, LineFitParams(couple_windows=couple))
        assert fit.left is not None
        return float(np.abs(np.polyval(fit.left.coeffs, ys) - np.polyval(left, ys)).max())

    assert left_error(True) < 3.0  # the windows follow the solid line's bend
    assert left_error(False) > 10.0  # the assignment's windows go straight on


def draw_dashes(coeffs, every_px: int, length_px: int, size=BEV, thickness=6):
    w, h = size
    img = np.zeros((h, w), np.uint8)
    ys = np.arange(h)
    pts = np.c_[np.polyval(coeffs, ys), ys].round().astype(np.int32)
    for start in range(h - length_px, 0, -every_px):  # a dash at the bottom, then up
        cv2.polylines(img, [pts[start:start + length_px]], False, 1, thickness)
    return img


def _dashes_beside_a_car():
    """A solid right line, a dashed left one, and a car's edge streaking diagonally across
    the left windows where the dashes leave a gap (as an overtaking car in the bird's-eye
    view of a real frame)."""
    img = draw([[0.0, 0.0, 300.0]])
    for start in (520, 330):
        cv2.line(img, (150, start), (150, start + 50), 1, 6)
    cv2.line(img, (140, 260), (60, 0), 1, 18)
    return img


def test_parallel_head_does_not_follow_a_car_beside_a_dashed_line():
    bev = _dashes_beside_a_car()
    plain = LineFitParams(couple_windows=True, min_lane_pixels=50)
    parallel = LineFitParams(couple_windows=True, min_lane_pixels=50, joint_fit=True,
                             outlier_px=32.0)
    top = 0.0
    drifted = sliding_window_fit(bev, plain, 50.0)
    assert abs(np.polyval(drifted.left.coeffs, top) - 150) > 20   # the plain head drifts
    fit = sliding_window_fit(bev, parallel, 50.0, width_slope_px=0.1)
    assert abs(np.polyval(fit.left.coeffs, top) - 150) < 6
    assert abs(np.polyval(fit.right.coeffs, top) - 300) < 3
    # one shape for both: the width is constant but for the allowed linear change
    widths = np.polyval(fit.right.coeffs, [0, 300, 599]) - np.polyval(fit.left.coeffs,
                                                                       [0, 300, 599])
    assert np.ptp(widths) < 0.1 * 600 + 1


def test_pitch_tolerant_check_accepts_a_linear_width_change_only():
    from lanetorch.lanes.line_fit import LaneLine, LineFit
    from lanetorch.lanes.tracker import sanity_check

    params = LineFitParams(max_pitch_error_rad=np.radians(1.5), max_width_spread_m=0.5)
    h = 600

    def pair(right):
        ys = np.arange(h, dtype=float)
        return LineFit(LaneLine(np.array([0.0, 0.0, 100.0]), ys, ys),
                       LaneLine(np.array(right), ys, ys))

    # 3.4 m near, widening by 0.04 m per metre of distance (about a 1 deg pitch error)
    mx, my = MPP
    widening = pair([0.0, -0.04 * my / mx, 100 + 3.4 / mx + 0.04 * h * my / mx])
    assert sanity_check(widening, params, BEV, MPP, camera_height_m=1.65) == ""
    # the plain spread test calls the same pair not parallel
    plain = LineFitParams(max_width_spread_m=0.5)
    assert "not parallel" in sanity_check(widening, plain, BEV, MPP)
    bowed = pair([4e-4, -0.24, 100 + 3.4 / mx])          # bends away and back
    assert "parallel" in sanity_check(bowed, params, BEV, MPP, camera_height_m=1.65)


def test_a_pair_of_lines_beside_the_vehicle_is_not_its_lane():
    """Two plausible, parallel lines both right of the camera's column are the next lane
    (the ego lanes are the lines either side of the vehicle): refused, so the tracker
    goes on to the next pair of bases."""
    from lanetorch.lanes.line_fit import LaneLine, LineFit
    from lanetorch.lanes.tracker import sanity_check

    params = LineFitParams(lane_width_m=(2.4, 4.8))

    def pair(xl, xr):
        e = np.empty(0)
        return LineFit(LaneLine(np.array([0.0, 0.0, xl]), e, e),
                       LaneLine(np.array([0.0, 0.0, xr]), e, e))

    assert sanity_check(pair(120, 290), params, BEV, MPP) == ""
    assert sanity_check(pair(210, 380), params, BEV, MPP) == "both lanes right of the vehicle"
    assert sanity_check(pair(20, 190), params, BEV, MPP) == "both lanes left of the vehicle"


def test_the_record_says_where_each_lane_was_seen():
    """A lane whose paint lies only in the far half of the view is extrapolated near the
    car: its record's ``seen_m`` says so; a lane held from earlier frames has none."""
    ckpt = load_preset("gem")
    w, h = ckpt.bev_size
    mpp = ckpt.metres_per_pixel
    z_near = ckpt.camera["z_near_m"]
    tracker = LaneTracker(ckpt.line_fit, ckpt.bev_size, mpp, ckpt.camera["height_m"], z_near)
    frame = draw([[0, 0, 130.0], [0, 0, 250.0]], size=(w, h))   # 3.6 m apart
    frame[h // 2:, 200:] = 0                       # the right lane's near half is not seen
    result = tracker.update(frame)
    assert result.status == "fitted"
    record = frame_record(result, ckpt)
    far_m = z_near + h * mpp[1]
    left, right = record["left"]["seen_m"], record["right"]["seen_m"]
    assert left == pytest.approx([z_near, far_m], abs=2 * mpp[1])
    assert right[0] == pytest.approx(z_near + 0.5 * h * mpp[1], abs=0.3)
    assert right[1] == pytest.approx(far_m, abs=2 * mpp[1])
    held = frame_record(tracker.update(np.zeros_like(frame)), ckpt)
    assert held["status"] == "held" and held["left"]["seen_m"] is None
