"""The marking-width and road-edge filters and the relative gradient: what they light up
on real frames, that the torch op and the OpenCV backend agree exactly, and that soft mode
has finite gradients."""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest
import torch
from conftest import shared_path

from lanetorch.backends.opencv import OpenCVBackend
from lanetorch.checkpoint import Band, load_preset
from lanetorch.io.frames import bgr_to_tensor
from lanetorch.pipeline import TorchBackend
from lanetorch.threshold.edge import edge_strength_np
from lanetorch.threshold.gradient import gradient_response
from lanetorch.threshold.gradient_scale import step_gain
from lanetorch.threshold.lane_binary import LaneBinary
from lanetorch.threshold.marking import (
    MarkingThreshold,
    checkpoint_windows,
    lateral_px_per_m,
    marking_strength,
    marking_strength_np,
    row_windows,
)


def _stripe_row(width_px: int, level: int = 200, road: int = 80, w: int = 200) -> np.ndarray:
    row = np.full((1, w), road, np.uint8)
    row[0, 100:100 + width_px] = level
    return row


def test_narrow_bright_stripe_lights_up_wide_things_and_steps_do_not():
    groups = [(0, 1, 1, 6, 10)]   # markings up to ~10 px wide, sides 10 px
    stripe = marking_strength_np(_stripe_row(6), groups, 20.0)
    assert stripe[0, 102] == pytest.approx(120.0)        # (200 - 80) / (80 + 20)
    wide = marking_strength_np(_stripe_row(40), groups, 20.0)   # a car, the sky
    assert wide[0, 120] == 0.0
    step = np.full((1, 200), 80, np.uint8)
    step[0, 100:] = 200                                   # a kerb or a shadow's edge
    assert marking_strength_np(step, groups, 20.0).max() == 0.0


def test_edge_filter_sees_a_soft_step_and_not_the_middle_of_a_stripe():
    groups = [(0, 1, 1, 6, 10)]
    soft = np.full((1, 200), 80, np.uint8)
    soft[0, 100:] = 120
    soft[0, 96:104] = np.linspace(80, 120, 8).astype(np.uint8)   # a blurred kerb
    q = edge_strength_np(soft, groups, 20.0)
    assert q[0, 100] == pytest.approx(100 * 40 / 140, abs=2.0)
    stripe = edge_strength_np(_stripe_row(5), groups, 20.0)   # columns 100-104
    assert stripe[0, 102] == 0.0 and stripe[0, 99] > 30       # at its sides, not inside


def test_contrast_is_the_same_in_shade():
    groups = [(0, 1, 1, 6, 10)]
    sun = marking_strength_np(_stripe_row(6, 200, 80), groups, 0.0)[0, 102]
    shade = marking_strength_np(_stripe_row(6, 50, 20), groups, 0.0)[0, 102]
    assert sun == pytest.approx(shade)


def test_windows_follow_the_metric_width_of_each_row():
    ckpt = load_preset("highway")
    ppm = lateral_px_per_m(ckpt.image_to_bev, ckpt.metres_per_pixel, ckpt.image_size)
    cam = ckpt.camera
    # 1 m of road across the bottom row is f / Z pixels
    z = cam["height_m"] * cam["fy"] / (374 - (cam["cy"] - cam["fy"] * np.tan(cam["pitch"])))
    assert ppm[374] == pytest.approx(cam["fx"] / z, rel=0.02)
    assert np.all(ppm[:150] == 0)                         # sky rows
    groups = row_windows(ppm, (0.1, 0.3), 0.25)
    b_near, b_far = groups[-1][3], groups[0][3]
    assert b_near > 4 * b_far                              # wider windows near the car


