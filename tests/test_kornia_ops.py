"""The image ops go through Kornia where Kornia gives OpenCV's result, and the hand-written
parts are exactly the ones where it does not: OpenCV's 8-bit hue and points beyond the
horizon. Colour conversions are checked on all 2^24 8-bit colours."""

from __future__ import annotations

import math

import cv2
import kornia
import numpy as np
import pytest
import torch
from conftest import shared_path

from lanetorch.checkpoint import load_preset
from lanetorch.geometry.perspective import in_front_of_camera, warp_to_bev
from lanetorch.io.frames import bgr_to_tensor
from lanetorch.threshold import color
from lanetorch.threshold.gradient import gradient_response, sobel_kernels, sobel_xy


def _all_colours(chunks: int = 4):
    """Every 8-bit RGB colour once, as (rgb tensor (1, 3, 4096 / chunks, 4096) in [0, 1],
    BGR uint8 image for OpenCV), in ``chunks`` pieces to keep memory small."""
    idx = np.arange(1 << 24, dtype=np.uint32).reshape(4096, 4096)
    rgb8 = np.stack([(idx >> 16) & 255, (idx >> 8) & 255, idx & 255], -1).astype(np.uint8)
    for part in np.array_split(rgb8, chunks):
        yield (torch.from_numpy(part).permute(2, 0, 1)[None].float() / 255.0,
               np.ascontiguousarray(part[..., ::-1]))


def _mismatches(ours: torch.Tensor, theirs: np.ndarray) -> int:
    return int((ours[0, 0].numpy() != theirs).sum())


def test_grey_equals_opencv_for_every_colour():
    """Regression: the hand-written ``(4899 R + 9617 G + 1868 B + 8192) >> 14`` differed
    from OpenCV 5's ``COLOR_BGR2GRAY`` on 43,864 colours; Kornia's weights match all."""
    bad = sum(_mismatches(color.grey_255(rgb), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
              for rgb, bgr in _all_colours())
    assert bad == 0


def test_hls_lightness_and_saturation_equal_opencv_for_every_colour():
    bad_l = bad_s = 0
    for rgb, bgr in _all_colours():
        hls = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)
        bad_l += _mismatches(color.hls_lightness(rgb), hls[..., 1])
        bad_s += _mismatches(color.hls_saturation(rgb), hls[..., 2])
    assert (bad_l, bad_s) == (0, 0)


def test_hue_kornia_rounds_differently():
    """Why ``hue_180`` is hand-written: Kornia's hue (radians) scaled to OpenCV's 0-180
    misses OpenCV's 8-bit hue on many more colours than OpenCV's own formula does."""
    bad_ours = bad_kornia = 0
    for rgb, bgr in _all_colours():
        hue = cv2.cvtColor(bgr, cv2.COLOR_BGR2HLS)[..., 0]
        bad_ours += _mismatches(color.hue_180(rgb), hue)
        unit = torch.round(rgb * 255.0) * float(np.float32(1 / 255))
        rad = kornia.color.rgb_to_hls(unit, eps=0.0)[:, :1]
        bad_kornia += _mismatches(torch.round(rad * (90.0 / math.pi)) % 180, hue)
    assert bad_ours < 0.0005 * (1 << 24)     # measured 6,320
    assert bad_kornia > 10 * bad_ours       # measured 103,598


def test_hsv_saturation_within_one_level_of_opencv():
    # OpenCV's 8-bit HSV divides through an integer table; Kornia (float) rounds to the
    # neighbouring level on about 1 % of colours and never further
    bad = far = 0
    for rgb, bgr in _all_colours():
        s = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)[..., 1].astype(np.int16)
        ours = color.hsv_saturation(rgb)[0, 0].numpy().astype(np.int16)
        bad += int((ours != s).sum())
        far += int((np.abs(ours - s) > 1).sum())
    assert far == 0 and bad < 0.01 * (1 << 24)


