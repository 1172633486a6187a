"""Label readers: CULane lines, TuSimple masks / JSON, synthetic labels.jsonl, ego lanes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.errors import InputError
from lanetorch.io.labels import (
    ego_indices,
    read_culane_lines,
    read_labels,
    read_tusimple_masks,
)


def test_culane_lines_are_parsed_bottom_up(tmp_path):
    f = tmp_path / "a.lines.txt"
    f.write_text("100 570 110 590 105 580 \n\n900.5 590 880.25 580\n")
    lanes = read_culane_lines(f)
    assert len(lanes) == 2
    np.testing.assert_allclose(lanes[0], [[110, 590], [105, 580], [100, 570]])
    np.testing.assert_allclose(lanes[1], [[900.5, 590], [880.25, 580]])


@pytest.mark.parametrize("text", ["1 2 3\n", "1 2 x 4\n", "nan 2 3 4\n"])
def test_culane_bad_line_names_file_and_line(tmp_path, text):
    f = tmp_path / "bad.lines.txt"
    f.write_text("1 590 2 580\n" + text)
    with pytest.raises(InputError, match=r"bad\.lines\.txt: line 2"):
        read_culane_lines(f)


def test_tusimple_masks_give_centre_x_every_10_rows(tmp_path):
    inst = np.zeros((100, 300), np.uint8)
    inst[:, 48:53] = 20     # vertical lane centred on x = 50
    inst[40:, 200:211] = 70  # lane centred on x = 205, only in the lower 60 rows
    p = tmp_path / "inst.png"
    cv2.imwrite(str(p), inst)
    lanes = read_tusimple_masks(p)
    assert len(lanes) == 2
    np.testing.assert_allclose(lanes[0][:, 1], np.arange(90, -1, -10))
    np.testing.assert_allclose(lanes[0][:, 0], 50.0)
    np.testing.assert_allclose(lanes[1][:, 1], [90, 80, 70, 60, 50, 40])
    np.testing.assert_allclose(lanes[1][:, 0], 205.0)


def test_tusimple_binary_mask_restricts_pixels(tmp_path):
    inst = np.zeros((50, 100), np.uint8)
    inst[:, 10:20] = 20
    binary = np.zeros_like(inst)
    binary[:, 10:14] = 255  # only columns 10..13 are lane pixels -> centre 11.5
    cv2.imwrite(str(tmp_path / "i.png"), inst)
    cv2.imwrite(str(tmp_path / "b.png"), binary)
    (lane,) = read_tusimple_masks(tmp_path / "i.png", tmp_path / "b.png")
    np.testing.assert_allclose(lane[:, 0], 11.5)


def test_ego_lanes_are_nearest_either_side_of_centre():
    w, h = 1000, 500
    # lanes at the bottom: 100, 420 (ego left), 560 (ego right), 900; the 420 one starts
    # higher up and must be extrapolated to the bottom row
    lanes = [np.array([[100.0, 500], [150, 400]]),
             np.array([[900.0, 500], [850, 400]]),
             np.array([[440.0, 450], [460, 400], [480, 350]]),
             np.array([[560.0, 500], [540, 400]])]
    assert ego_indices(lanes, w, h) == (2, 3)
    assert ego_indices(lanes[:2], w, h) == (0, 1)
    assert ego_indices([lanes[1]], w, h) == (None, 0)
    assert ego_indices([], w, h) == (None, None)


def test_tusimple_json_and_synthetic_formats(tmp_path):
    cv2.imwrite(str(tmp_path / "f.png"), np.zeros((720, 1280, 3), np.uint8))
    rec = {"raw_file": "f.png", "h_samples": [700, 710],
           "lanes": [[-2, -2], [500, 490], [800, 810]]}
    (tmp_path / "label.json").write_text(json.dumps(rec) + "\n")
    (fr,) = read_labels(tmp_path / "label.json", "tusimple-json")
    assert fr.image_size == (1280, 720)
    assert len(fr.lanes) == 2  # the all -2 lane is dropped
    np.testing.assert_allclose(fr.lanes[0], [[490, 710], [500, 700]])
    assert (fr.ego_left, fr.ego_right) == (0, 1)

    syn = {"image": "f.png", "lanes": [
        {"id": 0, "role": "other", "points_px": [[100, 700], [120, 600]]},
        {"id": 1, "role": "ego_right", "points_px": [[900, 600], [800, 700]]},
        {"id": 2, "role": "ego_left", "points_px": [[500, 700], [550, 600]]}]}
    (tmp_path / "labels.jsonl").write_text(json.dumps(syn) + "\n")
    (fr,) = read_labels(tmp_path, "synthetic")
    assert (fr.ego_left, fr.ego_right) == (2, 1)
    np.testing.assert_allclose(fr.lanes[1], [[800, 700], [900, 600]])


def test_bad_inputs_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_labels(tmp_path / "nope", "culane")
    with pytest.raises(InputError, match="unknown label format"):
        read_labels(tmp_path, "kitti")
    with pytest.raises(InputError, match="no CULane"):
        read_labels(tmp_path, "culane")
    (tmp_path / "labels.jsonl").write_text("{not json\n")
    with pytest.raises(InputError, match=r"labels\.jsonl: line 1"):
        read_labels(tmp_path, "synthetic")


def test_real_culane_folder():
    root = shared_path("culane", "06030819_0755")
    frames = read_labels(root, "culane")
    assert len(frames) == 60
    for fr in frames:
        assert fr.image_path.is_file() and fr.image_size == (1640, 590)
        for lane in fr.lanes:
            assert np.all(np.diff(lane[:, 1]) < 0)  # bottom-up
        if fr.lanes:  # a 1640 px CULane frame has lanes on both sides of the car
            assert fr.ego_left is not None and fr.ego_right is not None
            xl = fr.lanes[fr.ego_left][0, 0]
            xr = fr.lanes[fr.ego_right][0, 0]
            assert xl < xr


def test_real_tusimple_masks_follow_the_binary_mask():
    root = shared_path("tusimple_lanenet")
    frames = read_labels(root, "tusimple-masks")
    assert len(frames) == 6
    for fr in frames:
        binary = cv2.imread(str(root / "gt_binary_image" / fr.image_path.name), 0)
        assert len(fr.lanes) >= 4 and fr.ego_left is not None and fr.ego_right is not None
        for lane in fr.lanes:
            x = np.round(lane[:, 0]).astype(int)
            y = lane[:, 1].astype(int)
            # the centre of each row's run lies on (or right next to) a lane pixel
            near = np.maximum.reduce([binary[y, np.clip(x + d, 0, binary.shape[1] - 1)]
                                      for d in (-2, -1, 0, 1, 2)])
            assert (near > 0).mean() > 0.95


def test_kitti_borders_start_above_the_annotations_slanted_lower_edge():
    # an ego lane between x = 400 + 0.8 (374 - y) and x = 900 - 0.8 (374 - y), whose
    # annotation's lower edge cuts the lowest 8 rows at a slant (as in 35 of the 48 shared
    # KITTI frames): those rows are narrow runs at the right, not the lane's width
    from lanetorch.io.labels import kitti_ego_borders

    h, w = 375, 1242
    ego = np.zeros((h, w), bool)
    for y in range(150, h):
        x0, x1 = 400 + 0.8 * (374 - y), 900 - 0.8 * (374 - y)
        if y > 366:                       # the cut: only the part right of a slanted edge
            x0 = x1 - 40 * (374 - y + 1)
        ego[y, int(round(x0)):int(round(x1)) + 1] = True
    left, right = kitti_ego_borders(ego)
    expected_left = 400 + 0.8 * (374 - left[:, 1]) - 0.5
    assert np.abs(left[:, 0] - expected_left).max() < 1.5
    expected_right = 900 - 0.8 * (374 - right[:, 1]) + 0.5
    assert np.abs(right[:, 0] - expected_right).max() < 1.5