@pytest.mark.parametrize("name", ["um_000010.png", "um_000030.png"])
def test_torch_and_numpy_filters_agree_exactly_on_real_frames(name):
    bgr = cv2.imread(str(shared_path("kitti_road", "training", "image_2", name)))
    ckpt = load_preset("highway")
    groups = checkpoint_windows(ckpt)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    ours = marking_strength(torch.from_numpy(grey).float()[None, None], groups, 20.0)
    theirs = np.floor(marking_strength_np(grey, groups, 20.0).astype(np.float32))
    assert np.array_equal(ours[0, 0].numpy(), theirs)
    assert (theirs > 30).mean() > 0.001                    # the markings are there


def _relative_ckpt(marking: bool = True, gradient_mode: str = "x"):
    ckpt = copy.deepcopy(load_preset("highway"))
    t = ckpt.thresholds
    t.gradient, t.gradient_mode, t.gradient_scale = Band(35.0, 250.0), gradient_mode, \
        "relative"
    t.marking = Band(30.0, 255.0, enabled=marking)
    t.edge = Band(25.0, 200.0, enabled=marking)
    t.marking_s = Band(0.0, 90.0, enabled=marking)   # the vegetation veto
    t.color.enabled = False
    return ckpt


@pytest.mark.parametrize("mode", ["x", "magnitude"])
def test_backends_agree_with_relative_gradient_and_marking(mode):
    ckpt = _relative_ckpt(gradient_mode=mode)
    frames = [cv2.imread(str(shared_path("kitti_road", "training", "image_2", n)))
              for n in ("um_000005.png", "um_000040.png")]
    a = TorchBackend(ckpt).binary_bev(frames)
    b = OpenCVBackend(ckpt).binary_bev(frames)
    assert a.mean() > 0.005
    assert (a == b).mean(axis=(1, 2)).min() >= 0.999


def test_relative_gradient_is_the_step_in_percent():
    dark, bright = 102, 128                       # grey levels of a step at column 8
    img = torch.full((1, 3, 8, 16), dark / 255.0)
    img[..., 8:] = bright / 255.0
    scaled, _ = gradient_response(img, "x", 3, "hard", "relative", 20.0)
    # at column 7 the 3x3 window holds two dark columns and one bright one
    level = (2 * dark + bright) / 3 + 20.0
    assert scaled.max() == np.floor(100 * (bright - dark) / level)
    # the same step at half the exposure has about the same relative strength
    half, _ = gradient_response(img * 0.5, "x", 3, "hard", "relative", 10.0)
    assert abs(float(half.max() - scaled.max())) <= 2.0
    assert step_gain(3) == 4.0


def test_soft_marking_band_has_finite_gradients():
    ckpt = _relative_ckpt()
    op = MarkingThreshold(ckpt)
    bgr = cv2.imread(str(shared_path("kitti_road", "training", "image_2", "um_000020.png")))
    out = op(bgr_to_tensor([bgr]), "soft")
    out.mean().backward()
    assert torch.isfinite(op.low.grad) and torch.isfinite(op.high.grad)
    assert op.low.grad != 0
    binary = LaneBinary(ckpt)
    rgb = bgr_to_tensor([bgr]).requires_grad_(True)
    binary(rgb, "soft").sum().backward()
    assert torch.isfinite(rgb.grad).all()


def test_saturation_gate_vetoes_grass_not_paint():
    ckpt = _relative_ckpt()
    ckpt.thresholds.gradient.enabled = ckpt.thresholds.edge.enabled = False
    bgr = cv2.imread(str(shared_path("kitti_road", "training", "image_2", "um_000008.png")))
    gated = LaneBinary(ckpt)(bgr_to_tensor([bgr]), "hard")[0, 0].numpy()
    ckpt.thresholds.marking_s.enabled = False
    plain = LaneBinary(ckpt)(bgr_to_tensor([bgr]), "hard")[0, 0].numpy()
    hls = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)
    green = (hls[..., 0] > 30) & (hls[..., 0] < 90) & (hls[..., 2] > 90)
    # the gate removes most marking pixels on saturated green, few elsewhere
    assert plain[green].sum() > 100 and gated[green].sum() == 0
    assert gated[~green].sum() > 0.5 * plain[~green].sum()