@pytest.mark.parametrize("ksize", [1, 3, 5, 7])
def test_sobel_is_kornia_filter2d_and_equals_cv2_sobel(ksize):
    grey = cv2.cvtColor(cv2.imread(str(shared_path("mp1", "frames", "test.png"))),
                        cv2.COLOR_BGR2GRAY)
    batch = torch.from_numpy(grey).float()[None, None].expand(2, 1, -1, -1)
    gx, gy = sobel_xy(batch, ksize)
    for b in range(2):
        assert np.array_equal(gx[b, 0].numpy(), cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=ksize))
        assert np.array_equal(gy[b, 0].numpy(), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=ksize))
    if ksize == 3:
        assert torch.equal(sobel_kernels(3), kornia.filters.get_spatial_gradient_kernel2d(
            "sobel", 1).float())


def test_soft_gradient_and_colour_channels_have_finite_gradients():
    # flat grey, black and white areas: the divisions Kornia guards
    rgb = torch.rand(1, 3, 24, 32)
    rgb[..., :8, :] = 0.5
    rgb[..., 8:12, :] = 0.0
    rgb[..., 12:16, :] = 1.0
    for fn in (color.grey_255, color.hls_lightness, color.hls_saturation,
               color.hsv_saturation, color.hue_180):
        x = rgb.clone().requires_grad_(True)
        fn(x, "soft").sum().backward()
        assert torch.isfinite(x.grad).all(), fn.__name__
    x = rgb.clone().requires_grad_(True)
    scaled, direction = gradient_response(x, mode="soft")
    (scaled.sum() + direction.sum()).backward()
    assert torch.isfinite(x.grad).all() and (x.grad.abs() > 0).any()


def _view_reaching_behind_the_camera():
    """The highway preset's homography with a bird's-eye view 500 rows taller: its
    bottom rows lie behind the camera (road distance down to -18 m), and the mirror
    image of those more than 7 m behind falls inside the frame."""
    ckpt = load_preset("highway")
    wb, hb = ckpt.bev_size
    return ckpt, torch.as_tensor(ckpt.image_to_bev), (wb, hb + 500)


def test_warp_beyond_the_horizon_samples_nothing():
    """Why the sampling grid is hand-written there: ``kornia.geometry.transform.
    warp_perspective`` (and ``cv2.warpPerspective``) divide by the negative ``w`` of points
    behind the camera and sample the mirror image of the road; warp_to_bev samples
    nothing there and equals Kornia's warp everywhere else."""
    ckpt, M, bev_size = _view_reaching_behind_the_camera()
    assert in_front_of_camera(M, ckpt.bev_size) and not in_front_of_camera(M, bev_size)
    frame = cv2.imread(str(shared_path("mp1", "frames", "test_snow.png")))
    frame = cv2.resize(frame, ckpt.image_size)
    rgb = bgr_to_tensor(frame)
    ours = warp_to_bev(rgb, M, bev_size)
    theirs = kornia.geometry.transform.warp_perspective(rgb, M.float()[None],
                                                        bev_size[::-1], align_corners=True)
    wb, hb = bev_size
    v, u = torch.meshgrid(torch.arange(hb, dtype=torch.float64),
                          torch.arange(wb, dtype=torch.float64), indexing="ij")
    Minv = torch.linalg.inv(M.double())
    w = torch.stack([u, v, torch.ones_like(u)], -1) @ (Minv[2] / Minv[2, 2])
    behind = w <= 0
    assert behind.any()
    assert float(ours[0, :, behind].abs().max()) == 0.0
    assert float(theirs[0, :, behind].abs().max()) > 0.1          # the mirrored road
    cv_warp = cv2.warpPerspective(frame, M.numpy(), bev_size, flags=cv2.INTER_LINEAR)
    assert cv_warp[behind.numpy()].max() > 25
    front = ~behind
    front[-1:] = False  # the last row in front borders the masked area
    assert float((ours - theirs)[0, :, front].abs().max()) < 1e-3
