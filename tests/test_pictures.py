"""Pictures that explain themselves: the loss curves give every curve its own colour and a
step axis, the bird's-eye picture carries a legend."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lanetorch.checkpoint import LineFitParams, load_preset
from lanetorch.lanes.tracker import LaneTracker
from lanetorch.output.annotate import (
    INFERRED_BGR,
    LEFT_BGR,
    LEGEND,
    RIGHT_BGR,
    annotate_frame,
    birdseye_picture,
    legend_patch,
)
from training.report import COLOURS_BGR, _nice_step, plot_loss_curves


def test_every_loss_curve_has_its_own_colour(tmp_path):
    steps = np.arange(300)
    history = {"total": list(1.0 + 0.5 * np.cos(steps / 20)), "temperature": [8.0] * 300,
               "coarse": [0.8, 0.7, 0.6, 0.55], "mask": list(0.5 + 0.0 * steps),
               "bev": list(0.3 + 0.0 * steps[:150]), "geometry": list(0.2 - steps / 3000),
               "polish": [0.1, 0.09, 0.08]}
    path = tmp_path / "loss.png"
    plot_loss_curves(history, path, title="fit test")
    img = cv2.imread(str(path))
    drawn = [k for k in history if k != "temperature"]
    colours = COLOURS_BGR[:len(drawn)]
    assert len(set(colours)) == len(drawn)           # "total" and "polish" no longer share
    for colour in colours:
        count = int(np.all(img == colour, axis=2).sum())
        assert count > 40, colour                       # each curve (and legend swatch) drawn


def test_step_axis_ticks_are_round_numbers():
    assert [_nice_step(n) for n in (300, 30, 8, 1000, 64)] == [50, 5, 2, 200, 20]


@pytest.mark.parametrize("preset", ["highway", "gem", "culane"])
def test_birdseye_picture_has_a_legend(preset):
    ckpt = load_preset(preset)
    wb, hb = ckpt.bev_size
    binary = np.zeros((hb, wb), np.uint8)
    tracker = LaneTracker(LineFitParams(), ckpt.bev_size, ckpt.metres_per_pixel)
    picture = birdseye_picture(binary, tracker.update(binary))
    patch = legend_patch(wb)
    ph, pw = patch.shape[:2]
    assert pw <= wb and ph < hb // 2
    x0 = (wb - pw) // 2
    assert np.array_equal(picture[hb - ph - 2:hb - 2, x0:x0 + pw], patch)
    # every entry's colour is in the legend
    for _, colour in LEGEND:
        assert np.all(patch == colour, axis=2).any(), colour


def test_a_lane_put_at_the_lane_width_is_drawn_grey_and_said():
    # paint on the left only: the right lane is inferred, and the picture must not show it
    # as a line that was seen
    ckpt = load_preset("highway")
    wb, hb = ckpt.bev_size
    binary = np.zeros((hb, wb), np.uint8)
    x = int(round(wb / 2 - 1.65 / ckpt.metres_per_pixel[0]))
    cv2.line(binary, (x, 0), (x, hb - 1), 1, 4)
    result = LaneTracker(ckpt.line_fit, ckpt.bev_size, ckpt.metres_per_pixel,
                         ckpt.camera["height_m"]).update(binary)
    assert result.inferred == "right"
    w, h = ckpt.image_size
    frame = np.full((h, w, 3), 90, np.uint8)
    seen = annotate_frame(frame, result, ckpt, alpha=1.0)
    assert np.all(seen == INFERRED_BGR, axis=2).sum() > 100
    assert not np.all(seen == RIGHT_BGR, axis=2).any()
    # the text box has a third line (curvature, offset, the inferred lane); without the
    # flag the line is still grey (no pixel of this frame carried it), but not said
    result.inferred = None
    plain = annotate_frame(frame, result, ckpt, alpha=1.0)
    assert np.all(plain == INFERRED_BGR, axis=2).sum() > 100
    assert not np.all(plain == RIGHT_BGR, axis=2).any()
    box_rows = lambda img: int((img[:, :40] < 60).all(axis=(1, 2)).sum())  # noqa: E731
    assert box_rows(seen) > box_rows(plain)


def test_a_line_is_grey_beyond_where_this_frame_saw_it():
    """Paint of the right lane in the far half of the view only: its line is red there and
    grey near the car, where the curve is extrapolated; the left line, seen all along,
    has no grey."""
    ckpt = load_preset("highway")
    wb, hb = ckpt.bev_size
    mx = ckpt.metres_per_pixel[0]
    binary = np.zeros((hb, wb), np.uint8)
    for x_m in (-1.65, 1.65):
        x = int(round(wb / 2 + x_m / mx))
        cv2.line(binary, (x, 0), (x, hb - 1 if x_m < 0 else hb // 2), 1, 4)
    result = LaneTracker(ckpt.line_fit, ckpt.bev_size, ckpt.metres_per_pixel,
                         ckpt.camera["height_m"]).update(binary)
    assert result.status == "fitted" and result.inferred is None
    w, h = ckpt.image_size
    picture = annotate_frame(np.full((h, w, 3), 90, np.uint8), result, ckpt, alpha=1.0)
    red = np.all(picture == RIGHT_BGR, axis=2)
    grey = np.all(picture == INFERRED_BGR, axis=2)
    blue = np.all(picture == LEFT_BGR, axis=2)
    assert red.sum() > 50 and grey.sum() > 50 and blue.sum() > 50
    # the bird's-eye view's middle row, in the image: red above it, grey below
    bev_to_image = ckpt.bev_to_image
    p = bev_to_image @ np.array([wb / 2, hb / 2, 1.0])
    middle_row = p[1] / p[2]
    red_rows, grey_rows = np.nonzero(red)[0], np.nonzero(grey)[0]
    assert red_rows.max() <= middle_row + 2 < grey_rows.min() + 4
    assert grey_rows.min() >= middle_row - 2
    # the left line is blue all along: no grey on its side of the image
    assert not grey[:, : w // 2 - 50].any()
