"""The car's heading against the road (``lanetorch/lanes/heading.py``) and the lane
search made in the view sheared upright for it (``line_fit.max_heading_rad``): drawn
bird's-eye binaries of the KITTI presets' geometry (400x482 px at 3 cm x 5 cm, the bottom
row 5.9 m ahead of the camera), and the two lane changes among the 48 real KITTI frames."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.checkpoint import LineFitParams, load_preset
from lanetorch.cli import main
from lanetorch.lanes.heading import heading_shear, shear_view, unshear_fit
from lanetorch.lanes.line_fit import LaneLine, LineFit, lane_pixels
from lanetorch.lanes.tracker import LaneTracker
from training.handset import real_road_head

BEV = (400, 482)
MPP = (0.03, 0.05)
HEIGHT_M = 1.65
Z_NEAR_M = 5.9
CAR_ROW = BEV[1] + Z_NEAR_M / MPP[1]


def _road(heading_deg: float, lines_m: tuple[float, ...], dashed_m: tuple[float, ...] = ()
          ) -> np.ndarray:
    """12 cm stripes parallel to a road the car points ``heading_deg`` across (+: the car
    points left of the road, the lines lean right going up the view), at these lateral
    positions at the car (m, + right); ``dashed_m``: 3 m dashes with 6 m gaps."""
    img = np.zeros(BEV[::-1], np.uint8)
    s = -np.tan(np.radians(heading_deg)) * MPP[1] / MPP[0]   # columns per row
    rows = np.arange(BEV[1])
    z_m = Z_NEAR_M + (BEV[1] - rows) * MPP[1]
    for x_m, dashed in [(x, False) for x in lines_m] + [(x, True) for x in dashed_m]:
        xs = BEV[0] / 2 + x_m / MPP[0] + s * (rows - CAR_ROW)
        for y in rows:
            if dashed and (z_m[y] % 9.0) > 3.0:
                continue
            x = int(round(xs[y]))
            img[y, max(0, x - 2):max(0, x + 2)] = 1
    return img


def _tracker(**changes) -> LaneTracker:
    return LaneTracker(real_road_head(**changes), BEV, MPP, HEIGHT_M, Z_NEAR_M)


def _x_at_car_m(coeffs: np.ndarray) -> float:
    return (np.polyval(coeffs, CAR_ROW) - BEV[0] / 2) * MPP[0]


@pytest.mark.parametrize("heading_deg", [-25.0, -12.0, 0.0, 18.0, 27.0])
def test_the_heading_of_parallel_lines_is_recovered_to_a_degree(heading_deg):
    ys, xs = lane_pixels(_road(heading_deg, (-1.7, 1.7), dashed_m=(5.1,)))
    s = heading_shear(ys, xs, MPP, CAR_ROW, max_heading_rad=0.5)
    found = -np.degrees(np.arctan(s * MPP[0] / MPP[1]))
    assert abs(found - heading_deg) <= 1.0, found


def test_no_pixels_or_no_search_means_no_shear():
    empty = np.zeros(0, np.int32)
    assert heading_shear(empty, empty, MPP, CAR_ROW, 0.5) == 0.0
    ys, xs = lane_pixels(_road(20.0, (-1.7, 1.7)))
    assert heading_shear(ys, xs, MPP, CAR_ROW, 0.0) == 0.0


def test_scattered_texture_has_no_heading():
    rng = np.random.default_rng(3)
    noise = (rng.random(BEV[::-1]) < 0.03).astype(np.uint8)
    ys, xs = lane_pixels(noise)
    assert heading_shear(ys, xs, MPP, CAR_ROW, 0.5) == 0.0


def test_a_fit_of_the_sheared_view_is_the_same_curve_in_the_view():
    road = _road(22.0, (-1.7, 1.7))
    s = -np.tan(np.radians(22.0)) * MPP[1] / MPP[0]
    upright = shear_view(road, s, CAR_ROW)
    # in the sheared view the lines are upright at their place at the car
    ys, xs = lane_pixels(upright)
    left = xs[xs < BEV[0] / 2]
    assert np.ptp(left) <= 6 and abs(np.median(left) - (BEV[0] / 2 - 1.7 / MPP[0])) <= 3
    line = LaneLine(np.array([0.0, 0.0, BEV[0] / 2 - 1.7 / MPP[0]]), xs[:3], ys[:3])
    back = unshear_fit(LineFit(line, None), s, CAR_ROW, BEV[0]).left
    rows = np.array([330.0, 400.0, 481.0])   # (the line leaves the view above)
    ys0, xs0 = lane_pixels(road)
    for y in rows.astype(int):
        drawn = xs0[(ys0 == y) & (xs0 < np.polyval(back.coeffs, y) + 20)
                    & (xs0 > np.polyval(back.coeffs, y) - 20)]
        assert abs(np.polyval(back.coeffs, y) - drawn.mean()) <= 2.0


def test_in_a_lane_change_the_lane_the_car_is_on_is_found():
    # the car 2.1 m right of its lane's left line and 1.2 m left of the right one, pointing
    # 24 degrees left of the road: in the view (5.9 m on) its lane lies right of its centre
    # line and the lane to the left (the one it points into) straddles it
    road = _road(24.0, (-5.4, -2.1, 1.2))
    upright_only = _tracker(max_heading_rad=0.0).update(road)
    assert upright_only.status == "lost" or \
        abs(_x_at_car_m(upright_only.right) - 1.2) > 1.0
    result = _tracker(max_heading_rad=0.5).update(road)
    assert result.status == "fitted", result.reason
    assert abs(_x_at_car_m(result.left) + 2.1) < 0.15
    assert abs(_x_at_car_m(result.right) - 1.2) < 0.15
    assert result.fit.method.startswith("heading-")


def test_a_heading_the_windows_follow_is_left_to_them():
    # 8 degrees off the road: the upright search finds the lanes; the sheared one is not
    # made (the same lanes with it on)
    road = _road(8.0, (-1.65, 1.65), dashed_m=(4.95,))
    off = _tracker(max_heading_rad=0.0).update(road)
    on = _tracker(max_heading_rad=0.5).update(road)
    assert off.status == on.status == "fitted"
    assert not on.fit.method.startswith("heading-")
    np.testing.assert_allclose(on.left, off.left)
    np.testing.assert_allclose(on.right, off.right)


def test_max_heading_is_a_checkpoint_field_off_by_default():
    assert LineFitParams().max_heading_rad == 0.0
    names = {f.name for f in dataclasses.fields(LineFitParams)}
    assert "max_heading_rad" in names
    assert load_preset("highway").line_fit.max_heading_rad > 0


@pytest.mark.parametrize("frame", [10, 45])
def test_the_kitti_lane_changes_are_on_the_labelled_lane(tmp_path, frame):
    """KITTI road um_000010 and um_000045: the car crosses a dashed line 20-25 degrees off
    the road; ``highway`` put its lanes across the lines (ego-lane area F 0.42 and 0.41)
    before the sheared search, on the labelled lane after (0.88, 0.93)."""
    root = shared_path("kitti_road")
    name = f"um_{frame:06d}.png"
    images = tmp_path / "images"
    images.mkdir()
    (images / name).symlink_to(root / "training" / "image_2" / name)
    out = tmp_path / "det"
    assert main(["detect", "--preset", "highway", "--out", str(out), str(images)]) == 0
    assert main(["eval", "--pred", str(out / "lanes.jsonl"), "--labels", str(root),
                 "--format", "kitti-road", "--only-predicted", "--worst", "0",
                 "--out", str(out / "eval")]) == 0
    s = json.loads((out / "eval" / "eval_summary.json").read_text())["kitti_road"]
    assert s["frames_with_lanes"] == 1
    assert s["image"]["f"] >= 0.8, s["image"]


def test_the_sheared_view_keeps_the_binary_size_and_values():
    road = _road(15.0, (-1.7, 1.7))
    s = -np.tan(np.radians(15.0)) * MPP[1] / MPP[0]
    out = shear_view(road, s, CAR_ROW)
    assert out.shape == road.shape and out.dtype == np.uint8
    assert set(np.unique(out)) <= {0, 1}
    assert np.array_equal(shear_view(road, 0.0, CAR_ROW), road)
    # the lines upright at their place at the car stay in the view
    assert cv2.countNonZero(out) > 0.9 * cv2.countNonZero(road)


def test_the_pictures_show_the_search_along_the_heading():
    from lanetorch.output.annotate import WINDOW_BGR, annotate_frame, birdseye_picture

    road = _road(24.0, (-5.4, -2.1, 1.2))
    result = _tracker(max_heading_rad=0.5).update(road)
    assert result.fit.shear != 0 and result.fit.windows
    pic = birdseye_picture(road, result)
    # the windows are drawn slanted as the road: a window's top edge lies right of its
    # bottom edge by the shear over its height
    drawn = 0
    for x0, y0, _x1, y1 in result.fit.windows[2:]:   # (the legend covers the bottom row)
        x_top = int(round(x0 + result.fit.shear * (y0 - result.fit.shear_row_px)))
        x_bottom = int(round(x0 + result.fit.shear * (y1 - result.fit.shear_row_px)))
        assert x_top - x_bottom > 20
        if 0 <= x_top < BEV[0]:
            drawn += bool((pic[y0:y0 + 2, max(0, x_top - 1):x_top + 2] == WINDOW_BGR)
                          .all(axis=2).any())
    assert drawn >= 3
    ckpt = load_preset("highway")
    ckpt.bev_size, ckpt.metres_per_pixel = BEV, MPP
    frame = np.zeros((375, 1242, 3), np.uint8)
    with_text = annotate_frame(frame, result, ckpt)
    upright = dataclasses.replace(result, fit=dataclasses.replace(result.fit, shear=0.0))
    plain = annotate_frame(frame, upright, ckpt)
    # the same picture but one more line of text: the heading the lanes were searched along
    rows = np.flatnonzero((with_text != plain).any(axis=(1, 2)))
    assert len(rows) > 5 and rows.max() < 120
