"""The car's own bonnet is found in a drive's frames and kept out of the search."""

from __future__ import annotations

import cv2
import numpy as np
from conftest import shared_path

from lanetorch.geometry.bonnet import bonnet_top_rows, region_above


def _frames(*parts, pattern):
    folder = shared_path(*parts)
    return [cv2.imread(str(p)) for p in sorted(folder.glob(pattern))[:30]]


def test_culane_dash_cam_bonnet_is_found_at_the_bottom_centre():
    top = bonnet_top_rows(_frames("culane", "06030819_0755", pattern="*.jpg"))
    w = len(top)
    # the bonnet's curved edge: 20-40 rows high in the middle, nothing at the sides
    assert 550 <= top[w // 2] <= 570
    assert top[0] == 590 and top[-1] == 590
    roi = region_above(top, (w, 590))
    assert roi is not None and roi[:, 1].max() < 590


def test_kitti_camera_sees_no_bonnet():
    frames = _frames("kitti_road", "training", "image_2", pattern="um_*.png")
    top = bonnet_top_rows(frames)
    assert np.all(top == 375)
    assert region_above(top, (1242, 375)) is None


def test_too_few_frames_find_nothing():
    frames = _frames("culane", "06030819_0755", pattern="*.jpg")[:3]
    assert np.all(bonnet_top_rows(frames) == 590)


def test_smooth_asphalt_of_a_video_is_not_a_bonnet():
    # a dash-cam video without a bonnet in view: its smooth asphalt hardly changes over
    # the frames, but no plausible bonnet outline holds the centre column
    cap = cv2.VideoCapture(str(shared_path("udacity", "p1_videos", "solidWhiteRight.mp4")))
    frames, i = [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if i % 10 == 0:
            frames.append(frame)
        i += 1
    assert len(frames) > 10
    assert np.all(bonnet_top_rows(frames) == frames[0].shape[0])
