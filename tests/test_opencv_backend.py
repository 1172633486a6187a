"""The OpenCV backend gives the torch hard-mode masks and the same lane fits."""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest
import torch
from conftest import shared_path

from lanetorch.backends.opencv import OpenCVBackend
from lanetorch.checkpoint import load_preset
from lanetorch.geometry.perspective import warp_to_bev
from lanetorch.io.frames import bgr_to_tensor, tensor_to_bgr
from lanetorch.pipeline import LaneDetector, TorchBackend


def _frames(ckpt, names):
    w, h = ckpt.image_size
    out = []
    for parts in names:
        img = cv2.imread(str(shared_path(*parts)))
        out.append(cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
                   if img.shape[:2] != (h, w) else img)
    return out


HIGHWAY_FRAMES = [("mp1", "frames", "test_snow.png"),
                  ("udacity", "advanced_test_images", "test5.jpg")]
GEM_FRAMES = [("mp1", "frames", "test.png"), ("mp1", "frames", "test_large.png")]


def _agreement(ckpt, frames):
    a = TorchBackend(ckpt).binary_bev(frames)
    b = OpenCVBackend(ckpt).binary_bev(frames)
    # bit 0 the lane binary, bit 1 the road borders where the checkpoint has them
    assert a.shape == b.shape and b.dtype == np.uint8 and set(np.unique(b)) <= {0, 1, 2, 3}
    return (a == b).mean(axis=(1, 2)), a


@pytest.mark.parametrize("preset,names", [("highway", HIGHWAY_FRAMES), ("gem", GEM_FRAMES)])
def test_presets_give_the_torch_birdseye_masks(preset, names):
    ckpt = load_preset(preset)
    agree, a = _agreement(ckpt, _frames(ckpt, names))
    assert a.mean() > 0.005  # the masks are not trivially empty
    assert agree.min() >= 0.999, agree


def _variant(preset, **changes):
    ckpt = copy.deepcopy(load_preset(preset))
    t = ckpt.thresholds
    for key, value in changes.items():
        section, _, name = key.partition("__")
        if section == "t":
            setattr(t, name, value)
        elif section == "off":
            getattr(t, name).enabled = False
        elif section == "band":
            getattr(t, name).enabled = True
            getattr(t, name).low, getattr(t, name).high = value
        else:
            setattr(getattr(ckpt, section), name, value)
    return ckpt


VARIANTS = {
    "x gradient, sobel 5": dict(t__gradient_mode="x", t__sobel_kernel=5),
    "direction band, sobel 7": dict(t__gradient_mode="direction", t__sobel_kernel=7,
                                    band__direction_rad=(0.6, 1.2)),
    "fractional gradient band": dict(band__gradient=(20.4, 80.6)),
    "hsv S": dict(t__color_space="hsv", band__color=(90.0, 255.0)),
    "lab b": dict(t__color_space="lab", band__color=(138.0, 255.0)),
    "white and yellow": dict(band__white_l=(180.0, 255.0), band__yellow_h=(15.0, 35.0)),
    "gradient off, white only": dict(off__gradient=True, off__color=True,
                                     band__white_l=(160.0, 255.0)),
    "opening 3 and blobs": dict(morphology__open_kernel_px=3, morphology__min_blob_px=30),
    "opening 4 (even)": dict(morphology__open_kernel_px=4),
    "median denoise": dict(denoise__kind="median", denoise__kernel_size=5),
    "gaussian denoise": dict(denoise__kind="gaussian", denoise__kernel_size=5,
                             denoise__sigma=1.2),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_parameter_variants_agree(name):
    ckpt = _variant("highway", **VARIANTS[name])
    agree, _ = _agreement(ckpt, _frames(ckpt, HIGHWAY_FRAMES[:1]))
    assert agree.min() >= 0.999, agree


def test_no_roi_and_blob_removal_on_the_whole_frame():
    ckpt = _variant("gem", morphology__min_blob_px=50)
    ckpt.roi = None
    agree, _ = _agreement(ckpt, _frames(ckpt, GEM_FRAMES[:1]))
    assert agree.min() >= 0.999


def test_same_lane_fits_over_a_sequence():
    ckpt = load_preset("gem")
    frames = _frames(ckpt, GEM_FRAMES[:1]) * 3
    # a small drift so the tracker's look-ahead path runs on different frames
    frames = [np.roll(f, 2 * i, axis=1) for i, f in enumerate(frames)]
    rec_t = [r.record for r in LaneDetector(ckpt, backend="torch", quiet=True).process(frames)]
    rec_o = [r.record for r in LaneDetector(ckpt, backend="opencv", quiet=True).process(frames)]
    assert any(r["detected"] for r in rec_t)
    for a, b in zip(rec_t, rec_o, strict=True):
        assert a["detected"] == b["detected"]
        for side in ("left", "right"):
            if a[side] is None:
                assert b[side] is None
                continue
            pa, pb = np.array(a[side]["points"]), np.array(b[side]["points"])
            assert np.abs(pa - pb).max() < 0.5  # image pixels


def test_warp_matches_the_torch_warp():
    ckpt = load_preset("highway")
    (frame,) = _frames(ckpt, HIGHWAY_FRAMES[:1])
    ours = OpenCVBackend(ckpt).warp(frame).astype(np.int16)
    ref = tensor_to_bgr(warp_to_bev(bgr_to_tensor([frame]), torch.as_tensor(ckpt.image_to_bev),
                                    ckpt.bev_size))[0].astype(np.int16)
    assert ours.shape == (ckpt.bev_size[1], ckpt.bev_size[0], 3)
    diff = np.abs(ours - ref)
    assert diff.mean() < 0.5 and np.percentile(diff, 99.9) <= 3


def test_wrong_frame_size_is_refused():
    be = OpenCVBackend(load_preset("gem"))
    with pytest.raises(ValueError, match="640x480"):
        be.binary_bev([np.zeros((100, 100, 3), np.uint8)])


@pytest.mark.parametrize("name", ["hsv S", "lab b", "white and yellow"])
def test_colour_masks_alone_agree(name):
    # the gradient mask covers much of a frame; compare the colour stage on its own
    from lanetorch.threshold.color_threshold import color_threshold
    ckpt = _variant("highway", **VARIANTS[name])
    frames = _frames(ckpt, HIGHWAY_FRAMES)
    be = OpenCVBackend(ckpt)
    x0, y0, x1, y1 = be._crop
    ref = color_threshold(bgr_to_tensor(frames), ckpt.thresholds, "hard")[:, 0].numpy()
    for frame, r in zip(frames, ref, strict=True):
        ours = be.color_mask(frame)
        assert 0.005 < ours.mean() < 0.9
        assert (ours == r[y0:y1, x0:x1]).mean() >= 0.999
